//! SpaceMice through the spacenavd daemon's socket (protocol v0 or v1), connected when the
//! daemon is there and retried every 2 s when it is not. While connected, `serving` is set,
//! so the HID reader does not read the same puck a second time.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::nap;
use crate::hub::{DeviceKind, InputHub};
use crate::spacenav::{SpacenavClient, socket_path};

/// The hub id of the spacenavd device.
pub const DEVICE_ID: &str = "spacenavd";

pub(crate) fn run(hub: &InputHub, stop: &AtomicBool, serving: &AtomicBool) {
    let path = socket_path();
    loop {
        // No daemon (no socket, or it refuses) is the normal state of most machines.
        if let Ok(mut client) = SpacenavClient::connect(&path) {
            serving.store(true, Ordering::Relaxed);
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
                client.poll();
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
            serving.store(false, Ordering::Relaxed);
        }
        if nap(stop, Duration::from_secs(2)) {
            return;
        }
    }
}
