//! Loading URDFs: built-in robots, meshes in three formats, a clear error per bad file, and
//! (proptest) no mutation of a good one that panics.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use proptest::prelude::*;
use tandem_command::TeleopCommand;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::task::TaskKind;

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

// The hardening campaign's URDF mutations, kept running (proptest): the built-in arm's
// description with absurd numbers (sizes of 1e20 and 1e300, NaN, infinities, negatives),
// flipped bits, deleted spans, duplicated elements and deep nesting is either refused with
// an error naming the file, or builds a scene whose physics steps. Never a panic, an abort
// or a stack overflow.

/// One change to the URDF's text.
#[derive(Clone, Debug)]
enum Mutation {
    /// The `index`-th number of an attribute (modulo their count) becomes `value`.
    Number { index: usize, value: &'static str },
    /// One bit of one byte (modulo the length) flips.
    Bit { at: usize, bit: u8 },
    /// `len` bytes from `at` go.
    Delete { at: usize, len: usize },
    /// The `index`-th element that closes on one line is written twice.
    Duplicate { index: usize },
    /// `depth` unknown elements nest around the `index`-th tag.
    Nest { index: usize, depth: usize },
}

/// The numbers that broke the solvers or the allocator.
const ABSURD: [&str; 10] = [
    "1e20",
    "1e300",
    "-1",
    "0",
    "NaN",
    "inf",
    "-inf",
    "1e-30",
    "4294967296",
    "-1e20",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        6 => (any::<usize>(), prop::sample::select(&ABSURD[..]))
            .prop_map(|(index, value)| Mutation::Number { index, value }),
        1 => (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Bit { at, bit }),
        1 => (any::<usize>(), 1usize..200).prop_map(|(at, len)| Mutation::Delete { at, len }),
        1 => any::<usize>().prop_map(|index| Mutation::Duplicate { index }),
        1 => (any::<usize>(), prop::sample::select(&[10usize, 300, 5000][..]))
            .prop_map(|(index, depth)| Mutation::Nest { index, depth }),
    ]
}

/// Byte offsets of the starts of every number inside an attribute's quotes.
fn numbers(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut quoted = false;
    let mut i = 0;
    while i < text.len() {
        let c = text[i];
        if c == b'"' {
            quoted = !quoted;
        } else if quoted && (c.is_ascii_digit() || c == b'-' || c == b'.') {
            let start = i;
            while i < text.len()
                && matches!(text[i], b'0'..=b'9' | b'-' | b'.' | b'e' | b'E' | b'+')
            {
                i += 1;
            }
            spans.push((start, i));
            continue;
        }
        i += 1;
    }
    spans
}

fn apply(text: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut text = text.to_vec();
    for m in mutations {
        match *m {
            Mutation::Number { index, value } => {
                let spans = numbers(&text);
                if let Some(&(start, end)) = spans.get(index % spans.len().max(1)) {
                    text.splice(start..end, value.bytes());
                }
            }
            Mutation::Bit { at, bit } => {
                let len = text.len();
                text[at % len] ^= 1 << bit;
            }
            Mutation::Delete { at, len } => {
                let start = at % text.len();
                let end = (start + len).min(text.len());
                text.drain(start..end);
            }
            Mutation::Duplicate { index } => {
                let lines: Vec<(usize, usize)> = text
                    .split(|&c| c == b'\n')
                    .scan(0, |at, line| {
                        let span = (*at, *at + line.len());
                        *at += line.len() + 1;
                        Some(span)
                    })
                    .filter(|&(s, e)| {
                        let line = &text[s..e];
                        line.trim_ascii_start().starts_with(b"<") && line.ends_with(b">")
                    })
                    .collect();
                if let Some(&(start, end)) = lines.get(index % lines.len().max(1)) {
                    let copy = text[start..=end.min(text.len() - 1)].to_vec();
                    text.splice(start..start, copy);
                }
            }
            Mutation::Nest { index, depth } => {
                let tags: Vec<usize> = (0..text.len()).filter(|&i| text[i] == b'<').collect();
                if let Some(&at) = tags.get(index % tags.len().max(1)) {
                    let wrapped = format!("{}{}", "<x>".repeat(depth), "</x>".repeat(depth));
                    text.splice(at..at, wrapped.bytes());
                }
            }
        }
    }
    text
}

/// Loads the text as the arm's URDF and, when it loads, builds the lift scene with it and
/// steps it (the tool pushed down into the table, where contacts are computed).
fn load_and_step(text: &str) -> Result<(), String> {
    let path = BuiltinRobot::Arm7.urdf_path();
    let description = RobotDescription::from_str_at(text, &path).map_err(|e| e.to_string())?;
    let mut env = Env::with_robot(
        EnvConfig::new(TaskKind::Lift, 0),
        Arc::new(description),
        BuiltinRobot::Arm7.setup(),
    )
    .map_err(|e| e.to_string())?;
    let mut down = TeleopCommand::default();
    down.linear[2] = -0.5;
    for _ in 0..10 {
        env.step(&down);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn a_mutated_description_is_refused_naming_the_file_or_builds_and_steps(
        mutations in prop::collection::vec(mutation(), 1..4)
    ) {
        let original = std::fs::read(BuiltinRobot::Arm7.urdf_path()).expect("the arm's URDF");
        let mutated = apply(&original, &mutations);
        let Ok(text) = String::from_utf8(mutated) else {
            // Not text: the reader refuses it before any parser (tested with the files).
            return Ok(());
        };
        let outcome = catch_unwind(AssertUnwindSafe(|| load_and_step(&text)));
        prop_assert!(outcome.is_ok(), "a panic on {mutations:?}");
        if let Ok(Err(message)) = outcome {
            prop_assert!(message.contains("arm7.urdf"), "{message}");
        }
    }
}
