//! SpaceMice through the spacenavd daemon's socket (protocol v0 or v1), connected when the
//! daemon is there and retried every 2 s when it is not. Once the daemon has shown it serves
//! a puck (it sent a motion or button event), `serving` is set until the connection ends, so
//! the HID reader does not read the same puck a second time.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::nap;
use tandem_input::hub::{DeviceKind, InputHub};
use tandem_input::spacenav::{SpacenavClient, SpacenavEvent, socket_path};

/// The hub id of the spacenavd device.
pub const DEVICE_ID: &str = "spacenavd";

pub(crate) fn run(hub: &InputHub, stop: &AtomicBool, serving: &AtomicBool) {
    let path = socket_path();
    loop {
        // No daemon (no socket, or it refuses) is the normal state of most machines.
        if let Ok(mut client) = SpacenavClient::connect(&path) {
            let serving = ServingFlag(serving);
            hub.publish(
                DEVICE_ID,
                DeviceKind::SpaceMouse,
                "SpaceMouse (spacenavd)",
                client.state(),
            );
            hub.set_detail(
                DEVICE_ID,
                format!(
                    "spacenavd {} · protocol v{}",
                    path.display(),
                    client.version()
                ),
            );
            while !stop.load(Ordering::Relaxed) {
                let events = client.poll();
                if events.iter().any(|e| {
                    matches!(
                        e,
                        SpacenavEvent::Motion { .. } | SpacenavEvent::Button { .. }
                    )
                }) {
                    serving.0.store(true, Ordering::Relaxed);
                }
                let state = client.state();
                let connected = state.connected;
                hub.publish(
                    DEVICE_ID,
                    DeviceKind::SpaceMouse,
                    "SpaceMouse (spacenavd)",
                    state,
                );
                if !connected {
                    hub.report_problem("spacenavd closed the connection".into());
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        if nap(stop, Duration::from_secs(2)) {
            return;
        }
    }
}

/// Clears the "spacenavd serves the SpaceMice" flag when the connection ends, however it ends,
/// so the HID reader takes over again.
struct ServingFlag<'a>(&'a AtomicBool);

impl Drop for ServingFlag<'_> {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Relaxed);
    }
}
