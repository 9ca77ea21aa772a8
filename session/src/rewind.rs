//! The session's rewind history: a moment of the engine ([`EngineMoment`]) for every control
//! step of the last [`REWIND_HISTORY_S`], to go back to.

use std::collections::VecDeque;

use tandem_protocols::engine::EngineMoment;

/// How far back a session can rewind (s): a snapshot of every control step is kept for it.
pub const REWIND_HISTORY_S: f32 = 10.0;

/// The moments of the last [`REWIND_HISTORY_S`] since the reset, oldest first.
#[derive(Default)]
pub(crate) struct History {
    moments: VecDeque<EngineMoment>,
}

impl History {
    /// Keeps `moment` (just stepped to, at `control_hz`), dropping what is older than the
    /// history holds.
    pub(crate) fn remember(&mut self, moment: EngineMoment, control_hz: u32) {
        let keep = (REWIND_HISTORY_S * control_hz as f32).round().max(1.0) as usize;
        while self.moments.len() >= keep {
            self.moments.pop_front();
        }
        self.moments.push_back(moment);
    }

    /// Forgets every moment (a reset, another task).
    pub(crate) fn clear(&mut self) {
        self.moments.clear();
    }

    /// The moment `steps` before `now` (the oldest kept, if that is nearer), forgetting the
    /// moments after it; `None` before any step.
    pub(crate) fn back(&mut self, now: u32, steps: u32) -> Option<EngineMoment> {
        let target = now.saturating_sub(steps);
        let at = self
            .moments
            .iter()
            .rposition(|m| m.step() <= target)
            .or((!self.moments.is_empty()).then_some(0))?;
        self.moments.truncate(at + 1);
        self.moments.back().cloned()
    }
}
