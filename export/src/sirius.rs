//! Sirius's per-step labels (seed 001, its released trainer's `action_modes` and
//! `intv_labels`), from a step and its derived class: what a Sirius or robomimic trainer
//! weighs samples by.

use tandem_episode::{ActionSource, Step, StepClass};

/// `action_modes`: a demonstration step (plain demos and VBT, whoever drove).
pub const DEMO: i64 = -1;
/// `action_modes`: the robot (the policy) drove, or no one did.
pub const ROBOT: i64 = 0;
/// `action_modes`: the human intervened.
pub const HUMAN: i64 = 1;
/// `intv_labels`: a robot step in the window before an intervention (or at a failed end).
pub const PRE_INTERVENTION: i64 = -10;

/// Whether the protocol's episodes are demonstrations rather than policy rollouts.
pub fn is_demo_protocol(protocol: &str) -> bool {
    matches!(protocol, "demo" | "vbt")
}

/// The step's `action_modes` entry.
pub fn action_mode(protocol: &str, step: &Step) -> i64 {
    if is_demo_protocol(protocol) {
        DEMO
    } else if step.action_source == ActionSource::Human {
        HUMAN
    } else {
        ROBOT
    }
}

/// The step's `intv_labels` entry: its action mode, but [`PRE_INTERVENTION`] on steps the
/// labels class as `failure`.
pub fn intervention_label(protocol: &str, step: &Step, class: Option<StepClass>) -> i64 {
    match class {
        Some(StepClass::Failure) => PRE_INTERVENTION,
        _ => action_mode(protocol, step),
    }
}
