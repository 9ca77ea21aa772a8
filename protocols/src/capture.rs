//! Turning the simulation's state into the episode's messages: one [`StepFrame`] per control
//! step (step record, joint states, every link / object / camera frame, TCP pose) and the
//! cameras' calibrations.

use foxglove::messages::{
    CameraCalibration, FrameTransform, FrameTransforms, JointState, JointStates, Pose, PoseInFrame,
    Quaternion, Vector3,
};
use tandem_sim::env::Env;
use tandem_sim::task::CameraSpec;

use crate::episode::{ActionSource, CalibrationFrame, RobotFile, Step, StepFrame};

/// The fixed frame every pose and transform is expressed in.
pub const WORLD_FRAME: &str = "world";

/// What drove one control step, besides the state the environment already knows.
#[derive(Clone, Debug)]
pub struct StepInput {
    /// The executed action (`TeleopCommand::to_action` layout).
    pub action: Vec<f32>,
    pub action_source: ActionSource,
    pub policy_action: Option<Vec<f32>>,
    pub human_action: Option<Vec<f32>>,
    pub reward: f32,
    pub phase: String,
    pub intervention: bool,
    pub done: bool,
}

/// The messages of the step `env` has just taken.
pub fn step_frame(env: &Env, input: StepInput) -> StepFrame {
    let observation = env.observation();
    let step = Step {
        // `step_index` counts steps taken; the first recorded step is 0.
        step: env.step_index().saturating_sub(1),
        t: env.time(),
        obs_state: observation.to_vector(),
        action: input.action,
        action_source: input.action_source,
        policy_action: input.policy_action,
        human_action: input.human_action,
        reward: input.reward,
        phase: input.phase,
        intervention: input.intervention,
        done: input.done,
    };
    let robot = env.robot();
    let joints = JointStates {
        timestamp: None,
        joints: robot
            .joints()
            .iter()
            .zip(
                observation
                    .joint_positions
                    .iter()
                    .zip(&observation.joint_velocities),
            )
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

/// The robot's URDF as recorded.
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
