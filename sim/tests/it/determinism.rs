//! Same seed and same commands give bit-identical trajectories; snapshots continue exactly;
//! every task reports the objects it names.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use strum::IntoEnumIterator;
use tandem_command::TeleopCommand;
use tandem_sim::env::Env;
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::task::TaskKind;

/// The state a trajectory is compared by, as raw bits.
fn state_bits(env: &Env) -> Vec<u32> {
    let mut v = env.observation().to_vector();
    for (_, pose) in env.privileged_state().objects {
        v.extend(pose.translation.to_array());
        v.extend(pose.rotation.to_array());
    }
    v.into_iter().map(f32::to_bits).collect()
}

fn expert_commands(task: TaskKind, seed: u64, steps: usize) -> Vec<TeleopCommand> {
    let mut env = common::env(task, seed);
    let mut expert = Expert::new(
        &env,
        ExpertConfig {
            noise: 0.05,
            seed,
            ..Default::default()
        },
    )
    .expect("expert");
    (0..steps)
        .map(|_| {
            let command = expert.act(&env).command;
            env.step(&command);
            command
        })
        .collect()
}

fn trajectory(task: TaskKind, seed: u64, commands: &[TeleopCommand]) -> Vec<Vec<u32>> {
    let mut env = common::env(task, seed);
    commands
        .iter()
        .map(|c| {
            env.step(c);
            state_bits(&env)
        })
        .collect()
}

#[test]
fn same_seed_and_commands_give_bit_identical_trajectories() {
    for task in TaskKind::iter() {
        let commands = expert_commands(task, 11, 200);
        assert_eq!(
            trajectory(task, 11, &commands),
            trajectory(task, 11, &commands),
            "{task:?}"
        );
    }
}

#[test]
fn different_seeds_give_different_scenes() {
    let a = common::env(TaskKind::Lift, 1).privileged_state();
    let b = common::env(TaskKind::Lift, 2).privileged_state();
    assert_ne!(a, b);
}

#[test]
fn restoring_a_snapshot_continues_bit_identically() {
    for task in TaskKind::iter() {
        let commands = expert_commands(task, 5, 250);
        let mut env = common::env(task, 5);
        for c in &commands[..50] {
            env.step(c);
        }
        let snapshot = env.snapshot();
        let first: Vec<Vec<u32>> = commands[50..]
            .iter()
            .map(|c| {
                env.step(c);
                state_bits(&env)
            })
            .collect();
        env.restore(&snapshot);
        let second: Vec<Vec<u32>> = commands[50..]
            .iter()
            .map(|c| {
                env.step(c);
                state_bits(&env)
            })
            .collect();
        assert_eq!(first.len(), 200);
        assert_eq!(
            first, second,
            "{task:?}: continuation after restore differs"
        );
    }
}

#[test]
fn every_task_reports_the_objects_it_names() {
    for task in TaskKind::iter() {
        let names: Vec<String> = common::env(task, 0)
            .privileged_state()
            .objects
            .into_iter()
            .map(|(name, _)| name)
            .collect();
        assert_eq!(names, task.object_names(), "{}", task.name());
    }
}
