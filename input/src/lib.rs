//! Tandem's input layer, kept apart from the GUI so it is tested without a window.
//!
//! - [`mapping`]: device mappings (`assets/devices/*.toml`): gains, deadzones, expo, roles.
//! - [`teleop`]: device states through a mapping into the teleop command.
//! - [`spacemouse`]: 3Dconnexion HID reports, device matching and resting-noise calibration.
//! - [`spacenav`]: the spacenavd socket client (protocol v0 and v1), Unix only.
//! - [`keyboard`]: held keys as a device state.
//! - [`hub`]: every connected device in one table, and the command of the one driving.
//! - [`readers`]: the gamepad (gilrs), SpaceMouse HID (hidapi) and spacenavd reader threads.

pub mod hub;
pub mod keyboard;
pub mod mapping;
pub mod readers;
pub mod spacemouse;
#[cfg(unix)]
pub mod spacenav;
pub mod teleop;
