//! Joint motors reach their targets under gravity.

use crate::common;

use tandem_sim::task::TaskKind;

#[test]
fn arm_joints_settle_within_a_hundredth_of_a_radian_of_their_targets() {
    let postures: [[f32; 7]; 3] = [
        tandem_sim::assets::ARM7_HOME,
        [0.5, 0.3, -0.4, -1.8, 0.6, 1.9, -0.3],
        [-1.0, 0.8, 0.5, -1.2, -0.8, 2.4, 1.2],
    ];
    for task in [TaskKind::Lift, TaskKind::Door] {
        for posture in postures {
            let mut env = common::env(task, 0);
            let arm: Vec<usize> = env.arm().arm_joints.clone();
            let robot = env.robot().clone();
            for (k, &joint) in arm.iter().enumerate() {
                robot.set_joint_target(env.world_mut(), joint, posture[k], 0.0);
            }
            // 3 s of physics (the motors move the arm across the workspace, then settle).
            for _ in 0..1500 {
                env.world_mut().step();
            }
            let q = env.robot().joint_positions(env.world());
            for (k, &joint) in arm.iter().enumerate() {
                let error = (q[joint] - posture[k]).abs();
                assert!(
                    error < 0.01,
                    "{task:?}: joint {} is {error:.4} rad from its target",
                    env.robot().joints()[joint].name
                );
            }
        }
    }
}
