//! The crate's integration tests, one module per file in one binary: every test binary
//! links the whole dependency tree, so one per crate keeps the test build short.

mod common;
mod determinism;
mod example_robot_data;
mod experts;
mod grasp;
mod ik;
mod joints;
mod maker_urdfs;
mod own_robots;
mod random_commands;
mod urdf;
