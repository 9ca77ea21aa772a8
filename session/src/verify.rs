//! The determinism check: an episode's recorded commands replayed from its seed in a fresh
//! headless environment (no cameras), the tool and the task's objects compared with the
//! recorded ones at every step. A file that passes is a faithful record of what the
//! simulation did; one that fails was altered, or recorded by a build that simulates
//! differently.

use std::path::Path;

use foxglove::messages::FrameTransforms;
use tandem_command::{Action, CommandFrame, TeleopCommand};
use tandem_episode::schema::topic;
use tandem_episode::{
    EpisodeFile, EpisodeInfo, ReadError, RelabelError, ReplayCheck, Step, record_replay_check,
};
use tandem_sim::description::RobotDescription;
use tandem_sim::env::{Env, EnvConfig, EnvError};
use tandem_sim::profile::RobotProfile;
use tandem_sim::task::TaskKind;
use tandem_sim::{Pose, Rotation, Vector};

use crate::playback::pose_of;
use tandem_protocols::protocol::ProtocolKind;

/// Largest tool or object position error (m) a replay may show and pass.
pub const POSITION_TOLERANCE_M: f64 = 1e-4;
/// Largest orientation error (rad) a replay may show and pass.
pub const ANGLE_TOLERANCE_RAD: f64 = 1e-3;

/// Why an episode could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The environment cannot be built.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The result cannot be written into the file (it is unchanged).
    #[error(transparent)]
    Write(#[from] RelabelError),
    /// The file lacks what a replay needs, or names what this build does not have.
    #[error("{}: cannot replay: {why}", path.display())]
    NotReplayable {
        /// The episode file.
        path: std::path::PathBuf,
        /// What is missing.
        why: String,
    },
}

/// Replays the episode at `path` and compares it with what was recorded.
pub fn replay_check(path: &Path) -> Result<ReplayCheck, ReplayError> {
    let file = EpisodeFile::open(path)?;
    let not = |why: String| ReplayError::NotReplayable {
        path: path.to_path_buf(),
        why,
    };
    let info = &file.info;
    let task = episode_task(path, info)?;
    let protocol: ProtocolKind = info
        .protocol
        .parse()
        .map_err(|_| not(format!("unknown protocol `{}`", info.protocol)))?;
    let steps = file.steps()?;
    if steps.iter().any(|s| s.command_frame.is_empty()) {
        return Err(not(
            "written before command frames were recorded".to_string()
        ));
    }
    let transforms = file.protobuf_messages::<FrameTransforms>(topic::TF)?;
    let mut env = episode_env(&file)?;
    protocol.build().limits().apply(&mut env);
    let objects = task.object_names();
    let joints = env.robot().joints().len();
    let mut check = ReplayCheck {
        steps: 0,
        max_position_error_m: 0.0,
        max_angle_error_rad: 0.0,
        worst_step: 0,
        passed: true,
        tolerance_m: POSITION_TOLERANCE_M,
        tolerance_rad: ANGLE_TOLERANCE_RAD,
    };
    for (i, step) in steps.iter().enumerate() {
        let command = command_of(step, &env).ok_or_else(|| {
            not(format!(
                "step {}: action {:?} in frame `{}` is not a command",
                step.step, step.action, step.command_frame
            ))
        })?;
        env.step(&command);
        let mut recorded = vec![
            tcp_of(&step.obs_state, joints)
                .ok_or_else(|| not(format!("step {}: obs_state too short", step.step)))?,
        ];
        let mut replayed = vec![env.tcp_pose()];
        if let Some((_, frame)) = transforms.get(i) {
            let state = env.privileged_state();
            for name in objects {
                if let (Some(r), Some(p)) = (pose_in(frame, name), state.object(name)) {
                    recorded.push(r);
                    replayed.push(p);
                }
            }
        }
        for (r, p) in recorded.iter().zip(&replayed) {
            let position = f64::from((r.translation - p.translation).length());
            let angle = angle_between(r.rotation, p.rotation);
            if position > check.max_position_error_m {
                check.max_position_error_m = position;
                check.worst_step = step.step;
            }
            check.max_angle_error_rad = check.max_angle_error_rad.max(angle);
        }
        check.steps += 1;
    }
    check.passed = check.max_position_error_m <= POSITION_TOLERANCE_M
        && check.max_angle_error_rad <= ANGLE_TOLERANCE_RAD;
    Ok(check)
}

/// [`replay_check`], and the result written into the file as its `replay_check` record.
pub fn check_and_record(path: &Path) -> Result<ReplayCheck, ReplayError> {
    let check = replay_check(path)?;
    record_replay_check(path, &check)?;
    Ok(check)
}

/// The command a recorded step executed: its action in its frame, for this robot's gripper.
pub(crate) fn command_of(step: &Step, env: &Env) -> Option<TeleopCommand> {
    let frame: CommandFrame = step.command_frame.parse().ok()?;
    let action = Action::from_slice(&step.action)?;
    Some(action.to_command(frame, env.gripper().map(|g| g.max_width)))
}

/// The angle (rad) between two orientations, in f64 through atan2 (stable for the tiny
/// angles a replay shows, where an f32 `acos` of a dot product near 1 is not).
fn angle_between(a: Rotation, b: Rotation) -> f64 {
    let d = a.inverse() * b;
    let v = (f64::from(d.x).powi(2) + f64::from(d.y).powi(2) + f64::from(d.z).powi(2)).sqrt();
    2.0 * v.atan2(f64::from(d.w).abs())
}

/// The tool pose in an `obs_state` with `joints` joints.
fn tcp_of(obs: &[f32], joints: usize) -> Option<Pose> {
    let p = obs.get(2 * joints..2 * joints + 7)?;
    Some(Pose::from_parts(
        Vector::new(p[0], p[1], p[2]),
        Rotation::from_xyzw(p[3], p[4], p[5], p[6]).normalize(),
    ))
}

/// A named frame's pose in one step's `/tf`.
fn pose_in(frame: &FrameTransforms, name: &str) -> Option<Pose> {
    pose_of(frame.transforms.iter().find(|t| t.child_frame_id == name)?)
}

/// The environment an episode was recorded in, as reset from its seed: its task with the
/// built-in robot, or an operator's robot from its URDF (where it was recorded from, for its
/// meshes) and the profile recorded with the episode.
pub(crate) fn episode_env(file: &EpisodeFile) -> Result<Env, ReplayError> {
    let path = file.path();
    let info = &file.info;
    let not = |why: String| ReplayError::NotReplayable {
        path: path.to_path_buf(),
        why,
    };
    let task = episode_task(path, info)?;
    let config = EnvConfig::new(task, info.seed);
    let Some(source) = &info.robot_source else {
        if info.robot != task.robot().name() {
            return Err(not(format!(
                "robot `{}` is neither the task's built-in {} nor recorded with its URDF's path and profile (recorded by an older build)",
                info.robot,
                task.robot().name()
            )));
        }
        return Ok(Env::new(config)?);
    };
    let robot = file
        .robot_file()?
        .ok_or_else(|| not("the robot's URDF is not attached".into()))?;
    let profile = robot
        .profile
        .as_deref()
        .ok_or_else(|| not("the robot's profile is not attached".into()))?;
    let source = std::path::Path::new(source);
    let description = RobotDescription::from_str_at(&robot.text, source).map_err(|e| {
        not(format!(
            "its robot, recorded from {}: {e}",
            source.display()
        ))
    })?;
    let profile = RobotProfile::parse(profile, path).map_err(|e| not(e.to_string()))?;
    profile
        .check(&description, path)
        .map_err(|e| not(e.to_string()))?;
    Ok(Env::with_robot(
        config,
        std::sync::Arc::new(description),
        profile.setup(),
    )?)
}

/// The task an episode was recorded in.
pub(crate) fn episode_task(path: &Path, info: &EpisodeInfo) -> Result<TaskKind, ReplayError> {
    info.task.parse().map_err(|_| ReplayError::NotReplayable {
        path: path.to_path_buf(),
        why: format!("unknown task `{}`", info.task),
    })
}
