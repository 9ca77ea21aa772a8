//! Frame times of the window, and the figures `--stats` writes.

use std::time::Instant;

use tandem_protocols::session::runner::LoopStats;
use tandem_protocols::stats::Rolling;

/// Frames shown in the HUD's plot.
const PLOT_FRAMES: usize = 240;
/// Frames left out of the figures at start-up (pipelines compiled, first images uploaded).
pub const WARMUP_FRAMES: u64 = 30;

/// Time between successive frames.
pub struct FrameStats {
    last: Option<Instant>,
    times: Rolling,
    count: u64,
}

impl Default for FrameStats {
    fn default() -> Self {
        Self {
            last: None,
            times: Rolling::new(4096),
            count: 0,
        }
    }
}

impl FrameStats {
    /// Marks the end of a frame.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if let Some(last) = self.last.filter(|_| self.count >= WARMUP_FRAMES) {
            self.times.push((now - last).as_secs_f64() * 1e3);
        }
        self.last = Some(now);
        self.count += 1;
    }

    /// Frames drawn so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// A frame-time percentile (ms) over the last 4096 frames after the warm-up.
    pub fn percentile(&self, q: f64) -> f64 {
        self.times.percentile(q)
    }

    /// The most recent frame times (ms), oldest first.
    pub fn recent(&self) -> impl Iterator<Item = f64> + '_ {
        self.times
            .samples()
            .skip(self.times.len().saturating_sub(PLOT_FRAMES))
    }

    /// The figures of a run.
    pub fn report(
        &self,
        control: &LoopStats,
        size: egui::Vec2,
        adapter: &str,
    ) -> serde_json::Value {
        serde_json::json!({
            "frames": self.count,
            "warmup_frames_excluded": WARMUP_FRAMES,
            "window_px": [size.x.round(), size.y.round()],
            "adapter": adapter,
            "frame_ms_p50": self.percentile(0.5),
            "frame_ms_p99": self.percentile(0.99),
            "control_hz": 1.0 / control.period.max(1e-9),
            "control_steps": control.steps,
            "control_jitter_ms_p50": control.jitter_p50_ms,
            "control_jitter_ms_p99": control.jitter_p99_ms,
            "control_step_ms_p50": control.step_p50_ms,
            "control_step_ms_p99": control.step_p99_ms,
            "control_overruns": control.overruns,
        })
    }
}
