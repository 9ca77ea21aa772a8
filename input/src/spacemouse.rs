//! 3Dconnexion SpaceMouse over HID: which devices are SpaceMice, their input reports (the
//! older split translation / rotation reports and the newer combined one), and a resting-
//! noise deadzone measured when the device connects.
//!
//! Report layouts (little-endian signed 16-bit values, about ±350 at full deflection):
//! - id 1, 6 data bytes: translation x, y, z; id 2, 6 bytes: rotation x, y, z;
//! - id 1, 12 data bytes: translation then rotation in one report (newer devices);
//! - id 3: button bitmask, bit i = button i.

use crate::teleop::DeviceState;

/// 3Dconnexion's USB vendor id.
pub const VENDOR_3DCONNEXION: u16 = 0x256f;
/// Logitech's vendor id, used by older 3Dconnexion devices.
pub const VENDOR_LOGITECH: u16 = 0x046d;
/// HID usage page and usage of a multi-axis controller (Generic Desktop / Multi-axis).
const USAGE_PAGE_GENERIC_DESKTOP: u16 = 0x01;
const USAGE_MULTI_AXIS_CONTROLLER: u16 = 0x08;

/// Full-scale deflection in device units.
pub const FULL_SCALE: f32 = 350.0;

/// Axis names in [`DeviceState::axes`].
pub const AXES: [&str; 6] = ["tx", "ty", "tz", "rx", "ry", "rz"];

/// Whether a SpaceMouse mapping can read `name`: an axis, or `button0` … `button31`.
pub fn is_input_name(name: &str) -> bool {
    AXES.contains(&name)
        || name
            .strip_prefix("button")
            .and_then(|n| n.parse::<u8>().ok())
            .is_some_and(|n| n < 32 && name == format!("button{n}"))
}

/// Whether a HID interface is a SpaceMouse: by vendor and by the multi-axis-controller usage,
/// not by a fixed list of products.
pub fn is_spacemouse(vendor_id: u16, usage_page: u16, usage: u16) -> bool {
    matches!(vendor_id, VENDOR_3DCONNEXION | VENDOR_LOGITECH)
        && usage_page == USAGE_PAGE_GENERIC_DESKTOP
        && usage == USAGE_MULTI_AXIS_CONTROLLER
}

/// One parsed input report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Report {
    /// Translation x, y, z (raw device units).
    Translation([i16; 3]),
    /// Rotation x, y, z (raw device units).
    Rotation([i16; 3]),
    /// Translation then rotation.
    Combined([i16; 6]),
    /// Bit i set = button i held.
    Buttons(u32),
}

/// Parses a report as read from the device (report id first). Unknown ids and short reports
/// give `None`; they are skipped, not errors (devices send vendor reports too).
pub fn parse_report(bytes: &[u8]) -> Option<Report> {
    let (&id, data) = bytes.split_first()?;
    let value = |i: usize| -> Option<i16> {
        let b = data.get(2 * i..2 * i + 2)?;
        Some(i16::from_le_bytes([b[0], b[1]]))
    };
    let three = |offset: usize| -> Option<[i16; 3]> {
        Some([value(offset)?, value(offset + 1)?, value(offset + 2)?])
    };
    match id {
        1 if data.len() >= 12 => {
            let (t, r) = (three(0)?, three(3)?);
            Some(Report::Combined([t[0], t[1], t[2], r[0], r[1], r[2]]))
        }
        1 => three(0).map(Report::Translation),
        2 => three(0).map(Report::Rotation),
        3 if !data.is_empty() => {
            let mut bits = [0u8; 4];
            for (dst, src) in bits.iter_mut().zip(data) {
                *dst = *src;
            }
            Some(Report::Buttons(u32::from_le_bytes(bits)))
        }
        _ => None,
    }
}

/// The SpaceMouse's latest raw values, updated report by report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SpaceMouse {
    /// Raw tx, ty, tz, rx, ry, rz.
    pub raw: [i16; 6],
    /// Button bitmask: bit i set = button i held.
    pub buttons: u32,
    /// Raw magnitude below which an axis reads zero (resting noise).
    pub rest_deadzone: [i16; 6],
}

impl SpaceMouse {
    /// Applies one report.
    pub fn apply(&mut self, report: Report) {
        match report {
            Report::Translation(t) => self.raw[..3].copy_from_slice(&t),
            Report::Rotation(r) => self.raw[3..].copy_from_slice(&r),
            Report::Combined(all) => self.raw = all,
            Report::Buttons(b) => self.buttons = b,
        }
    }

    /// The state the input layer maps: axes normalised to [-1, 1] after the resting-noise
    /// deadzone, buttons as `button0`, `button1`, ...
    pub fn state(&self, button_count: u32) -> DeviceState {
        let mut state = DeviceState::connected();
        for (i, name) in AXES.iter().enumerate() {
            let raw = self.raw[i];
            let v = if raw.unsigned_abs() <= self.rest_deadzone[i].unsigned_abs() {
                0.0
            } else {
                (f32::from(raw) / FULL_SCALE).clamp(-1.0, 1.0)
            };
            state.axes.insert(name.to_string(), v);
        }
        for b in 0..button_count.min(32) {
            state
                .buttons
                .insert(format!("button{b}"), self.buttons & (1 << b) != 0);
        }
        state
    }
}

/// Measures the resting noise over the first reports after connecting (hands off). A puck
/// at rest may send few reports or none, so the reader also ends the measurement after
/// [`RestCalibration::WINDOW`]; a hand on the cap meanwhile cannot widen the deadzone past
/// [`RestCalibration::MAX_DEADZONE`].
#[derive(Clone, Debug, Default)]
pub struct RestCalibration {
    peak: [i16; 6],
    samples: u32,
}

impl RestCalibration {
    /// Reports to collect before the deadzone is set.
    pub const SAMPLES: u32 = 50;
    /// The longest the measurement lasts, however few reports came.
    pub const WINDOW: std::time::Duration = std::time::Duration::from_secs(1);
    /// The widest measured deadzone: a tenth of full scale (resting noise is a few units;
    /// more means the cap was touched).
    pub const MAX_DEADZONE: i16 = (FULL_SCALE / 10.0) as i16;
    /// Margin over the largest resting value seen.
    const MARGIN: f32 = 1.5;

    /// Adds the device's raw values at rest.
    pub fn add(&mut self, raw: &[i16; 6]) {
        for (peak, &v) in self.peak.iter_mut().zip(raw) {
            *peak = (*peak).max(v.saturating_abs());
        }
        self.samples += 1;
    }

    /// The deadzone once enough samples were seen.
    pub fn deadzone(&self) -> Option<[i16; 6]> {
        (self.samples >= Self::SAMPLES).then(|| self.finish())
    }

    /// The deadzone from the samples seen so far (none: the narrowest), between 2 units and
    /// [`Self::MAX_DEADZONE`] on every axis.
    pub fn finish(&self) -> [i16; 6] {
        self.peak
            .map(|p| ((f32::from(p) * Self::MARGIN).ceil() as i16).clamp(2, Self::MAX_DEADZONE))
    }
}

/// One SpaceMouse's reports turned into device states: its resting noise is measured over the
/// first [`RestCalibration::SAMPLES`] reports (hands off) and becomes its deadzone, which the
/// operator can scale or measure again.
#[derive(Clone, Debug)]
pub struct SpaceMouseReader {
    mouse: SpaceMouse,
    calibration: RestCalibration,
    /// When the current measurement began.
    calibration_started: std::time::Instant,
    measured: Option<[i16; 6]>,
    scale: f32,
    buttons_seen: u32,
}

impl Default for SpaceMouseReader {
    fn default() -> Self {
        Self {
            mouse: SpaceMouse::default(),
            calibration: RestCalibration::default(),
            calibration_started: std::time::Instant::now(),
            measured: None,
            scale: 1.0,
            // Every SpaceMouse has at least two buttons; more appear as they are pressed.
            buttons_seen: 2,
        }
    }
}

impl SpaceMouseReader {
    /// Applies one HID report; `false` if it is not a SpaceMouse report.
    pub fn on_report(&mut self, bytes: &[u8]) -> bool {
        let Some(report) = parse_report(bytes) else {
            return false;
        };
        self.mouse.apply(report);
        if self.mouse.buttons != 0 {
            self.buttons_seen = self
                .buttons_seen
                .max(32 - self.mouse.buttons.leading_zeros());
        }
        if self.measured.is_none() {
            self.calibration.add(&self.mouse.raw);
            self.measured = self.calibration.deadzone();
            self.apply_deadzone();
        }
        true
    }

    /// The resting deadzone measured, once the calibration is done.
    pub fn measured_deadzone(&self) -> Option<[i16; 6]> {
        self.measured
    }

    /// Ends the measurement with what it has once [`RestCalibration::WINDOW`] has passed
    /// since it began (a puck at rest may send nothing); the device reader calls this as time
    /// goes by, with `now`.
    pub fn end_calibration_if_due(&mut self, now: std::time::Instant) {
        let due =
            now.saturating_duration_since(self.calibration_started) >= RestCalibration::WINDOW;
        if self.measured.is_none() && due {
            self.measured = Some(self.calibration.finish());
            self.apply_deadzone();
        }
    }

    /// Scales the measured deadzone (1 = as measured).
    pub fn set_scale(&mut self, scale: f32) {
        self.scale = scale.clamp(0.0, 10.0);
        self.apply_deadzone();
    }

    /// Forgets the measurement and measures again from the next report.
    pub fn recalibrate(&mut self) {
        self.calibration = RestCalibration::default();
        self.calibration_started = std::time::Instant::now();
        self.measured = None;
        self.apply_deadzone();
    }

    /// The state the input layer maps; the axes read zero while the resting noise is
    /// measured, so the noise cannot move the robot.
    pub fn state(&self) -> DeviceState {
        let mut state = self.mouse.state(self.buttons_seen);
        if self.measured.is_none() {
            state.axes.values_mut().for_each(|v| *v = 0.0);
        }
        state
    }

    fn apply_deadzone(&mut self) {
        self.mouse.rest_deadzone = self
            .measured
            .map(|d| d.map(|v| (f32::from(v) * self.scale).round() as i16))
            .unwrap_or([0; 6]);
    }
}
