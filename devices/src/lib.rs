//! Tandem's device readers: each runs on its own thread, publishes what its devices report
//! into the [`InputHub`], and reports problems (no permission, no daemon) there instead of
//! failing. No device at all is a normal state. Kept apart from `tandem-input` so that what
//! only maps device states (the step engine, the monitors, the tests) does not link the
//! system's device libraries.
//!
//! - [`gamepad`]: gamepads through gilrs (SDL mappings);
//! - [`hid`]: 3Dconnexion SpaceMice over HID (hidapi);
//! - [`spacenavd`]: SpaceMice through the spacenavd daemon's socket, Unix only.

pub mod gamepad;
pub mod hid;
#[cfg(unix)]
pub mod spacenavd;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use tandem_input::hub::InputHub;

/// The running readers; dropping this stops them.
pub struct Readers {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Readers {
    /// Starts the gamepad, SpaceMouse HID and spacenavd readers. A SpaceMouse is read one
    /// way only: once spacenavd has shown it serves one, the HID reader leaves them to it.
    pub fn start(hub: &InputHub) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let spacenavd_serving = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let mut spawn =
            |name: &str, run: Box<dyn FnOnce() + Send>| match std::thread::Builder::new()
                .name(name.into())
                .spawn(run)
            {
                Ok(thread) => threads.push(thread),
                Err(e) => hub.report_problem(format!("cannot start the {name} reader: {e}")),
            };
        {
            let (hub, stop) = (hub.clone(), stop.clone());
            spawn("gamepads", Box::new(move || gamepad::run(&hub, &stop)));
        }
        {
            let (hub, stop, serving) = (hub.clone(), stop.clone(), spacenavd_serving.clone());
            spawn(
                "spacemouse-hid",
                Box::new(move || hid::run(&hub, &stop, &serving)),
            );
        }
        #[cfg(unix)]
        {
            let (hub, stop, serving) = (hub.clone(), stop.clone(), spacenavd_serving.clone());
            spawn(
                "spacenavd",
                Box::new(move || spacenavd::run(&hub, &stop, &serving)),
            );
        }
        Self { stop, threads }
    }
}

impl Drop for Readers {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

/// Sleeps up to `total` in short naps, returning early (true) once `stop` is set.
pub(crate) fn nap(stop: &AtomicBool, total: std::time::Duration) -> bool {
    let step = std::time::Duration::from_millis(50);
    let mut left = total;
    while !left.is_zero() {
        if stop.load(Ordering::Relaxed) {
            return true;
        }
        let d = left.min(step);
        std::thread::sleep(d);
        left -= d;
    }
    stop.load(Ordering::Relaxed)
}
