//! SIGTERM and SIGINT as requests to finish cleanly, for the commands that record: the window's
//! session then finishes what it started (an open take is kept labelled `abort`, reason
//! `closed`; the determinism checks are waited for), and `tandem record` keeps the episode
//! being recorded the same way and records no more, instead of dying with a
//! `.mcap.part` and a half-written rewrite behind it. A second signal while the first is being
//! handled ends the process at once. Other commands keep the default: a signal ends them.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by the handlers, read by the window every frame.
static REQUESTED: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Installs the handlers (once; later calls do nothing).
pub fn install() -> std::io::Result<()> {
    if REQUESTED.get().is_some() {
        return Ok(());
    }
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        // Registered first, so it runs while the flag is still unset for the first signal and
        // exits the process on the second.
        signal_hook::flag::register_conditional_shutdown(signal, 1, flag.clone())?;
        signal_hook::flag::register(signal, flag.clone())?;
    }
    let _ = REQUESTED.set(flag);
    Ok(())
}

/// Whether a signal asked the process to finish.
pub fn close_requested() -> bool {
    REQUESTED.get().is_some_and(|f| f.load(Ordering::Relaxed))
}
