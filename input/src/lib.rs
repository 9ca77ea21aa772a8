//! Tandem's input layer, kept apart from the GUI so it is tested without a window.
//!
//! - [`mapping`]: device mappings (`assets/devices/*.toml`): gains, deadzones, expo, roles.
//! - [`teleop`]: device states through a mapping into the teleop command.
//! - [`spacemouse`]: 3Dconnexion HID reports, device matching and resting-noise calibration.
//! - [`spacenav`]: the spacenavd socket client (protocol v0 and v1), Unix only.
//! - [`keyboard`]: held keys as a device state.
//! - [`gamepad`]: a gamepad's input names and its D-pad as axes.
//! - [`hub`]: every connected device in one table, and the command of the one driving.
//!
//! The threads that read real devices into the hub are `tandem-devices`.

pub mod gamepad;
pub mod hub;
pub mod keyboard;
pub mod mapping;
pub mod spacemouse;
#[cfg(unix)]
pub mod spacenav;
pub mod teleop;
