//! Robots as their makers publish them, from `pybullet_data` (PyPI's `pybullet` wheel, zlib;
//! the Panda's model Apache-2.0): a Franka Panda, a UFactory xArm 6 with its linkage gripper
//! (a xacro-generated URDF, its macros left in comments), a KUKA iiwa and a Clearpath Husky.
//! Nothing is vendored: the files are found through Python. CI installs the wheel and sets
//! `TANDEM_REQUIRE_PYTHON`, so a missing one fails there; elsewhere the test says it skips.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tandem_sim::env::{Env, EnvConfig, LoadedRobot, RobotChoice};
use tandem_sim::profile::BaseKind;
use tandem_sim::robot_check::{RobotCheck, check};
use tandem_sim::task::TaskKind;

/// `pybullet_data`'s folder: `PYBULLET_DATA`, else where Python finds the package; `None`
/// after saying the test skips.
fn pybullet_data_or_skip() -> Option<PathBuf> {
    crate::common::python_folder_or_skip(
        "PYBULLET_DATA",
        "import pybullet_data; print(pybullet_data.getDataPath())",
        "pybullet",
    )
}

/// The robot at `urdf` loaded as `tandem robot check` loads it, on the scene its base fits.
fn checked(urdf: &Path) -> (LoadedRobot, RobotCheck) {
    let loaded = LoadedRobot::load(urdf, None).expect("loads");
    let task = match loaded.profile.profile.base {
        BaseKind::Mobile => TaskKind::Door,
        BaseKind::Fixed => TaskKind::Lift,
    };
    let mut env = Env::with_robot(
        EnvConfig::new(task, 0),
        Arc::new(loaded.description.clone()),
        loaded.profile.profile.setup(),
    )
    .expect("builds");
    let report = check(&mut env).expect("checks");
    (loaded, report)
}

fn ratio(report: &RobotCheck, axis: &str) -> f32 {
    report.axis(axis).map_or(0.0, |a| a.ratio())
}

#[test]
fn published_robots_load_find_their_gripper_and_base_and_drive() {
    let Some(data) = pybullet_data_or_skip() else {
        return;
    };

    // The Panda (OBJ meshes): its fingers, a ready home, clean straight pushes.
    let (panda, report) = checked(&data.join("franka_panda/panda.urdf"));
    let gripper = panda
        .profile
        .profile
        .gripper
        .as_ref()
        .map(|g| g.joint.as_str());
    assert_eq!(gripper, Some("panda_finger_joint1"));
    for axis in ["+x", "-x", "+y", "-y", "+z", "-z"] {
        assert!(ratio(&report, axis) > 0.85, "{axis}: {report:#?}");
    }
    let [open, closed] = report.gripper.expect("a gripper");
    assert!(open > 0.075 && closed < 0.005, "{open} {closed}");

    // The xArm 6 with UFactory's gripper (STL meshes): the revolute linkage, its 86 mm stroke.
    let (xarm, report) = checked(&data.join("xarm/xarm6_with_gripper.urdf"));
    let gripper = xarm
        .profile
        .profile
        .gripper
        .as_ref()
        .map(|g| g.joint.as_str());
    assert_eq!(gripper, Some("drive_joint"));
    let [open, closed] = report.gripper.expect("a gripper");
    assert!(
        (0.08..0.095).contains(&open) && closed < 0.005,
        "{open} {closed}"
    );
    for axis in ["+x", "-x", "+y", "-y", "+z", "-z"] {
        assert!(ratio(&report, axis) > 0.3, "{axis}: {report:#?}");
    }

    // The iiwa: no gripper, so the lift task refuses it with the reason; it drives.
    let iiwa = data.join("kuka_iiwa/model.urdf");
    let refused = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&iiwa), 0)
        .err()
        .expect("refused")
        .to_string();
    assert!(refused.contains("needs a gripper"), "{refused}");
    let (_, report) = checked(&iiwa);
    for axis in ["-x", "+y", "-y", "-z"] {
        assert!(ratio(&report, axis) > 0.85, "{axis}: {report:#?}");
    }

    // The Husky (STL meshes): a differential-drive base found from its wheels.
    let (husky, report) = checked(&data.join("husky/husky.urdf"));
    assert_eq!(husky.profile.profile.base, BaseKind::Mobile);
    assert!(ratio(&report, "base forward") > 0.7, "{report:#?}");
    assert!(ratio(&report, "base yaw") > 0.9, "{report:#?}");
}

#[test]
fn the_expert_lifts_with_pybullets_panda_on_18_of_20_seeds() {
    let Some(data) = pybullet_data_or_skip() else {
        return;
    };
    let lifted = crate::common::seeds_lifted(&data.join("franka_panda/panda.urdf"), 0..20);
    assert!(lifted.len() >= 18, "lifted on seeds {lifted:?}");
    // Seed 4's approach cannot line up with the first pair of faces in time: it turns to the
    // other pair, whose yaw stays put (it timed out when that yaw moved with the tool's).
    assert!(lifted.contains(&4), "lifted on seeds {lifted:?}");
}
