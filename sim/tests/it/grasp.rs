//! The expert's grasp holds: lifted 10 cm and held 5 s with less than 5 mm slip.

use crate::common;

use tandem_command::TeleopCommand;
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::task::{Task, TaskKind};

#[test]
fn lifted_cube_is_held_for_five_seconds_without_slipping() {
    let mut env = common::env(TaskKind::Lift, 7);
    let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
    let mut succeeded = false;
    for _ in 0..300 {
        let action = expert.act(&env);
        if env.step(&action.command).success {
            succeeded = true;
            break;
        }
    }
    assert!(succeeded, "the expert did not lift the cube");
    let Task::Lift(task) = env.task().clone() else {
        unreachable!()
    };
    assert!(task.cube_height(env.world()) >= 0.10);
    let relative = |env: &tandem_sim::env::Env| {
        env.tcp_pose()
            .inverse()
            .transform_point(task.cube_pose(env.world()).translation)
    };
    let start = relative(&env);
    for _ in 0..100 {
        env.step(&TeleopCommand::idle());
    }
    let slip = (relative(&env) - start).length();
    assert!(
        slip < 0.005,
        "the cube slipped {slip:.4} m in the gripper over 5 s"
    );
    assert!(
        task.cube_height(env.world()) >= 0.10,
        "the cube sank to {}",
        task.cube_height(env.world())
    );
}
