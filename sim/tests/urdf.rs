//! Loading URDFs: built-in robots, meshes in three formats, and a clear error per bad file.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tandem_sim::assets::BuiltinRobot;
use tandem_sim::description::{RobotDescription, Shape, UrdfError};
use tandem_sim::robot::{Robot, RootMount};
use tandem_sim::world::World;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn load_error(name: &str) -> UrdfError {
    RobotDescription::from_file(&fixture(name)).expect_err("the fixture is malformed")
}

#[test]
fn built_in_robots_load_with_panda_kinematics() {
    let arm = RobotDescription::from_file(&BuiltinRobot::Arm7.urdf_path()).expect("arm7 loads");
    let movable: Vec<&str> = arm
        .joints
        .iter()
        .filter(|j| j.is_movable())
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(
        movable,
        [
            "joint1",
            "joint2",
            "joint3",
            "joint4",
            "joint5",
            "joint6",
            "joint7",
            "finger_joint1",
            "finger_joint2"
        ]
    );
    let j4 = &arm.joints[arm.joint_index("joint4").unwrap()];
    assert!(
        matches!(j4.kind, tandem_sim::description::JointKind::Revolute { limits: Some([lo, hi]), .. } if (lo + 3.0718).abs() < 1e-4 && (hi + 0.0698).abs() < 1e-4)
    );
    assert!(
        arm.joints[arm.joint_index("finger_joint2").unwrap()]
            .mimic
            .is_some()
    );
    let mobile = RobotDescription::from_file(&BuiltinRobot::MobileArm.urdf_path())
        .expect("mobile_arm loads");
    assert!(mobile.link_index("head_camera").is_some() && mobile.link_index("tcp").is_some());
}

#[test]
fn stl_obj_and_dae_meshes_load_through_package_and_relative_paths() {
    let path = fixture("meshes/demo_pkg/urdf/meshes.urdf");
    let robot = RobotDescription::from_file(&path).expect("loads");
    let meshes: Vec<(String, usize, f32)> = robot
        .links
        .iter()
        .flat_map(|l| l.visuals.iter().chain(&l.collisions))
        .filter_map(|g| match &g.shape {
            Shape::Mesh { path, mesh } => Some((
                path.extension().unwrap().to_string_lossy().to_string(),
                mesh.triangles.len(),
                mesh.vertices.iter().map(|v| v.z).fold(0.0, f32::max),
            )),
            _ => None,
        })
        .collect();
    assert_eq!(meshes.len(), 3);
    for (ext, triangles, top) in &meshes {
        assert_eq!(*triangles, 12, "{ext}");
        let expected = match ext.as_str() {
            "stl" => 0.1,
            "obj" => 0.3,
            _ => 0.05,
        };
        assert!(
            (top - expected).abs() < 1e-5,
            "{ext}: top at {top}, scale says {expected}"
        );
    }
    // And it simulates: a floating mesh robot falls under gravity.
    let mut world = World::new(0.002);
    let robot = Robot::build(
        &mut world,
        Arc::new(robot),
        RootMount::Floating(rapier3d::prelude::Pose::IDENTITY),
    )
    .expect("builds");
    for _ in 0..100 {
        world.step();
    }
    assert!(robot.link_pose(&world, 0).translation.z < -0.01);
}

#[test]
fn broken_xml_names_the_file_and_the_line() {
    let error = load_error("broken_xml.urdf");
    assert!(matches!(error, UrdfError::Xml { .. }), "{error:?}");
    let message = error.to_string();
    assert!(
        message.contains("broken_xml.urdf") && message.contains("line "),
        "{message}"
    );
}

#[test]
fn nesting_deep_enough_to_overflow_the_parsers_is_refused_with_the_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("deep.urdf");
    let depth = 20_000;
    let text = format!(
        "<?xml version=\"1.0\"?>\n<!-- <a><a><a> -->\n<robot name=\"r\"><link name=\"a\"/>{}{}</robot>",
        "<x>".repeat(depth),
        "</x>".repeat(depth)
    );
    std::fs::write(&path, text).expect("write");
    let error = RobotDescription::from_file(&path).expect_err("refused");
    let message = error.to_string();
    assert!(
        matches!(error, UrdfError::Xml { line: 3, .. })
            && message.contains("deep.urdf")
            && message.contains("nested more than 256 deep"),
        "{message}"
    );
}

#[test]
fn a_chain_of_more_links_than_a_robot_has_is_refused_with_the_bound() {
    let dir = tempfile::tempdir().expect("tempdir");
    let chain = |links: usize| {
        let mut text = String::from("<robot name=\"chain\"><link name=\"l0\"/>");
        for i in 1..links {
            text += &format!(
                "<link name=\"l{i}\"><inertial><mass value=\"0.1\"/><inertia ixx=\"1e-4\" iyy=\"1e-4\" izz=\"1e-4\" ixy=\"0\" ixz=\"0\" iyz=\"0\"/></inertial></link>\
                 <joint name=\"j{i}\" type=\"fixed\"><parent link=\"l{}\"/><child link=\"l{i}\"/></joint>",
                i - 1
            );
        }
        text + "</robot>"
    };
    let path = dir.path().join("chain.urdf");
    std::fs::write(&path, chain(10_000)).expect("write");
    let message = RobotDescription::from_file(&path)
        .expect_err("refused")
        .to_string();
    assert!(
        message.contains("chain.urdf")
            && message.contains("10000 links")
            && message.contains("1000 at most"),
        "{message}"
    );
    std::fs::write(&path, chain(200)).expect("write");
    RobotDescription::from_file(&path).expect("a long chain within the bound builds");
}

#[test]
fn missing_mesh_names_the_link_and_the_uri() {
    let error = load_error("missing_mesh.urdf");
    assert!(matches!(error, UrdfError::MeshNotFound { .. }), "{error:?}");
    let message = error.to_string();
    assert!(
        message.contains("missing_mesh.urdf")
            && message.contains("`base`")
            && message.contains("not_there.stl"),
        "{message}"
    );
}

#[test]
fn unknown_joint_type_is_a_parse_error_naming_the_type() {
    let error = load_error("unknown_joint.urdf");
    let message = error.to_string();
    assert!(
        matches!(error, UrdfError::Parse { .. }) && message.contains("ball"),
        "{message}"
    );
}

#[test]
fn unsupported_joint_type_names_the_joint() {
    let error = load_error("unsupported_joint.urdf");
    assert!(
        matches!(&error, UrdfError::UnsupportedJoint { joint, kind, .. } if joint == "table_joint" && kind == "planar"),
        "{error:?}"
    );
}

#[test]
fn a_link_with_two_parents_is_a_loop() {
    let error = load_error("loop.urdf");
    let message = error.to_string();
    assert!(
        matches!(error, UrdfError::Loop { .. }) && message.contains("`tip`"),
        "{message}"
    );
}

#[test]
fn a_cycle_without_root_is_a_loop() {
    let error = load_error("cycle.urdf");
    assert!(matches!(error, UrdfError::Loop { .. }), "{error:?}");
}

#[test]
fn unreadable_file_is_a_read_error() {
    let error = load_error("does_not_exist.urdf");
    assert!(
        matches!(error, UrdfError::Read { .. })
            && error.to_string().contains("does_not_exist.urdf"),
        "{error}"
    );
}

#[test]
fn numbers_that_would_poison_the_physics_name_the_element() {
    let dir = tempfile::tempdir().expect("tempdir");
    let robot = |origin: &str, damping: &str| {
        format!(
            r#"<?xml version="1.0"?>
<robot name="r">
  <link name="base"/>
  <link name="tip"><visual><origin {origin}/><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/><dynamics damping="{damping}"/></joint>
</robot>"#
        )
    };
    let cases = [
        (
            robot(r#"xyz="0 nan 0""#, "0.1"),
            "link `tip` <visual>",
            "must be finite",
        ),
        (
            robot(r#"rpy="0 0 inf""#, "0.1"),
            "link `tip` <visual>",
            "must be finite",
        ),
        (robot(r#"xyz="0 0 0""#, "-1"), "joint `j`", "damping -1"),
        (robot(r#"xyz="0 0 0""#, "nan"), "joint `j`", "damping NaN"),
        (
            robot(r#"xyz="1e39 0 0""#, "0.1"),
            "link `tip` <visual>",
            "must be finite",
        ),
        (robot(r#"xyz="0 0 0""#, "1e39"), "joint `j`", "damping inf"),
        (
            robot(r#"xyz="0 0 0""#, "0.1").replace(r#"upper="1""#, r#"upper="1e39""#),
            "joint `j`",
            "limit lower -1 must be finite",
        ),
        (
            robot(r#"xyz="0 0 0""#, "0.1").replace(r#"effort="1""#, r#"effort="nan""#),
            "joint `j`",
            "limit effort NaN must not be negative",
        ),
        (
            robot(r#"xyz="0 0 0""#, "0.1").replace(r#"velocity="1""#, r#"velocity="-2""#),
            "joint `j`",
            "limit velocity -2 must not be negative",
        ),
        (
            robot(r#"xyz="0 0 0""#, "0.1").replace(
                "<link name=\"base\"/>",
                "<link name=\"base\"><inertial><mass value=\"nan\"/><inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/></inertial></link>",
            ),
            "link `base` <inertial>",
            "mass NaN must be positive and finite",
        ),
        (
            // It panicked in the contact code of the physics.
            robot(r#"xyz="0 0 0""#, "0.1").replace("0.1 0.1 0.1", "0.1 1e20 0.1"),
            "link `tip` geometry",
            "at most 1000 m, got 100000000000000000000",
        ),
    ];
    for (i, (text, element, problem)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.urdf"));
        std::fs::write(&path, text).expect("write the fixture");
        let error = RobotDescription::from_file(&path).expect_err("malformed");
        let message = error.to_string();
        assert!(
            matches!(error, UrdfError::InvalidValue { .. })
                && message.contains(&format!("bad{i}.urdf"))
                && message.contains(element)
                && message.contains(problem),
            "{message}"
        );
    }
    // The same robot with sane numbers loads.
    let path = dir.path().join("good.urdf");
    std::fs::write(&path, robot(r#"xyz="0 0 0.1""#, "0.1")).expect("write the fixture");
    RobotDescription::from_file(&path).expect("a sane robot loads");
}
