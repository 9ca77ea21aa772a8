//! The built-in robots and where their files are.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::Pose;
use crate::profile::BaseKind;

/// The `assets/` folder of this repository (robots, scenes, device mappings).
///
/// `TANDEM_ASSETS` overrides it, for an installed binary that lives away from its sources.
pub fn assets_dir() -> PathBuf {
    std::env::var_os("TANDEM_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets")))
}

/// The robots that ship with Tandem (named in snake case, by serde and strum alike).
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::EnumIter,
    strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum BuiltinRobot {
    /// A 7-DoF arm with the Franka Panda's kinematics and a parallel gripper.
    Arm7,
    /// A differential-drive base carrying the same arm, with a head camera.
    MobileArm,
}

/// What the simulator needs to know about a robot beyond its URDF.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSetup {
    /// The link whose origin is the tool centre point (moved by `tool_offset`).
    pub tcp_link: String,
    /// Where the tool centre point is in `tcp_link`'s frame, when not at its origin.
    pub tool_offset: Option<Pose>,
    /// The driver joint of a parallel gripper (the other finger mimics it).
    pub gripper_joint: Option<String>,
    /// Home posture: joint name and position, for the arm joints.
    pub home: Vec<(String, f32)>,
    /// Cameras mounted on the robot: camera name and the link that is its optical frame
    /// (z forward, x right, y down).
    pub cameras: Vec<(String, String)>,
    /// Whether the robot is bolted down or drives on a base.
    pub base: BaseKind,
    /// Where the lift's cube starts, when not where the built-in arm has it.
    pub lift_layout: Option<crate::task::lift::Layout>,
}

/// The Panda's "ready" posture: tool pointing down in front of the base.
pub const ARM7_HOME: [f32; 7] = [
    0.0,
    -std::f32::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f32::consts::FRAC_PI_4,
    0.0,
    std::f32::consts::FRAC_PI_2,
    std::f32::consts::FRAC_PI_4,
];

impl BuiltinRobot {
    /// The name used on the command line and in episode files.
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Path of the robot's URDF.
    pub fn urdf_path(self) -> PathBuf {
        assets_dir()
            .join("robots")
            .join(format!("{}.urdf", self.name()))
    }

    /// Tool, gripper, home posture and cameras.
    pub fn setup(self) -> RobotSetup {
        let home = ARM7_HOME
            .iter()
            .enumerate()
            .map(|(i, &q)| (format!("joint{}", i + 1), q))
            .collect();
        let mut cameras = vec![("wrist".to_string(), "wrist_camera".to_string())];
        if self == BuiltinRobot::MobileArm {
            cameras.push(("head".to_string(), "head_camera".to_string()));
        }
        RobotSetup {
            tcp_link: "tcp".to_string(),
            tool_offset: None,
            lift_layout: None,
            gripper_joint: Some("finger_joint1".to_string()),
            home,
            cameras,
            base: if self == BuiltinRobot::MobileArm {
                BaseKind::Mobile
            } else {
                BaseKind::Fixed
            },
        }
    }
}
