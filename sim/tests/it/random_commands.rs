//! Random operator commands never produce NaNs, panics or joints outside their limits.

use crate::common;

use rand::{Rng, SeedableRng};
use strum::IntoEnumIterator;
use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};
use tandem_sim::task::TaskKind;

fn random_command(rng: &mut impl Rng) -> TeleopCommand {
    let mut axis = |scale: f32| (rng.random::<f32>() * 2.0 - 1.0) * scale;
    let linear = [axis(0.5), axis(0.5), axis(0.5)];
    let angular = [axis(2.0), axis(2.0), axis(2.0)];
    let base = [axis(0.6), axis(1.0)];
    let frame =
        [CommandFrame::World, CommandFrame::Base, CommandFrame::Tool][rng.random_range(0..3)];
    let gripper = match rng.random_range(0..4) {
        0 => GripperCommand::Open,
        1 => GripperCommand::Close,
        2 => GripperCommand::Opening(rng.random::<f32>() * 1.2 - 0.1),
        _ => GripperCommand::Hold,
    };
    TeleopCommand {
        linear,
        angular,
        frame,
        gripper,
        base,
    }
}

#[test]
fn ten_thousand_random_steps_on_both_robots() {
    for task in TaskKind::iter() {
        let mut env = common::env(task, 42);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let mut command = random_command(&mut rng);
        for step in 0..10_000 {
            // Hold each random command for a few steps, as a person would.
            if step % 5 == 0 {
                command = random_command(&mut rng);
            }
            env.step(&command);
            let obs = env.observation();
            assert!(
                obs.to_vector().iter().all(|v| v.is_finite()),
                "{task:?} step {step}: non-finite observation"
            );
            for (q, joint) in obs.joint_positions.iter().zip(env.robot().joints()) {
                assert!(
                    *q >= joint.limits[0] - 0.03 && *q <= joint.limits[1] + 0.03,
                    "{task:?} step {step}: joint {} at {q} outside {:?}",
                    joint.name,
                    joint.limits
                );
            }
            if step % 500 == 499 {
                // Start over now and then so the base does not wander off forever.
                env.reset(step as u64).expect("reset");
            }
        }
    }
}

#[test]
fn non_finite_commands_are_ignored() {
    let mut env = common::env(TaskKind::Door, 0);
    let bad = TeleopCommand {
        linear: [f32::NAN, f32::INFINITY, 0.0],
        angular: [f32::NAN; 3],
        base: [f32::NAN, f32::INFINITY],
        gripper: GripperCommand::Opening(f32::NAN),
        ..TeleopCommand::default()
    };
    for _ in 0..20 {
        env.step(&bad);
    }
    assert!(env.observation().to_vector().iter().all(|v| v.is_finite()));
}
