//! 3Dconnexion SpaceMice over HID (hidapi): any device of 3Dconnexion's vendor ids whose
//! top-level usage is a multi-axis controller, each read on its own thread, its resting
//! noise measured at connect and used as a deadzone. Devices are looked for every 2 s, unless
//! spacenavd serves the SpaceMice (then they are left to it, and any open here are closed).

use std::collections::BTreeSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hidapi::{HidApi, HidDevice};

use crate::nap;
use tandem_input::hub::{DeviceKind, InputHub};
use tandem_input::spacemouse::{SpaceMouseReader, is_spacemouse};

/// The device panel's line while the resting noise is measured.
const CALIBRATING: &str = "HID · measuring resting noise, hands off";

/// How often the device list is scanned for new SpaceMice.
const SCAN_PERIOD: Duration = Duration::from_secs(2);

pub(crate) fn run(hub: &InputHub, stop: &Arc<AtomicBool>, spacenavd: &Arc<AtomicBool>) {
    let mut api = match HidApi::new() {
        Ok(api) => api,
        Err(e) => {
            hub.report_problem(format!("SpaceMouse over HID unavailable: {e}"));
            return;
        }
    };
    let open: Arc<std::sync::Mutex<BTreeSet<String>>> = Default::default();
    let mut refused: BTreeSet<String> = BTreeSet::new();
    let mut readers = Vec::new();
    loop {
        if let Err(e) = api.refresh_devices() {
            tracing::debug!("listing HID devices: {e}");
        }
        // A device that left the list may come back with permissions (the udev rule): try
        // it again then.
        let present: BTreeSet<String> = api
            .device_list()
            .map(|info| info.path().to_string_lossy().into_owned())
            .collect();
        refused.retain(|path| present.contains(path));
        for info in api.device_list() {
            if spacenavd.load(Ordering::Relaxed) {
                break;
            }
            if !is_spacemouse(info.vendor_id(), info.usage_page(), info.usage()) {
                continue;
            }
            let path = info.path().to_string_lossy().into_owned();
            let already = open.lock().map(|o| o.contains(&path)).unwrap_or(true);
            if already || refused.contains(&path) {
                continue;
            }
            let name = info.product_string().unwrap_or("SpaceMouse").to_string();
            match info.open_device(&api) {
                Ok(device) => {
                    if let Ok(mut o) = open.lock() {
                        o.insert(path.clone());
                    }
                    let (hub, stop, open) = (hub.clone(), stop.clone(), open.clone());
                    let spacenavd = spacenavd.clone();
                    readers.push(std::thread::spawn(move || {
                        read_device(&hub, &stop, &spacenavd, device, &path, &name);
                        if let Ok(mut o) = open.lock() {
                            o.remove(&path);
                        }
                    }));
                }
                Err(e) => {
                    hub.report_problem(format!(
                        "cannot open the SpaceMouse {name} at {path}: {e} \
                         (install the udev rule from the README, or use spacenavd)"
                    ));
                    refused.insert(path);
                }
            }
        }
        if nap(stop, SCAN_PERIOD) {
            break;
        }
    }
    for reader in readers {
        let _ = reader.join();
    }
}

/// The hub id of a SpaceMouse read over HID.
pub fn device_id(path: &str) -> String {
    format!("hid:{path}")
}

fn read_device(
    hub: &InputHub,
    stop: &AtomicBool,
    spacenavd: &AtomicBool,
    device: HidDevice,
    path: &str,
    name: &str,
) {
    let id = device_id(path);
    let mut reader = SpaceMouseReader::default();
    let mut buffer = [0u8; 64];
    hub.publish(&id, DeviceKind::SpaceMouse, name, reader.state());
    hub.plugged_in(&id, DeviceKind::SpaceMouse);
    hub.set_detail(&id, CALIBRATING.into());
    let mut scale = 1.0;
    while !stop.load(Ordering::Relaxed) {
        if spacenavd.load(Ordering::Relaxed) {
            // The daemon reads this puck now; one source per device.
            hub.remove(&id);
            return;
        }
        let (wanted, recalibrate) = hub.take_calibration_request(&id);
        if recalibrate {
            reader.recalibrate();
            hub.set_detail(&id, CALIBRATING.into());
        }
        let calibrating = reader.measured_deadzone().is_none();
        reader.end_calibration_if_due(Instant::now());
        if wanted != scale {
            scale = wanted;
            reader.set_scale(scale);
        }
        match device.read_timeout(&mut buffer, 50) {
            Ok(0) => {}
            // Reports that are not the puck's (a battery report, say) change nothing.
            Ok(n) => _ = reader.on_report(&buffer[..n]),
            Err(e) => {
                hub.report_problem(format!("SpaceMouse {name} disconnected: {e}"));
                hub.disconnect(&id);
                return;
            }
        }
        if let (true, Some(deadzone)) = (calibrating, reader.measured_deadzone()) {
            hub.set_detail(&id, format!("HID · resting deadzone {deadzone:?}"));
        }
        hub.publish(&id, DeviceKind::SpaceMouse, name, reader.state());
    }
}
