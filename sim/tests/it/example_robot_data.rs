//! Robots from PyPI's `example-robot-data` wheel (BSD-3-Clause; the SO-ARM descriptions
//! Apache-2.0, from TheRobotStudio): LeRobot's SO-100 and SO-101 with their single jaw, and
//! Wonik's Allegro hand. Nothing is vendored: the files are found through Python. CI
//! installs the wheel and sets `TANDEM_REQUIRE_PYTHON`, so a missing one fails there;
//! elsewhere the test says it skips.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tandem_sim::env::{Env, EnvConfig, LoadedRobot, RobotChoice};
use tandem_sim::robot_check::check;
use tandem_sim::task::TaskKind;

/// The wheel's robots folder: `EXAMPLE_ROBOT_DATA`, else where Python installs the wheel;
/// `None` after saying the test skips.
fn robots_or_skip() -> Option<PathBuf> {
    crate::common::python_folder_or_skip(
        "EXAMPLE_ROBOT_DATA",
        "import os, sysconfig; print(os.path.join(sysconfig.get_paths()['purelib'], \
         'cmeel.prefix', 'share', 'example-robot-data', 'robots'))",
        "example-robot-data",
    )
}

/// The lift scene around the robot at `urdf`, as `tandem record --urdf` builds it.
fn lift_env(urdf: &Path, seed: u64) -> (LoadedRobot, Env) {
    let loaded = LoadedRobot::load(urdf, None).expect("loads");
    let env = Env::with_robot(
        EnvConfig::new(TaskKind::Lift, seed),
        Arc::new(loaded.description.clone()),
        loaded.profile.profile.setup(),
    )
    .expect("builds");
    (loaded, env)
}

#[test]
fn the_so_arms_single_jaw_is_found_and_opens_and_closes() {
    let Some(robots) = robots_or_skip() else {
        return;
    };
    for name in ["so100", "so101"] {
        let urdf = robots.join(format!("so_arm_description/urdf/{name}.urdf"));
        let (loaded, mut env) = lift_env(&urdf, 0);
        let profile = &loaded.profile.profile;
        assert_eq!(
            profile.gripper.as_ref().map(|g| g.joint.as_str()),
            Some("gripper"),
            "{name}: {:#?}",
            loaded.profile.notes
        );
        assert!(
            loaded
                .profile
                .notes
                .iter()
                .any(|n| n.contains("single jaw")),
            "{name}: {:#?}",
            loaded.profile.notes
        );
        // The tool point sits between the jaws, where the URDF has no link.
        assert!(profile.tool_offset.is_some(), "{name}: {profile:#?}");
        // The cube starts inside the reach measured from home: every corner of its region.
        let layout = profile.lift.expect("a layout nearer the base");
        let [near, far] = layout.reach.expect("the reach measured");
        for x in layout.cube_x {
            for y in layout.cube_y {
                let r = x.hypot(y);
                assert!(
                    (near - 0.005..=far + 0.005).contains(&r),
                    "{name}: corner at {r} m of {near}–{far}"
                );
            }
        }
        assert!(far < 0.45, "{name} reaches {far} m: no Panda");
        // What was inferred reads back as written, and rebuilds the same scene.
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("profile.tandem.toml");
        std::fs::write(&file, profile.to_toml()).expect("write");
        let read = tandem_sim::profile::RobotProfile::load(&file).expect("reads");
        assert_eq!(&read, profile, "{name}");
        // Told that its reach is a sliver, the lift refuses it with the figures.
        let mut narrow = profile.clone();
        narrow.lift = Some(tandem_sim::task::lift::Layout {
            reach: Some([0.2, 0.23]),
            ..layout
        });
        std::fs::write(&file, narrow.to_toml()).expect("write");
        let choice = RobotChoice::Urdf {
            path: urdf.clone(),
            profile: Some(file.clone()),
        };
        let refused = Env::for_choice(TaskKind::Lift, &choice, 0)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            refused.contains("cannot do the lift task") && refused.contains("0.20–0.23 m"),
            "{refused}"
        );
        let report = check(&mut env).expect("checks");
        // Five arm joints: the controller tracks the tool's position first (with the whole
        // pose, it stalled: 0.25 at best), and says what stops a push.
        let best = ["+x", "-x", "+y", "-y", "+z", "-z"]
            .iter()
            .filter_map(|a| report.axis(a))
            .map(|a| a.ratio())
            .fold(0.0, f32::max);
        assert!(best > 0.75, "{name}: {report:#?}");
        let limits: Vec<&str> = report
            .axes
            .iter()
            .filter_map(|a| a.limited_by.as_deref())
            .filter(|why| why.contains("limit"))
            .collect();
        assert!(!limits.is_empty(), "{name}: {report:#?}");
        for why in limits {
            let joint = why.split('`').nth(1).expect("a joint named");
            assert!(
                loaded.description.joint_index(joint).is_some(),
                "{name}: {why}"
            );
        }
        let [open, closed] = report.gripper.expect("a gripper");
        assert!(
            (0.03..0.12).contains(&open) && closed < 0.005,
            "{name}: opens {open} m, closes to {closed} m"
        );
    }
}

#[test]
fn the_lift_refuses_the_so_arms_saying_how_high_their_tools_point_down() {
    let Some(robots) = robots_or_skip() else {
        return;
    };
    // How high each tool rises pointing down from the cube's height (m above the table),
    // measured from its inferred home: below the lift's 13.5 cm hover.
    for (name, measured) in [("so100", 0.096), ("so101", 0.094)] {
        let urdf = robots.join(format!("so_arm_description/urdf/{name}.urdf"));
        let refused = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&urdf), 0)
            .err()
            .expect("refused")
            .to_string();
        let height: f32 = refused
            .split("rises no higher than ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{name}: no height in {refused}"));
        assert!(
            refused.contains("cannot do the lift task")
                && refused.contains("below the 0.135 m the lift hovers at")
                && (height - measured).abs() < 0.005,
            "{name}: {refused}"
        );
    }
}

#[test]
fn the_expert_lifts_with_a_second_published_panda_on_18_of_20_seeds() {
    let Some(robots) = robots_or_skip() else {
        return;
    };
    let urdf = robots.join("panda_description/urdf/panda.urdf");
    let lifted = crate::common::seeds_lifted(&urdf, 0..20);
    assert!(lifted.len() >= 18, "lifted on seeds {lifted:?}");
}

#[test]
fn a_hand_is_refused_for_want_of_a_gripper_with_its_tool_at_the_palm() {
    let Some(robots) = robots_or_skip() else {
        return;
    };
    let urdf = robots.join("allegro_hand_description/urdf/allegro_right_hand.urdf");
    let loaded = LoadedRobot::load(&urdf, None).expect("loads");
    assert!(loaded.profile.profile.gripper.is_none());
    assert_eq!(loaded.profile.profile.tcp_link, "palm_link");
    let refused = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&urdf), 0)
        .err()
        .expect("refused")
        .to_string();
    assert!(refused.contains("needs a gripper"), "{refused}");
}
