//! Tandem's simulation core.
//!
//! - [`description`]: robots read from URDF and validated ([`mesh`] loads their meshes,
//!   [`xacro`] expands what a URDF may still hold of xacro);
//! - [`profile`]: what a robot needs beyond its URDF (tool, home, gripper, base), read from a
//!   profile or inferred ([`jaw`] measures a single-jaw gripper); [`robot_check`] drives the
//!   teleop pattern and reports it;
//! - [`world`]: the rapier world, stepped at a fixed physics rate, with snapshots;
//! - [`robot`]: a description built into the world as a multibody with joint motors;
//! - [`control`]: the teleop command and the controllers that turn it into joint targets;
//! - [`task`]: scenes with success and failure predicates, and their scripted [`expert`]s;
//! - [`env`](mod@env): all of it stepped at the control rate, the API every front end drives;
//! - [`scene`]: what there is to draw, posed in the world.
//!
//! Nothing here knows about windows, devices or files other than its assets.

pub mod assets;
pub mod control;
pub mod description;
pub mod env;
pub mod expert;
pub mod files;
pub mod jaw;
pub mod mesh;
pub mod profile;
pub mod robot;
pub mod robot_check;
pub mod rollout;
pub mod scene;
pub mod task;
pub mod world;
pub mod xacro;

/// Rigid transforms, vectors and matrices as the simulation uses them (rapier's glam types),
/// so front ends can name them without depending on rapier.
pub use rapier3d::glamx::{Mat3, Mat4, Vec4};
pub use rapier3d::math::{Pose, Rotation, Vector};
