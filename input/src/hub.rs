//! Every connected device in one place: readers (keyboard, gamepads, SpaceMice) publish their
//! states here from whatever thread they run on; the session asks it for the control step's
//! command. The device that last moved drives the robot, unless the operator pinned one.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use std::path::Path;

use crate::mapping::{ButtonRole, ControlMode, Mapping, MappingError};
use crate::teleop::{DeviceState, MappedInput, ModeAction, Teleop};

/// The kinds of device, each with its own mapping (named in lower case, as recorded).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, strum::IntoStaticStr)]
#[strum(serialize_all = "lowercase")]
pub enum DeviceKind {
    /// The keyboard.
    Keyboard,
    /// A gamepad.
    Gamepad,
    /// A 3Dconnexion SpaceMouse (over HID or spacenavd).
    SpaceMouse,
}

impl DeviceKind {
    /// Recorded as the episode's operator when this kind drives.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// How the device kind is named to the operator.
    pub fn label(self) -> &'static str {
        match self {
            DeviceKind::Keyboard => "keyboard",
            DeviceKind::Gamepad => "gamepad",
            DeviceKind::SpaceMouse => "SpaceMouse",
        }
    }
}

/// The mapping of each device kind.
#[derive(Clone, Debug)]
pub struct Mappings {
    /// Mapping of the keyboard (`keyboard.toml`).
    pub keyboard: Mapping,
    /// Mapping of every gamepad (`gamepad.toml`).
    pub gamepad: Mapping,
    /// Mapping of every SpaceMouse (`spacemouse.toml`).
    pub spacemouse: Mapping,
}

/// The mapping files in a folder, one per device kind.
pub const MAPPING_FILES: [(DeviceKind, &str); 3] = [
    (DeviceKind::Keyboard, "keyboard.toml"),
    (DeviceKind::Gamepad, "gamepad.toml"),
    (DeviceKind::SpaceMouse, "spacemouse.toml"),
];

impl Mappings {
    /// Loads every device kind's mapping from `dir` (`assets/devices/`). A file that cannot
    /// be used is a problem naming it, and its kind gets a mapping that drives nothing; so
    /// is an input a device does not have (`is_key` says which key names the keyboard has:
    /// the window's toolkit names them). Nothing here stops the other kinds from driving.
    pub fn load(dir: &Path, is_key: fn(&str) -> bool) -> (Self, Vec<MappingError>) {
        let mut problems = Vec::new();
        let mut load = |kind: DeviceKind, file: &str| {
            let path = dir.join(file);
            let known: fn(&str) -> bool = match kind {
                DeviceKind::Keyboard => is_key,
                DeviceKind::Gamepad => crate::gamepad::is_input_name,
                DeviceKind::SpaceMouse => crate::spacemouse::is_input_name,
            };
            match Mapping::load(&path) {
                Ok(mapping) => {
                    if let Some(problem) = mapping.unknown_inputs(known) {
                        problems.push(MappingError { path, problem });
                    }
                    mapping
                }
                Err(e) => {
                    problems.push(e);
                    Mapping::empty(&format!("{} (mapping failed to load)", kind.label()))
                }
            }
        };
        let [keyboard, gamepad, spacemouse] = MAPPING_FILES.map(|(kind, file)| load(kind, file));
        (
            Self {
                keyboard,
                gamepad,
                spacemouse,
            },
            problems,
        )
    }

    /// The mapping of a device kind.
    pub fn of(&self, kind: DeviceKind) -> &Mapping {
        match kind {
            DeviceKind::Keyboard => &self.keyboard,
            DeviceKind::Gamepad => &self.gamepad,
            DeviceKind::SpaceMouse => &self.spacemouse,
        }
    }
}

/// One device as the hub knows it.
#[derive(Clone, Debug)]
pub struct DeviceEntry {
    /// Stable while the device stays plugged in (`keyboard`, `gamepad:0`, `hid:/dev/hidraw3`).
    pub id: String,
    /// What kind of device it is (which mapping it uses).
    pub kind: DeviceKind,
    /// Product name, for the device panel.
    pub name: String,
    /// Its latest published state.
    pub state: DeviceState,
    /// When its axes or buttons last moved.
    pub last_active: Option<Instant>,
    /// Extra detail for the device panel (protocol version, calibration).
    pub detail: String,
    /// Operator adjustment of a measured resting deadzone (1 = as measured).
    pub deadzone_scale: f32,
    /// How it drives the tool (its mapping's mode until the device panel changes it).
    pub mode: ControlMode,
    /// Buttons pressed since the session last read the device, so a tap shorter than a
    /// control period is not lost.
    pressed_since_read: std::collections::BTreeSet<String>,
    /// The operator asked for the resting noise to be measured again.
    pub recalibrate: bool,
}

#[derive(Default)]
struct Devices {
    entries: BTreeMap<String, DeviceEntry>,
    active: Option<String>,
    pinned: bool,
    /// Problems readers reported (a device that failed to open), for the UI.
    problems: Vec<String>,
}

/// One device as the session reads it: its id, kind, control mode and state.
type ReadState = (String, DeviceKind, ControlMode, DeviceState);

/// The shared device table.
#[derive(Clone)]
pub struct InputHub {
    devices: Arc<Mutex<Devices>>,
    mappings: Arc<Mappings>,
}

/// The active device's command for one control step, and every device's mode actions.
#[derive(Clone, Debug, PartialEq)]
pub struct HubInput {
    /// The active device's command, with every device's mode actions and a takeover held
    /// on any device.
    pub mapped: MappedInput,
    /// The device that produced the command (`None`: no device at all).
    pub device: Option<(String, DeviceKind)>,
    /// The driving device is unplugged (the episode should wait for it).
    pub disconnected: bool,
}

impl InputHub {
    /// An empty hub using these mappings.
    pub fn new(mappings: Mappings) -> Self {
        Self {
            devices: Arc::new(Mutex::new(Devices::default())),
            mappings: Arc::new(mappings),
        }
    }

    /// The mappings in use.
    pub fn mappings(&self) -> &Mappings {
        &self.mappings
    }

    fn lock(&self) -> MutexGuard<'_, Devices> {
        self.devices.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Publishes a device's current state (adding the device if new). A device that moves
    /// becomes the active one unless another is pinned.
    pub fn publish(&self, id: &str, kind: DeviceKind, name: &str, state: DeviceState) {
        let mapping = self.mappings.of(kind);
        let moving = deflected(&state, mapping);
        let mut devices = self.lock();
        let entry = devices
            .entries
            .entry(id.to_string())
            .or_insert_with(|| DeviceEntry {
                id: id.to_string(),
                kind,
                name: name.to_string(),
                state: DeviceState::default(),
                last_active: None,
                detail: String::new(),
                deadzone_scale: 1.0,
                mode: mapping.mode,
                recalibrate: false,
                pressed_since_read: Default::default(),
            });
        for (button, &down) in &state.buttons {
            let before = entry.state.buttons.get(button).copied().unwrap_or(false);
            if down && !before {
                entry.pressed_since_read.insert(button.clone());
            }
        }
        if state != entry.state && moving {
            entry.last_active = Some(Instant::now());
        }
        entry.name = name.to_string();
        entry.state = state;
        // A held deadman alone (a gamepad at rest in the hand) does not take over.
        let switch = moving && !devices.pinned && devices.active.as_deref() != Some(id);
        if switch || devices.active.is_none() {
            devices.active = Some(id.to_string());
        }
    }

    /// Sets the detail line of a device.
    pub fn set_detail(&self, id: &str, detail: String) {
        if let Some(entry) = self.lock().entries.get_mut(id) {
            entry.detail = detail;
        }
    }

    /// Scales a device's measured resting deadzone (the device panel's slider).
    pub fn set_deadzone_scale(&self, id: &str, scale: f32) {
        if let Some(entry) = self.lock().entries.get_mut(id) {
            entry.deadzone_scale = scale.clamp(0.0, 10.0);
        }
    }

    /// Drives the tool by velocity or position with this device from now on (the device
    /// panel's choice).
    pub fn set_mode(&self, id: &str, mode: ControlMode) {
        if let Some(entry) = self.lock().entries.get_mut(id) {
            entry.mode = mode;
        }
    }

    /// Asks a device's reader to measure its resting noise again.
    pub fn request_recalibration(&self, id: &str) {
        if let Some(entry) = self.lock().entries.get_mut(id) {
            entry.recalibrate = true;
        }
    }

    /// The deadzone scale of a device, and whether a recalibration was asked for (the request
    /// is consumed).
    pub fn take_calibration_request(&self, id: &str) -> (f32, bool) {
        match self.lock().entries.get_mut(id) {
            Some(entry) => (entry.deadzone_scale, std::mem::take(&mut entry.recalibrate)),
            None => (1.0, false),
        }
    }

    /// Marks a device disconnected (kept in the table so the banner can say which one).
    pub fn disconnect(&self, id: &str) {
        if let Some(entry) = self.lock().entries.get_mut(id) {
            entry.state = DeviceState::default();
        }
    }

    /// A device of `kind` was plugged in as `id`. Entries of that kind left disconnected are
    /// forgotten (a SpaceMouse plugged back in may come back at another path), and if one of
    /// them drove, `id` drives in its place, pinned if it was.
    pub fn plugged_in(&self, id: &str, kind: DeviceKind) {
        let mut devices = self.lock();
        let unplugged: Vec<String> = devices
            .entries
            .values()
            .filter(|e| e.kind == kind && e.id != id && !e.state.connected)
            .map(|e| e.id.clone())
            .collect();
        for old in &unplugged {
            devices.entries.remove(old);
            if devices.active.as_ref() == Some(old) {
                devices.active = Some(id.to_string());
            }
        }
    }

    /// Forgets a device that is gone for good.
    pub fn remove(&self, id: &str) {
        let mut devices = self.lock();
        devices.entries.remove(id);
        if devices.active.as_deref() == Some(id) {
            devices.active = None;
            devices.pinned = false;
        }
    }

    /// Records a reader's problem for the UI.
    pub fn report_problem(&self, problem: String) {
        tracing::warn!("{problem}");
        self.lock().problems.push(problem);
    }

    /// Takes the problems reported since the last call.
    pub fn take_problems(&self) -> Vec<String> {
        std::mem::take(&mut self.lock().problems)
    }

    /// Every known device, and the id of the one driving.
    pub fn snapshot(&self) -> (Vec<DeviceEntry>, Option<String>, bool) {
        let devices = self.lock();
        (
            devices.entries.values().cloned().collect(),
            devices.active.clone(),
            devices.pinned,
        )
    }

    /// Pins the device that drives (`None`: the last one to move drives).
    pub fn pin(&self, id: Option<&str>) {
        let mut devices = self.lock();
        devices.pinned = id.is_some();
        if let Some(id) = id {
            devices.active = Some(id.to_string());
        }
    }

    /// Every device's state for the session's read: buttons pressed since the last read
    /// show as pressed even if already released.
    fn read_states(&self) -> (Vec<ReadState>, Option<String>) {
        let mut devices = self.lock();
        let states = devices
            .entries
            .values_mut()
            .map(|e| {
                let mut state = e.state.clone();
                if state.connected {
                    for button in std::mem::take(&mut e.pressed_since_read) {
                        state.buttons.insert(button, true);
                    }
                }
                (e.id.clone(), e.kind, e.mode, state)
            })
            .collect();
        (states, devices.active.clone())
    }
}

/// Turns the hub's device states into commands, one [`Teleop`] per device (each keeps its
/// own button edges and frame; the gripper's open / closed toggle is shared, so switching
/// devices does not need a double press).
pub struct HubTeleop {
    hub: InputHub,
    teleops: BTreeMap<String, Teleop>,
    gripper_closed: bool,
}

impl HubTeleop {
    /// Commands from `hub`'s devices.
    pub fn new(hub: InputHub) -> Self {
        Self {
            hub,
            teleops: BTreeMap::new(),
            gripper_closed: false,
        }
    }

    /// Sets the shared gripper toggle (after a reset opened the gripper, say), so the next
    /// toggle press changes the gripper rather than repeating what it already does.
    pub fn set_gripper_closed(&mut self, closed: bool) {
        self.gripper_closed = closed;
    }

    /// The command of the active device; mode actions (record, reset) of every device.
    pub fn update(&mut self) -> HubInput {
        let (states, active) = self.hub.read_states();
        let mut actions: Vec<ModeAction> = Vec::new();
        let mut takeover_held = false;
        let mut chosen: Option<(MappedInput, String, DeviceKind, bool)> = None;
        for (id, kind, mode, state) in states {
            let connected = state.connected;
            let mapping = self.hub.mappings.of(kind).clone();
            let teleop = self
                .teleops
                .entry(id.clone())
                .or_insert_with(|| Teleop::new(mapping));
            teleop.set_gripper_closed(self.gripper_closed);
            teleop.set_mode(mode);
            let mapped = teleop.update(&state);
            takeover_held |= mapped.takeover_held;
            if active.as_deref() == Some(id.as_str()) {
                self.gripper_closed = teleop.gripper_closed();
                chosen = Some((mapped, id, kind, !connected));
            } else {
                actions.extend(
                    mapped
                        .actions
                        .iter()
                        .filter(|a| !matches!(a, ModeAction::Frame(_)))
                        .copied(),
                );
            }
        }
        match chosen {
            Some((mut mapped, id, kind, disconnected)) => {
                mapped.actions.extend(actions);
                mapped.takeover_held = takeover_held;
                HubInput {
                    mapped,
                    device: Some((id, kind)),
                    disconnected,
                }
            }
            None => HubInput {
                mapped: MappedInput {
                    command: Default::default(),
                    offset: None,
                    actions,
                    held: Some("no input device"),
                    takeover_held,
                },
                device: None,
                disconnected: false,
            },
        }
    }
}

/// Whether the device asks the robot to move: a mapped axis deflected past its deadzone, or
/// a gripper button pressed, with the deadman held if the mapping needs one. Deadman and
/// session buttons (record, reset, frame) do not count, so pressing record on the keyboard
/// does not take control from a gamepad, nor does a pad's stick moved without the deadman.
fn deflected(state: &DeviceState, mapping: &Mapping) -> bool {
    if !state.connected {
        return false;
    }
    let deadman = mapping
        .buttons
        .iter()
        .any(|b| b.role == ButtonRole::Deadman && state.pressed(&b.button));
    if mapping.require_deadman && !deadman {
        return false;
    }
    let axis = mapping.axes.iter().any(|a| {
        state
            .axes
            .get(&a.axis)
            .is_some_and(|v| v.abs() > a.deadzone.max(0.05))
    });
    let button = mapping.buttons.iter().any(|b| {
        matches!(
            b.role,
            ButtonRole::GripperToggle | ButtonRole::GripperOpen | ButtonRole::GripperClose
        ) && state.pressed(&b.button)
    });
    axis || button
}
