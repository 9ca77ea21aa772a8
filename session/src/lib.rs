//! Tandem's sessions: the step engine put to work, in the window and headless.
//!
//! - [`spec`]: the one place a session is assembled from what was chosen (task, robot,
//!   protocol, operators, policy, monitor, dataset);
//! - [`session`]: an operator's session (practice, record, review, rewind) over one engine;
//! - [`rewind`]: its rewind history;
//! - [`runner`]: the session stepped at its control rate on a thread of its own, and the
//!   view the window draws;
//! - [`headless`]: episodes run or recorded without a window;
//! - [`dataset`]: the dataset folder episodes are recorded into, and each new episode's
//!   `episode` record;
//! - [`unassisted`]: what a learned policy alone would have done from a step of a recorded
//!   episode (whether a help request was needed);
//! - [`verify`]: the determinism check: an episode replayed from its seed and compared;
//! - [`playback`]: a finished episode read for the window's replay (poses from `/tf`, spans,
//!   markers, images on a thread).

mod checks;
pub mod dataset;
pub mod headless;
pub mod playback;
pub mod rewind;
pub mod runner;
pub mod session;
pub mod spec;
pub mod unassisted;
pub mod verify;

pub use rewind::REWIND_HISTORY_S;
pub use session::{
    CLOSED, Notice, REWOUND, Session, SessionError, SessionRequest, SessionState, closed_label,
};
pub use spec::{SessionSpec, SpecError};
