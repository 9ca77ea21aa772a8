//! Operators' own robots: what the simulator infers from a URDF alone, what a profile beside
//! it says, and how it refuses or stops instead of driving the wrong robot or writing NaN.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};

use std::sync::Arc;
use tandem_command::TeleopCommand;

use rapier3d::prelude::Vector;
use tandem_sim::assets::BuiltinRobot;
use tandem_sim::description::RobotDescription;
use tandem_sim::env::{Env, EnvConfig, LoadedRobot, RobotChoice};
use tandem_sim::profile::{BaseKind, ProfileSource, profile_path_for};
use tandem_sim::robot_check::{RobotCheck, check};
use tandem_sim::task::{FailureReason, TaskKind};

/// A link with a box visual and collision, its mass and a matching inertia.
fn link(name: &str, mass: f32, size: f32) -> String {
    let i = mass * size * size / 6.0;
    format!(
        r#"<link name="{name}"><inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>
<visual><geometry><box size="{size} {size} {size}"/></geometry></visual>
<collision><geometry><box size="{size} {size} {size}"/></geometry></collision></link>
"#
    )
}

/// A joint: `kind` revolute / continuous / prismatic / fixed, its origin and axis.
fn joint(
    name: &str,
    kind: &str,
    parent: &str,
    child: &str,
    xyz: &str,
    axis: &str,
    limits: &str,
) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>{limits}</joint>
"#
    )
}

fn limit(lo: f32, hi: f32, effort: f32) -> String {
    format!(r#"<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="2.5"/>"#)
}

/// A six-axis arm laid out like a UFactory xArm 6: at zero it stretches forward along the
/// table, its tool pointing forward (a useless home); every joint turns ±2π but the elbow.
/// With `fingers`, a parallel gripper of two prismatic fingers (the second mimicking the
/// first) after the wrist.
fn xarm_like(fingers: bool) -> String {
    let tau = std::f32::consts::TAU;
    let turn = limit(-tau, tau, 50.0);
    let mut body = String::new();
    for (name, mass) in [
        ("link_base", 2.0),
        ("link1", 2.0),
        ("link2", 2.0),
        ("link3", 1.5),
        ("link4", 1.2),
        ("link5", 1.0),
        ("link6", 0.6),
    ] {
        body += &link(name, mass, 0.08);
    }
    body += r#"<link name="link_eef"/>"#;
    body += &joint(
        "joint1",
        "revolute",
        "link_base",
        "link1",
        "0 0 0.267",
        "0 0 1",
        &turn,
    );
    body += &joint(
        "joint2",
        "revolute",
        "link1",
        "link2",
        "0 0 0",
        "0 1 0",
        &limit(-2.05, 2.09, 50.0),
    );
    body += &joint(
        "joint3",
        "revolute",
        "link2",
        "link3",
        "0.29 0 0",
        "0 1 0",
        &limit(-3.9, 0.19, 32.0),
    );
    body += &joint(
        "joint4",
        "revolute",
        "link3",
        "link4",
        "0.0775 0 0",
        "1 0 0",
        &turn,
    );
    body += &joint(
        "joint5",
        "revolute",
        "link4",
        "link5",
        "0.2 0 0",
        "0 1 0",
        &limit(-1.69, std::f32::consts::PI, 32.0),
    );
    body += &joint(
        "joint6",
        "revolute",
        "link5",
        "link6",
        "0.076 0 0",
        "1 0 0",
        &turn,
    );
    body += &joint(
        "joint_eef",
        "fixed",
        "link6",
        "link_eef",
        "0.1 0 0",
        "1 0 0",
        "",
    );
    if fingers {
        body += &link("left_finger", 0.05, 0.02);
        body += &link("right_finger", 0.05, 0.02);
        body += &joint(
            "left_finger_joint",
            "prismatic",
            "link6",
            "left_finger",
            "0.08 0 0",
            "0 1 0",
            &limit(0.0, 0.04, 30.0),
        );
        body += &joint(
            "right_finger_joint",
            "prismatic",
            "link6",
            "right_finger",
            "0.08 0 0",
            "0 -1 0",
            &limit(0.0, 0.04, 30.0),
        )
        .replace("</joint>", r#"<mimic joint="left_finger_joint"/></joint>"#);
    }
    format!(r#"<?xml version="1.0"?><robot name="xarm_like">{body}</robot>"#)
}

/// The xArm-like arm with a gripper laid out like UFactory's: a revolute `drive_joint`
/// turns the left outer knuckle; the right knuckle, both fingers (counter-turning to stay
/// parallel) and both inner knuckles mimic it. Open at 0, closed at 0.85 rad.
fn xarm_with_linkage_gripper() -> String {
    let mut gripper = String::new();
    for name in [
        "left_outer_knuckle",
        "right_outer_knuckle",
        "left_finger",
        "right_finger",
        "left_inner_knuckle",
        "right_inner_knuckle",
    ] {
        gripper += &link(name, 0.03, 0.015);
    }
    let range = limit(0.0, 0.85, 10.0);
    let mimic = |m: f32| format!(r#"<mimic joint="drive_joint" multiplier="{m}" offset="0"/>"#);
    let with = |joint: String, m: f32| joint.replace("</joint>", &format!("{}</joint>", mimic(m)));
    gripper += &joint(
        "drive_joint",
        "revolute",
        "link6",
        "left_outer_knuckle",
        "0.04 0.045 0",
        "0 0 -1",
        &range,
    );
    gripper += &with(
        joint(
            "right_outer_knuckle_joint",
            "revolute",
            "link6",
            "right_outer_knuckle",
            "0.04 -0.045 0",
            "0 0 1",
            &range,
        ),
        1.0,
    );
    for (side, axis) in [("left", "0 0 1"), ("right", "0 0 -1")] {
        gripper += &with(
            joint(
                &format!("{side}_finger_joint"),
                "revolute",
                &format!("{side}_outer_knuckle"),
                &format!("{side}_finger"),
                "0.05 0 0",
                axis,
                &limit(-0.85, 0.0, 10.0),
            ),
            -1.0,
        );
    }
    for (side, y, axis) in [("left", "0.02", "0 0 -1"), ("right", "-0.02", "0 0 1")] {
        gripper += &with(
            joint(
                &format!("{side}_inner_knuckle_joint"),
                "revolute",
                "link6",
                &format!("{side}_inner_knuckle"),
                &format!("0.02 {y} 0"),
                axis,
                &range,
            ),
            1.0,
        );
    }
    xarm_like(false).replace("</robot>", &format!("{gripper}</robot>"))
}

/// A Husky-style base: a box on four continuous wheel joints, no arm.
fn wheeled_base() -> String {
    let mut body = link("base_link", 30.0, 0.5);
    for (i, y) in [
        ("front_left", 0.3),
        ("front_right", -0.3),
        ("rear_left", 0.3),
        ("rear_right", -0.3),
    ] {
        let x = if i.starts_with("front") { 0.25 } else { -0.25 };
        body += &link(&format!("{i}_wheel"), 2.0, 0.1);
        body += &joint(
            &format!("{i}_wheel_joint"),
            "continuous",
            "base_link",
            &format!("{i}_wheel"),
            &format!("{x} {y} -0.1"),
            "0 1 0",
            r#"<limit effort="20" velocity="10"/>"#,
        );
    }
    format!(r#"<?xml version="1.0"?><robot name="husky_like">{body}</robot>"#)
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write the URDF");
    path
}

/// The built-in arm's URDF copied alone (without the setup the built-in robot comes with):
/// a Franka Panda's kinematics, singular at zero (its fourth joint's range stops short of 0).
fn panda_alone(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(BuiltinRobot::Arm7.urdf_path()).expect("arm7");
    write(dir, "panda.urdf", &text)
}

/// Every linear push but `-z` (the table stops it) achieves at least `ratio` of what was
/// commanded, in lines at least `straight` straight.
fn drives_cleanly(report: &RobotCheck, ratio: f32, straight: f32) {
    for axis in report
        .axes
        .iter()
        .filter(|a| a.axis != "-z" && a.axis != "roll" && !a.axis.starts_with("base"))
    {
        assert!(
            axis.ratio() >= ratio && axis.straightness >= straight,
            "{axis:?} in {report:#?}"
        );
    }
}

#[test]
fn an_arm_from_its_urdf_alone_gets_a_gripper_a_tool_and_a_home_it_drives_from() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The Panda: fingers found, the tool link found by name, a home away from its singular
    // zero that drives in clean lines.
    let path = panda_alone(dir.path());
    let loaded = LoadedRobot::load(&path, None).expect("loads");
    let profile = &loaded.profile.profile;
    assert_eq!(profile.tcp_link, "tcp");
    assert_eq!(
        profile.gripper.as_ref().map(|g| g.joint.as_str()),
        Some("finger_joint1")
    );
    assert_eq!(profile.base, BaseKind::Fixed);
    assert!(
        profile.home["joint4"] < -0.5,
        "elbow bent: {:?}",
        profile.home
    );
    assert!(
        loaded
            .profile
            .notes
            .iter()
            .any(|n| n.starts_with("home: the tool in front")),
        "{:?}",
        loaded.profile.notes
    );
    let mut env =
        Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&path), 0).expect("drives lift");
    drives_cleanly(&check(&mut env).expect("check"), 0.7, 0.95);
    assert!(
        env.gripper_width() > 0.07,
        "starts open: {}",
        env.gripper_width()
    );

    // The xArm-like arm: stretched along the table at zero; its inferred home points the
    // tool down in front of it, and it drives.
    let path = write(dir.path(), "xarm6.urdf", &xarm_like(true));
    let loaded = LoadedRobot::load(&path, None).expect("loads");
    assert_eq!(loaded.profile.profile.tcp_link, "link_eef");
    assert_eq!(
        loaded
            .profile
            .profile
            .gripper
            .as_ref()
            .map(|g| g.joint.as_str()),
        Some("left_finger_joint")
    );
    let mut env =
        Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&path), 0).expect("drives lift");
    let down = -(env.tcp_pose().rotation * Vector::Z).z;
    assert!(down > 0.7, "the tool points down at home: {down}");
    let report = check(&mut env).expect("check");
    drives_cleanly(&report, 0.4, 0.9);
    let [open, closed] = report.gripper.expect("a gripper");
    assert!(open > 0.07 && closed < 0.01, "{open} {closed}");
}

#[test]
fn a_revolute_linkage_gripper_is_found_and_opens_and_closes_by_its_fingers_distance() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write(
        dir.path(),
        "xarm6_gripper.urdf",
        &xarm_with_linkage_gripper(),
    );
    let loaded = LoadedRobot::load(&path, None).expect("loads");
    let profile = &loaded.profile;
    assert_eq!(
        profile.profile.gripper.as_ref().map(|g| g.joint.as_str()),
        Some("drive_joint"),
        "{:?}",
        profile.notes
    );
    assert!(
        profile
            .notes
            .iter()
            .any(|n| n.contains("revolute (linkage) joint `drive_joint` with 5 mimic")),
        "{:?}",
        profile.notes
    );
    assert_eq!(profile.profile.tcp_link, "link_eef");
    let mut env =
        Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&path), 0).expect("drives lift");
    // Open at the start: the fingers' origins 90 mm apart open, 15 mm closed (by the
    // knuckles' 50 mm at 0.85 rad), so an opening of about 75 mm.
    let open = env.gripper_width();
    assert!((open - 0.075).abs() < 0.005, "starts open: {open}");
    let report = check(&mut env).expect("check");
    let [opened, closed] = report.gripper.expect("a gripper");
    assert!(opened > 0.07 && closed < 0.01, "{opened} {closed}");
    drives_cleanly(&report, 0.4, 0.9);
}

#[test]
fn a_robot_without_what_the_task_needs_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bare = write(dir.path(), "bare_arm.urdf", &xarm_like(false));
    let e = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&bare), 0)
        .err()
        .expect("no gripper");
    let message = e.to_string();
    assert!(
        message.contains("bare_arm.urdf") && message.contains("needs a gripper"),
        "{message}"
    );
    let arm = panda_alone(dir.path());
    let e = Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&arm), 0)
        .err()
        .expect("no base");
    assert!(e.to_string().contains("needs a mobile base"), "{e}");

    // A wheeled base is found from its wheel joints and drives in the door scene.
    let husky = write(dir.path(), "husky.urdf", &wheeled_base());
    let loaded = LoadedRobot::load(&husky, None).expect("loads");
    assert_eq!(loaded.profile.profile.base, BaseKind::Mobile);
    assert!(
        loaded
            .profile
            .notes
            .iter()
            .any(|n| n.contains("front_left_wheel_joint")),
        "{:?}",
        loaded.profile.notes
    );
    let e = Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&husky), 0)
        .err()
        .expect("no gripper");
    assert!(e.to_string().contains("needs a gripper"), "{e}");
    let setup = loaded.profile.profile.setup();
    let mut env = Env::with_robot(
        EnvConfig::new(TaskKind::Door, 0),
        Arc::new(loaded.description),
        setup,
    )
    .expect("builds");
    let report = check(&mut env).expect("check");
    let forward = report
        .axes
        .iter()
        .find(|a| a.axis == "base forward")
        .expect("a base push");
    assert!(
        forward.ratio() > 0.8 && forward.straightness > 0.95,
        "{forward:?}"
    );
}

#[test]
fn a_profile_beside_the_urdf_or_an_srdf_says_what_inference_would_guess() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = panda_alone(dir.path());
    // The SRDF's "ready" state is the home.
    std::fs::write(
        dir.path().join("panda.srdf"),
        r#"<?xml version="1.0"?><robot name="panda"><group name="arm"/>
<group_state name="extended" group="arm"><joint name="joint4" value="-0.1"/></group_state>
<group_state name="ready" group="arm"><joint name="joint1" value="0"/><joint name="joint2" value="-0.785"/><joint name="joint4" value="-2.356"/><joint name="joint6" value="1.571"/><joint name="joint7" value="0.785"/></group_state></robot>"#,
    )
    .expect("write");
    let loaded = LoadedRobot::load(&path, None).expect("loads");
    assert_eq!(loaded.profile.profile.home["joint4"], -2.356);
    assert!(
        loaded
            .profile
            .notes
            .iter()
            .any(|n| n.contains("group state `ready`")),
        "{:?}",
        loaded.profile.notes
    );
    let mut env = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&path), 0).expect("drives");
    drives_cleanly(&check(&mut env).expect("check"), 0.7, 0.97);

    // A profile beside it wins, and what it names is checked against the URDF.
    let profile = profile_path_for(&path);
    let mut written = loaded.profile.profile.clone();
    written.tcp_link = "hand".into();
    std::fs::write(&profile, written.to_toml()).expect("write");
    let loaded = LoadedRobot::load(&path, None).expect("loads");
    assert_eq!(loaded.profile.source, ProfileSource::File(profile.clone()));
    assert_eq!(loaded.profile.profile.tcp_link, "hand");
    assert!(loaded.profile.notes.is_empty());
    std::fs::write(&profile, written.to_toml().replace("\"hand\"", "\"palm\"")).expect("write");
    let e = LoadedRobot::load(&path, None)
        .err()
        .expect("a link it lacks");
    let message = e.to_string();
    assert!(
        message.contains("panda.tandem.toml") && message.contains("`palm` is not a link"),
        "{message}"
    );
    // A camera's name becomes a topic: an empty one, or the task's own camera's, is refused.
    for (name, problem) in [
        ("", "a camera's name is letters"),
        ("a/b", "a camera's name is letters"),
        ("overhead", "has the name of one of the task's cameras"),
    ] {
        let mut cameras = written.clone();
        cameras.cameras.insert(name.to_string(), "hand".to_string());
        std::fs::write(&profile, cameras.to_toml()).expect("write");
        let message = match LoadedRobot::load(&path, None) {
            Err(e) => e.to_string(),
            Ok(_) => Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&path), 0)
                .err()
                .expect("refused")
                .to_string(),
        };
        assert!(message.contains(problem), "`{name}`: {message}");
    }
    std::fs::write(&profile, "tcp_link = 3\n").expect("write");
    let message = LoadedRobot::load(&path, None)
        .err()
        .expect("not a profile")
        .to_string();
    assert!(
        message.contains("panda.tandem.toml") && message.contains("line 1"),
        "{message}"
    );
}

#[test]
fn a_urdf_still_holding_xacro_expands_its_environment_or_says_to_run_xacro() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = xarm_like(true).replace(
        r#"<robot name="xarm_like">"#,
        r#"<robot name="$(optenv TANDEM_TEST_UNSET_PREFIX xarm)">"#,
    );
    let path = write(dir.path(), "optenv.urdf", &text);
    let d = RobotDescription::from_file(&path).expect("the substitution expands to its default");
    assert_eq!(d.name, "xarm");
    let text = xarm_like(true).replace(r#"xyz="0.29 0 0""#, r#"xyz="${upper_arm} 0 0""#);
    let path = write(dir.path(), "macro.urdf", &text);
    let message = RobotDescription::from_file(&path)
        .expect_err("xacro")
        .to_string();
    assert!(
        message.contains("macro.urdf: line ")
            && message.contains("run xacro first")
            && message.contains("${upper_arm}"),
        "{message}"
    );
}

/// Steps `env` still until a failure; every observation on the way must be finite.
fn step_until_failure(env: &mut Env) -> Option<FailureReason> {
    for step in 0..20 {
        let status = env.step(&TeleopCommand::default());
        let obs = env.observation().to_vector();
        assert!(obs.iter().all(|x| x.is_finite()), "step {step}: {obs:?}");
        if status.failure.is_some() {
            return status.failure;
        }
    }
    None
}

#[test]
fn physics_that_diverges_ends_the_episode_and_never_writes_nan() {
    // An object flung at a speed nothing in the scene reaches: caught within the physics
    // step, the world stopped where it is.
    let mut env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("builds");
    env.step(&TeleopCommand::default());
    let world = env.world_mut();
    let (cube, _) = world
        .bodies
        .iter()
        .find(|(h, b)| b.is_dynamic() && world.multibody_joints.rigid_body_link(*h).is_none())
        .expect("the cube");
    world.bodies[cube].set_linvel(Vector::new(0.0, 0.0, 5.0e4), true);
    assert_eq!(
        step_until_failure(&mut env),
        Some(FailureReason::PhysicsDiverged)
    );
    let why = env.divergence().expect("a reason").to_string();
    assert!(why.contains("an object reached a speed"), "{why}");
    assert_eq!(env.world().bodies[cube].linvel(), Vector::ZERO, "stopped");

    // A robot joint whose velocity is not a number: the world goes back to its start rather
    // than let NaN into the observation.
    let mut env = Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("builds");
    for _ in 0..5 {
        env.step(&TeleopCommand::default());
    }
    let collider = env.robot().link_colliders(3)[0];
    let world = env.world_mut();
    let body = world.colliders[collider].parent().expect("a link body");
    let link = *world
        .multibody_joints
        .rigid_body_link(body)
        .expect("a link");
    world
        .multibody_joints
        .get_multibody_mut(link.multibody)
        .expect("the arm")
        .generalized_velocity_mut()[1] = f32::NAN;
    assert_eq!(
        step_until_failure(&mut env),
        Some(FailureReason::PhysicsDiverged)
    );
    let why = env.divergence().expect("a reason").to_string();
    assert!(why.contains("link `") && why.contains("its start"), "{why}");
    assert_eq!(env.step_index(), 6, "the step count goes on");
}

#[test]
fn mesh_visuals_draw_in_their_files_colours_unless_the_urdf_names_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    write(
        dir.path(),
        "two.mtl",
        "newmtl red\nKd 0.8 0.1 0.1\nnewmtl blue\nKd 0.1 0.2 0.9\n",
    );
    write(
        dir.path(),
        "two.obj",
        "mtllib two.mtl\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\no first\nusemtl red\nf 1 2 3\no second\nusemtl blue\nf 1 2 4\n",
    );
    let mesh = r#"<geometry><mesh filename="two.obj"/></geometry>"#;
    let urdf = format!(
        r#"<?xml version="1.0"?><robot name="colours">
<link name="plain"><visual>{mesh}</visual></link>
<link name="painted"><visual>{mesh}<material name="green"><color rgba="0 1 0 1"/></material></visual></link>
<joint name="j" type="fixed"><parent link="plain"/><child link="painted"/></joint></robot>"#
    );
    let path = write(dir.path(), "colours.urdf", &urdf);
    let d = RobotDescription::from_file(&path).expect("parses");
    let colours = |link: &str| -> Vec<[f32; 4]> {
        let i = d.link_index(link).expect("link");
        d.links[i].visuals.iter().map(|v| v.rgba).collect()
    };
    let plain = colours("plain");
    assert_eq!(plain.len(), 2, "one visual per mesh of the file");
    assert!(
        (plain[0][0] - 0.8).abs() < 1e-3 && (plain[1][2] - 0.9).abs() < 1e-3,
        "{plain:?}"
    );
    assert_eq!(colours("painted"), vec![[0.0, 1.0, 0.0, 1.0]; 2]);
}

/// The built-in mobile arm's URDF with each `(from, to)` edit made once (each `from` must be
/// there), written to `dir/name` with a profile beside it that says its base drives: an
/// operator's mobile manipulator built differently.
fn mobile_arm_edited(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text =
        std::fs::read_to_string(BuiltinRobot::MobileArm.urdf_path()).expect("the robot's URDF");
    for (from, to) in edits {
        assert!(
            text.contains(from),
            "the built-in URDF no longer has {from}"
        );
        text = text.replacen(from, to, 1);
    }
    let path = write(dir, name, &text);
    let mut profile = LoadedRobot::load(&path, None)
        .expect("loads")
        .profile
        .profile;
    profile.base = BaseKind::Mobile;
    std::fs::write(profile_path_for(&path), profile.to_toml()).expect("write the profile");
    path
}

#[test]
fn the_door_stance_of_an_arm_mounted_further_back_puts_the_lever_in_reach() {
    use tandem_sim::expert::door::{
        BUILTIN_ARM_LENGTH, BUILTIN_SHOULDER_AHEAD, shoulder_and_length, stance_x,
    };
    use tandem_sim::expert::{Expert, ExpertConfig};
    use tandem_sim::rollout::{Ending, run_expert};
    // The built-in mobile arm's shoulder and length are what the stance's constants say.
    let builtin = Env::new(EnvConfig::new(TaskKind::Door, 0)).expect("the built-in door");
    let (ahead, length) = shoulder_and_length(&builtin);
    assert!(
        (ahead - BUILTIN_SHOULDER_AHEAD).abs() < 1e-4 && (length - BUILTIN_ARM_LENGTH).abs() < 1e-4,
        "the built-in arm's shoulder is {ahead} m ahead of its base, its length {length} m"
    );
    // The same robot with its arm mounted 22 cm further back on its base: the base stops nearer
    // the door (at the built-in's stance, its tool stalled 8-13 cm short of the lever on six
    // seeds of six).
    let dir = tempfile::tempdir().expect("tempdir");
    let path = mobile_arm_edited(
        dir.path(),
        "set_back.urdf",
        &[(
            r#"<origin xyz="0.12 0 0.3" rpy="0 0 0"/></joint>"#,
            r#"<origin xyz="-0.10 0 0.3" rpy="0 0 0"/></joint>"#,
        )],
    );
    let mut env =
        Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&path), 0).expect("drives door");
    let stance = stance_x(&env);
    assert!(
        (stance - (stance_x(&builtin) + 0.22)).abs() < 1e-4,
        "stance {stance} m, the built-in's {}",
        stance_x(&builtin)
    );
    // 7 of seeds 0-9 (45 of 0-49) open the door; none did from the built-in's stance.
    let opened: Vec<u64> = (0..10)
        .filter(|&seed| {
            env.reset(seed).expect("reset");
            let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
            run_expert(&mut env, &mut expert, |_| {}).ending == Ending::Success
        })
        .collect();
    assert!(opened.len() >= 6, "opened on seeds {opened:?}");
}

#[test]
fn the_door_stance_of_a_short_arm_keeps_its_base_behind_the_wall() {
    use tandem_sim::expert::door::{
        BASE_CLEARANCE, BUILTIN_ARM_LENGTH, BUILTIN_SHOULDER_AHEAD, shoulder_and_length, stance_x,
    };
    let builtin = Env::new(EnvConfig::new(TaskKind::Door, 0)).expect("the built-in door");
    // The built-in mobile arm's URDF with its shoulder, upper arm and forearm shortened to
    // 5 cm each: for an arm that short, the shoulder's distance from the door would put the
    // base's front (25 cm ahead of its centre) nearer the wall than BASE_CLEARANCE; the
    // stance keeps it that far behind instead.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = mobile_arm_edited(
        dir.path(),
        "short_arm.urdf",
        &[
            (r#"<origin xyz="0 0 0.333""#, r#"<origin xyz="0 0 0.05""#),
            (r#"<origin xyz="0 -0.316 0""#, r#"<origin xyz="0 -0.05 0""#),
            (
                r#"<origin xyz="-0.0825 0.384 0""#,
                r#"<origin xyz="-0.0825 0.05 0""#,
            ),
        ],
    );
    let env = Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&path), 0).expect("drives door");
    let (ahead, length) = shoulder_and_length(&env);
    let builtin_shoulder_from_door = -(stance_x(&builtin) + BUILTIN_SHOULDER_AHEAD);
    let unclamped = -builtin_shoulder_from_door * length / BUILTIN_ARM_LENGTH - ahead;
    assert!(
        unclamped + 0.25 > -BASE_CLEARANCE,
        "an arm of {length} m is not short enough to need the clamp: {unclamped} m"
    );
    let stance = stance_x(&env);
    assert!(
        (stance - (-BASE_CLEARANCE - 0.25)).abs() < 1e-3,
        "stance {stance} m for a base 0.25 m long ahead of its centre"
    );
}

#[test]
fn an_operator_s_mobile_manipulator_with_its_profile_drives_the_door_task() {
    use tandem_sim::expert::{Expert, ExpertConfig};
    use tandem_sim::rollout::{Ending, run_expert};
    let dir = tempfile::tempdir().expect("tempdir");
    // The built-in mobile arm's URDF as an operator's robot: its wheels are fixed joints (the
    // base is driven as a planar base), so nothing says "mobile" but its profile.
    let text =
        std::fs::read_to_string(BuiltinRobot::MobileArm.urdf_path()).expect("the robot's URDF");
    let path = write(dir.path(), "my_mobile.urdf", &text);
    let inferred = LoadedRobot::load(&path, None).expect("loads");
    assert_eq!(inferred.profile.profile.base, BaseKind::Fixed);
    let refused = Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&path), 0)
        .err()
        .expect("refused without a profile")
        .to_string();
    assert!(refused.contains("needs a mobile base"), "{refused}");
    let mut profile = inferred.profile.profile.clone();
    profile.base = BaseKind::Mobile;
    std::fs::write(profile_path_for(&path), profile.to_toml()).expect("write the profile");

    let mut env =
        Env::for_choice(TaskKind::Door, &RobotChoice::urdf(&path), 0).expect("drives door");
    let report = check(&mut env).expect("check");
    drives_cleanly(&report, 0.9, 0.95);
    let base = |axis: &str| report.axis(axis).map_or(0.0, |a| a.ratio());
    assert!(
        base("base forward") > 0.9 && base("base yaw") > 0.9,
        "{report:#?}"
    );
    // The door expert opens the door with it.
    for seed in 0..2 {
        env.reset(seed).expect("reset");
        let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
        let summary = run_expert(&mut env, &mut expert, |_| {});
        assert_eq!(summary.ending, Ending::Success, "seed {seed}");
    }
}
