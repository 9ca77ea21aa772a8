//! Turning the simulation's state into the episode's messages: one [`StepFrame`] per control
//! step (step record, joint states, every link / object / camera frame, TCP pose) and the
//! cameras' calibrations.

use foxglove::messages::{
    CameraCalibration, FrameTransform, FrameTransforms, JointState, JointStates, Pose, PoseInFrame,
    Quaternion, Vector3,
};
use tandem_command::Action;
use tandem_episode::{CalibrationFrame, RobotFile, Step, StepFrame};
use tandem_sim::env::Env;
use tandem_sim::task::CameraSpec;

use crate::engine::StepRecord;

/// The fixed frame every pose and transform is expressed in.
pub const WORLD_FRAME: &str = "world";

/// The messages of the step `env` has just taken, as the engine recorded it.
pub fn step_frame(env: &Env, record: &StepRecord) -> StepFrame {
    let step = Step {
        step: record.step,
        t: record.t,
        obs_state: record.obs_state.clone(),
        action: record.action.to_vec(),
        action_source: record.action_source,
        command_frame: <&str>::from(record.command.frame).to_string(),
        policy_action: record.policy_action.as_ref().map(Action::to_vec),
        human_action: record.human_action.as_ref().map(Action::to_vec),
        policy_latency_ms: record.policy_latency_ms,
        policy_late: record.policy_late,
        reward: record.reward,
        phase: record.phase.clone(),
        intervention: record.intervention,
        done: record.done(),
    };
    let robot = env.robot();
    // `obs_state` starts with the joint positions, then the joint velocities.
    let n = robot.joints().len();
    let positions = record.obs_state.get(..n).unwrap_or_default();
    let velocities = record.obs_state.get(n..2 * n).unwrap_or_default();
    let joints = JointStates {
        timestamp: None,
        joints: robot
            .joints()
            .iter()
            .zip(positions.iter().zip(velocities))
            .map(|(joint, (&q, &qd))| JointState {
                name: joint.name.clone(),
                position: Some(f64::from(q)),
                velocity: Some(f64::from(qd)),
                acceleration: None,
                effort: None,
            })
            .collect(),
    };
    let description = env.description();
    let mut transforms: Vec<FrameTransform> = description
        .links
        .iter()
        .enumerate()
        .map(|(i, link)| transform(&link.name, robot.link_pose(env.world(), i)))
        .collect();
    transforms.extend(
        env.privileged_state()
            .objects
            .into_iter()
            .map(|(name, pose)| transform(&name, pose)),
    );
    transforms.extend(env.cameras().iter().map(|c| transform(&c.name, c.pose)));
    StepFrame {
        step,
        joints,
        transforms: FrameTransforms { transforms },
        ee_pose: PoseInFrame {
            timestamp: None,
            frame_id: WORLD_FRAME.into(),
            pose: Some(pose(env.tcp_pose())),
        },
    }
}

/// The pinhole calibration of a camera (no distortion; principal point at the centre).
pub fn calibration(camera: &CameraSpec, step: u32, t: f64) -> CalibrationFrame {
    let f = f64::from(camera.focal_px());
    let (cx, cy) = (camera.width as f64 / 2.0, camera.height as f64 / 2.0);
    CalibrationFrame {
        camera: camera.name.clone(),
        step,
        t,
        calibration: CameraCalibration {
            timestamp: None,
            frame_id: camera.name.clone(),
            width: camera.width,
            height: camera.height,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        },
    }
}

/// The robot's URDF as recorded, and an operator's robot's profile as driven.
pub fn robot_file(env: &Env) -> RobotFile {
    let description = env.description();
    let name = description
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| format!("{}.urdf", description.name));
    RobotFile {
        name,
        text: description.urdf_text.clone(),
        profile: env.profile().map(|p| p.profile.to_toml()),
    }
}

fn transform(child: &str, p: tandem_sim::Pose) -> FrameTransform {
    let Pose {
        position,
        orientation,
    } = pose(p);
    FrameTransform {
        timestamp: None,
        parent_frame_id: WORLD_FRAME.into(),
        child_frame_id: child.into(),
        translation: position,
        rotation: orientation,
    }
}

fn pose(p: tandem_sim::Pose) -> Pose {
    let [x, y, z] = p.translation.to_array().map(f64::from);
    let [qx, qy, qz, qw] = p.rotation.to_array().map(f64::from);
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        }),
    }
}
