//! End-effector control: a held twist moves the tool by the commanded displacement.

use crate::common;

use rapier3d::prelude::*;
use tandem_command::{CommandFrame, TeleopCommand};
use tandem_sim::task::TaskKind;

/// Holds `command` for 1 s, then lets the arm settle, and returns (tool displacement in the
/// world, tool rotation as a world-frame rotation vector, rotation of the frame at the start).
fn hold_for_one_second(command: TeleopCommand) -> (Vector, Vector, Rotation) {
    let mut env = common::env(TaskKind::Lift, 3);
    for _ in 0..10 {
        env.step(&TeleopCommand::idle());
    }
    let start = env.tcp_pose();
    let frame = match command.frame {
        CommandFrame::World => Rotation::IDENTITY,
        CommandFrame::Base => env.robot().link_pose(env.world(), 0).rotation,
        CommandFrame::Tool => env.arm().desired_tool_pose().rotation,
    };
    for _ in 0..20 {
        env.step(&command);
    }
    for _ in 0..10 {
        env.step(&TeleopCommand::idle());
    }
    let end = env.tcp_pose();
    (
        end.translation - start.translation,
        (end.rotation * start.rotation.inverse()).to_scaled_axis(),
        frame,
    )
}

fn assert_within_5_percent(actual: Vector, expected: Vector, what: &str) {
    let error = (actual - expected).length();
    assert!(
        error <= 0.05 * expected.length(),
        "{what}: moved {actual:?}, commanded {expected:?} (error {error:.4})"
    );
}

#[test]
fn translation_matches_the_command_in_every_frame() {
    for frame in [CommandFrame::World, CommandFrame::Base, CommandFrame::Tool] {
        for v in [[0.08, 0.0, 0.0], [0.0, -0.08, 0.0], [0.0, 0.0, 0.06]] {
            let (moved, _, rotation) = hold_for_one_second(common::twist(v, [0.0; 3], frame));
            assert_within_5_percent(
                moved,
                rotation * Vector::from(v),
                &format!("{frame:?} translation {v:?}"),
            );
        }
    }
}

#[test]
fn rotation_matches_the_command_in_every_frame() {
    for frame in [CommandFrame::World, CommandFrame::Tool] {
        for w in [[0.0, 0.0, 0.4], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0]] {
            let (moved, turned, rotation) = hold_for_one_second(common::twist([0.0; 3], w, frame));
            assert_within_5_percent(
                turned,
                rotation * Vector::from(w),
                &format!("{frame:?} rotation {w:?}"),
            );
            // Rotations turn about the tool centre point: it stays put.
            assert!(
                moved.length() < 0.01,
                "{frame:?} rotation {w:?} moved the tool by {moved:?}"
            );
        }
    }
}

#[test]
fn reaching_past_the_workspace_edge_stays_finite_and_within_limits() {
    let mut env = common::env(TaskKind::Lift, 0);
    for direction in [
        [0.3, 0.0, 0.0],
        [0.0, 0.0, 0.3],
        [-0.3, 0.0, -0.3],
        [0.0, 0.3, 0.1],
    ] {
        for _ in 0..100 {
            env.step(&common::twist(
                direction,
                [0.0, 0.0, 0.5],
                CommandFrame::World,
            ));
            let tcp = env.tcp_pose();
            assert!(
                tcp.translation.is_finite() && tcp.rotation.is_finite(),
                "tool pose became {tcp:?}"
            );
            for (q, joint) in env
                .robot()
                .joint_positions(env.world())
                .iter()
                .zip(env.robot().joints())
            {
                assert!(q.is_finite(), "joint {} is {q}", joint.name);
                assert!(
                    *q >= joint.limits[0] - 0.02 && *q <= joint.limits[1] + 0.02,
                    "joint {} at {q} outside {:?}",
                    joint.name,
                    joint.limits
                );
            }
        }
    }
}

#[test]
fn per_step_translation_clamp_limits_large_commands() {
    let mut env = common::env(TaskKind::Lift, 0);
    let before = env.arm().desired_tool_pose().translation;
    // 10 m/s for one 50 ms step would be 50 cm; the clamp allows 5 cm.
    env.step(&common::twist(
        [10.0, 0.0, 0.0],
        [0.0; 3],
        CommandFrame::World,
    ));
    let moved = (env.arm().desired_tool_pose().translation - before).length();
    assert!(
        moved <= 0.05 + 1e-4,
        "desired pose moved {moved} m in one step"
    );
}

#[test]
fn a_twist_faster_than_a_step_allows_executes_as_the_fastest_one_in_its_direction() {
    let env = common::env(TaskKind::Lift, 3);
    let period = env.control_period();
    let ik = env.config().ik;
    let fast = common::twist([0.3, 0.0, -20.0], [0.0, 0.0, 40.0], CommandFrame::World);
    let executable = env.executable(&fast);
    let linear = Vector::from(executable.linear);
    let most = ik.max_translation_per_step / period;
    assert!(
        (linear.length() - most).abs() < 1e-4,
        "{linear:?} against {most} m/s"
    );
    assert!(
        (linear.x / linear.z - 0.3 / -20.0).abs() < 1e-6,
        "{linear:?}"
    );
    assert!((executable.angular[2] - ik.max_rotation_per_step / period).abs() < 1e-4);
    assert_eq!(executable.gripper, fast.gripper);

    // Executing either moves the tool alike.
    let mut raw = common::env(TaskKind::Lift, 3);
    let mut shortened = common::env(TaskKind::Lift, 3);
    for _ in 0..5 {
        raw.step(&fast);
        shortened.step(&executable);
    }
    let gap = (raw.tcp_pose().translation - shortened.tcp_pose().translation).length();
    assert!(gap < 1e-4, "the tools are {gap} m apart");

    // A twist within the limits is left as it is.
    let slow = common::twist([0.1, -0.05, 0.02], [0.0, 0.3, 0.0], CommandFrame::Tool);
    assert_eq!(env.executable(&slow), slow);
}
