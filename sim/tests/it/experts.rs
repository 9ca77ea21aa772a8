//! Expert success rates, failure detection under the right name, recovery, and resuming
//! from a state another driver left.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use tandem_command::{CommandFrame, GripperCommand, TeleopCommand};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::rollout::Ending;
use tandem_sim::task::{FailureReason, Task, TaskKind};

fn success_rate(task: TaskKind, seeds: u64) -> f64 {
    let successes = (0..seeds)
        .filter(|&s| common::run(task, s, None, true).ending == Ending::Success)
        .count();
    successes as f64 / seeds as f64
}

#[test]
fn lift_expert_succeeds_on_95_percent_of_50_seeds() {
    let rate = success_rate(TaskKind::Lift, 50);
    assert!(rate >= 0.95, "lift success rate {rate}");
}

#[test]
fn door_expert_succeeds_on_90_percent_of_50_seeds() {
    let rate = success_rate(TaskKind::Door, 50);
    assert!(rate >= 0.90, "door success rate {rate}");
}

/// Injects `failure` without recovery on `seeds` seeds; the first detected failure must be it.
fn detection_rate(task: TaskKind, failure: FailureReason, seeds: u64) -> f64 {
    let detected = (0..seeds)
        .filter(|&s| {
            let summary = common::run(task, 100 + s, Some(failure), false);
            let first = summary
                .failures
                .first()
                .map(|&(_, f)| f)
                .unwrap_or(FailureReason::Timeout);
            let ended_right = match failure {
                FailureReason::Timeout => summary.ending == Ending::Timeout,
                _ => summary.ending == Ending::Failure(failure),
            };
            ended_right && (failure == FailureReason::Timeout || first == failure)
        })
        .count();
    detected as f64 / seeds as f64
}

/// Each failure, injected in 10 episodes, is detected under its own name at least 9 times.
fn assert_each_detected(task: TaskKind, failures: &[FailureReason]) {
    for &failure in failures {
        let rate = detection_rate(task, failure, 10);
        assert!(
            rate >= 0.9,
            "{} detected in {rate} of episodes",
            failure.name()
        );
    }
}

#[test]
fn every_injected_lift_failure_is_detected_under_its_own_name() {
    assert_each_detected(
        TaskKind::Lift,
        &[
            FailureReason::MissedGrasp,
            FailureReason::Dropped,
            FailureReason::KnockedOffTable,
            FailureReason::Timeout,
        ],
    );
}

#[test]
fn every_injected_door_failure_is_detected_under_its_own_name() {
    assert_each_detected(TaskKind::Door, TaskKind::Door.failure_modes());
}

#[test]
fn recovery_after_a_missed_grasp_succeeds() {
    let seeds = 20;
    let recovered = (0..seeds)
        .filter(|&s| {
            let summary = common::run(
                TaskKind::Lift,
                200 + s,
                Some(FailureReason::MissedGrasp),
                true,
            );
            summary.ending == Ending::Success
                && summary.failures.first().map(|&(_, f)| f) == Some(FailureReason::MissedGrasp)
        })
        .count();
    assert!(
        recovered as f64 / seeds as f64 >= 0.9,
        "recovered in {recovered} of {seeds}"
    );
}

#[test]
fn an_unknown_failure_for_the_task_is_an_error() {
    let env = common::env(TaskKind::Lift, 0);
    let config = tandem_sim::expert::ExpertConfig {
        inject: Some(FailureReason::MissedHandle),
        ..Default::default()
    };
    let error =
        tandem_sim::expert::Expert::new(&env, config).expect_err("lift cannot miss a handle");
    assert!(error.to_string().contains("missed_handle"), "{error}");
}

#[test]
fn a_door_expert_taking_over_while_the_base_drives_through_goes_on_driving() {
    let mut env = common::env(TaskKind::Door, 3);
    let config = ExpertConfig::default();
    let mut expert = Expert::new(&env, config).expect("expert");
    let mut through = 0;
    for _ in 0..1500 {
        let action = expert.act(&env);
        if action.phase == "through" {
            through += 1;
            if through == 20 {
                break;
            }
        }
        env.step(&action.command);
    }
    assert_eq!(through, 20, "the expert reached the door and drove through");
    // Resumed there (a human taking over from a policy at this state): no stop to retract
    // the arm from a lever it left long ago.
    let mut resumed = Expert::resume(&env, config).expect("resumed");
    let action = resumed.act(&env);
    assert_eq!(action.phase, "through");
    assert!(action.command.base[0] > 0.2, "{:?}", action.command.base);
}

/// Runs the expert on `task` from `seed` until its phase is `phase`; the env there.
fn run_until(task: TaskKind, seed: u64, phase: &str) -> tandem_sim::env::Env {
    let mut env = common::env(task, seed);
    let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
    for _ in 0..1500 {
        let action = expert.act(&env);
        if action.phase == phase {
            return env;
        }
        env.step(&action.command);
    }
    panic!("the {task:?} expert never reached `{phase}`");
}

#[test]
fn a_lift_expert_resumed_above_the_cube_descends_and_at_the_grasp_point_closes() {
    // Resumed afresh at every step (DAgger labelling's labels), the expert must still move on
    // from the hover point and close at the bottom, not hover forever.
    for (reached, next) in [("descend", "descend"), ("close", "close")] {
        let env = run_until(TaskKind::Lift, 5, reached);
        let mut resumed = Expert::resume(&env, ExpertConfig::default()).expect("resumed");
        assert_eq!(
            resumed.act(&env).phase,
            next,
            "resumed where `{reached}` began"
        );
    }
}

#[test]
fn a_lift_experts_labels_lead_a_policy_holding_its_gripper_closed_back_over_the_cube() {
    // DAgger labelling's labeller is the expert resumed at every step. A policy that closed
    // the gripper on nothing and rose, and keeps it closed, leaves these states; the labels'
    // motion there must lead back over the cube (it once said "release here", holding the
    // tool still until the gripper opened, which the policy never did).
    let mut env = common::env(TaskKind::Lift, 7);
    let closing_and_rising = TeleopCommand {
        gripper: GripperCommand::Close,
        ..common::twist([0.0, 0.0, 0.2], [0.0; 3], CommandFrame::World)
    };
    for _ in 0..20 {
        env.step(&closing_and_rising);
    }
    for _ in 0..100 {
        let mut labeller = Expert::resume(&env, ExpertConfig::default()).expect("resumed");
        let label = labeller.act(&env).command;
        env.step(&TeleopCommand {
            gripper: GripperCommand::Close,
            ..label
        });
    }
    let Task::Lift(lift) = env.task() else {
        panic!("a lift env runs lift");
    };
    let offset = env.tcp_pose().translation - lift.cube_pose(env.world()).translation;
    assert!(
        offset.truncate().length() < 0.02 && offset.z < 0.15,
        "the labels left the tool {offset:?} from the cube"
    );
}

#[test]
fn an_expert_that_cannot_reach_the_cube_says_where_it_stalled_and_what_held_it() {
    // The cube at the table's far corner, beyond the arm's reach pointing down: the expert
    // never gets over it, and at the timeout says so with the figures.
    let mut env = common::env(TaskKind::Lift, 0);
    let Task::Lift(lift) = env.task() else {
        panic!("a lift env runs lift");
    };
    let cube = lift.cube;
    let corner = tandem_sim::Vector::new(0.83, 0.38, tandem_sim::task::lift::CUBE_HALF);
    env.world_mut()
        .bodies
        .get_mut(cube)
        .expect("the cube")
        .set_translation(corner, true);
    let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
    let summary = tandem_sim::rollout::run_expert(&mut env, &mut expert, |_| {});
    assert_eq!(summary.ending, Ending::Timeout);
    let why = expert.stall_reason(&env);
    assert!(
        why.starts_with("the scripted expert was still at `approach`"),
        "{why}"
    );
    let heading = env.tcp_pose().translation - (corner + tandem_sim::Vector::Z * 0.10);
    let said = format!(
        "its tool was {:.1} cm from where it was heading",
        heading.length() * 100.0
    );
    assert!(why.contains(&said), "{why} (expected {said})");
    assert!(
        why.contains("held back by") || why.contains("no joint was at a limit"),
        "{why}"
    );

    // An injected timeout is no stall: the expert says it was told to.
    let mut env = common::env(TaskKind::Lift, 0);
    let config = ExpertConfig {
        inject: Some(FailureReason::Timeout),
        ..ExpertConfig::default()
    };
    let mut expert = Expert::new(&env, config).expect("expert");
    tandem_sim::rollout::run_expert(&mut env, &mut expert, |_| {});
    assert!(expert.stall_reason(&env).contains("told to time out"));
}
