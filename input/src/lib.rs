//! Tandem's input layer, kept apart from the GUI so it is tested without a window.
//!
//! - [`mapping`]: device mappings (`assets/devices/*.toml`): gains, deadzones, expo, roles.
//! - [`teleop`]: device states through a mapping into the teleop command.
//! - [`spacemouse`]: 3Dconnexion HID reports, device matching and resting-noise calibration.
//! - [`spacenav`]: the spacenavd socket client (protocol v0 and v1), Unix only.
//!
//! Still to come (issue 4): the keyboard, gilrs and hidapi device readers, and the device
//! panel that shows them.

pub mod mapping;
pub mod spacemouse;
#[cfg(unix)]
pub mod spacenav;
pub mod teleop;
