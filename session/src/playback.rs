//! An episode opened for replay in the episode browser: the robot and the task's objects
//! drawn from the recorded `/tf` (a replay of the file, not a re-simulation), the recorded
//! camera image at the playhead found by seeking, and the timeline's spans (phases,
//! interventions) and markers (events, alarm onsets). [`Playhead`] is the player: play /
//! pause, speed, frame steps, jumps to events.

use std::path::Path;

use foxglove::messages::{
    FrameTransform, FrameTransforms, JointStates, PoseInFrame, Quaternion, Vector3,
};
use tandem_episode::schema::topic;
use tandem_episode::{
    EpisodeFile, EpisodeInfo, Event, EventKind, ImageKind, MonitorSample, ReadError, Step,
    StepLabel, StoredImage,
};
use tandem_sim::scene::{PosedScene, Visual};
use tandem_sim::{Pose, Rotation, Vector};

use crate::verify::{ReplayError, episode_env};
use tandem_protocols::protocol::{Span, extend_spans};

/// A point on the timeline: an event, or the onset of a monitor alarm.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Step index it happened at (into [`Playback::steps`]).
    pub index: usize,
    /// What happened.
    pub kind: EventKind,
    /// Its detail (a failure's name, the phase entered, ...).
    pub message: String,
}

/// A finished episode, read for replay.
pub struct Playback {
    file: EpisodeFile,
    /// Every step record, in order.
    pub steps: Vec<Step>,
    /// The names of the recorded joints (`/joint_states`), in `obs_state`'s order.
    pub joint_names: Vec<String>,
    /// The monitor's samples (empty if the episode was recorded without one).
    pub monitor: Vec<MonitorSample>,
    /// The derived class of every step (empty in files written before labels).
    pub labels: Vec<StepLabel>,
    /// Phases, in order.
    pub phases: Vec<Span>,
    /// Stretches where the human drove.
    pub interventions: Vec<Span>,
    /// Events and alarm onsets, in step order.
    pub markers: Vec<Marker>,
    /// Height of the task's floor (m), where the viewport draws its grid.
    pub floor_z: f32,
    scene: PosedScene,
    /// Per step: the pose of each of the scene's frames, in [`PosedScene::frames`]' order.
    poses: Vec<Vec<Pose>>,
    frame_names: Vec<String>,
    tcp: Vec<Option<Pose>>,
    tool_path: Vec<Vector>,
}

impl Playback {
    /// Reads the episode at `path`: its steps, `/tf`, events, labels and `/monitor` (the
    /// images stay in the file and are sought when shown). The scene's shapes come from the
    /// task (built from the episode's seed, not stepped) and the recorded robot's URDF.
    pub fn open(path: &Path) -> Result<Self, ReplayError> {
        let file = EpisodeFile::open(path)?;
        let not = |why: String| ReplayError::NotReplayable {
            path: path.to_path_buf(),
            why,
        };
        // The robot's shapes are its description's; the task's are its scene's (built from
        // the episode's seed, not stepped).
        let env = episode_env(&file)?;
        let scene = PosedScene::new(env.description(), &env);
        let frame_names: Vec<String> = scene.frames().into_iter().map(String::from).collect();
        // One pass over the file for every topic the replay needs (each pass decompresses
        // the images' chunks too).
        let read = file.read_topics(&[
            topic::STEP,
            topic::TF,
            topic::EE_POSE,
            topic::JOINT_STATES,
            topic::EVENTS,
            topic::MONITOR,
            topic::LABELS,
        ])?;
        let steps: Vec<Step> = read.json(topic::STEP)?;
        let transforms = read.protobuf::<FrameTransforms>(topic::TF)?;
        if transforms.len() != steps.len() {
            return Err(not(format!(
                "/tf has {} messages for {} steps",
                transforms.len(),
                steps.len()
            )));
        }
        let mut poses = Vec::with_capacity(steps.len());
        for ((_, frame), step) in transforms.iter().zip(&steps) {
            let mut at_step = Vec::with_capacity(frame_names.len());
            for name in &frame_names {
                let pose = frame
                    .transforms
                    .iter()
                    .find(|t| &t.child_frame_id == name)
                    .and_then(pose_of)
                    .ok_or_else(|| {
                        not(format!("/tf of step {} has no frame `{name}`", step.step))
                    })?;
                at_step.push(pose);
            }
            poses.push(at_step);
        }
        let tcp: Vec<Option<Pose>> = read
            .protobuf::<PoseInFrame>(topic::EE_POSE)?
            .into_iter()
            .map(|(_, p)| p.pose.as_ref().and_then(pose_parts))
            .collect();
        if tcp.len() != steps.len() {
            return Err(not(format!(
                "/ee_pose has {} messages for {} steps",
                tcp.len(),
                steps.len()
            )));
        }
        let tool_path = tcp.iter().flatten().map(|p| p.translation).collect();
        let joint_names = read
            .protobuf::<JointStates>(topic::JOINT_STATES)?
            .into_iter()
            .next()
            .map(|(_, j)| j.joints.into_iter().map(|j| j.name).collect())
            .unwrap_or_default();
        let events: Vec<Event> = read.json(topic::EVENTS)?;
        let monitor: Vec<MonitorSample> = read.json(topic::MONITOR)?;
        let labels: Vec<StepLabel> = read.json(topic::LABELS)?;
        let markers = markers(&steps, &events, &monitor);
        Ok(Self {
            floor_z: env.task().floor_height(),
            phases: spans(&steps, |s| Some(s.phase.as_str())),
            interventions: spans(&steps, |s| s.intervention.then_some("intervention")),
            markers,
            file,
            steps,
            joint_names,
            monitor,
            labels,
            scene,
            poses,
            frame_names,
            tcp,
            tool_path,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// The episode's `episode` record.
    pub fn info(&self) -> &EpisodeInfo {
        &self.file.info
    }

    /// The recorded cameras.
    pub fn cameras(&self) -> &[String] {
        &self.file.info.cameras
    }

    /// How many steps there are to play.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Whether the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The scene as recorded at step index `index` (clamped to the last step).
    pub fn visuals(&self, index: usize) -> Vec<Visual> {
        let Some(poses) = self.poses.get(index.min(self.len().saturating_sub(1))) else {
            // No steps: the scene's fixed parts alone.
            return self.scene.visuals(|_| None);
        };
        self.scene.visuals(|name| {
            let slot = self.frame_names.iter().position(|n| n == name)?;
            poses.get(slot).copied()
        })
    }

    /// The pose of a recorded frame (a link or an object) at step index `index`.
    pub fn frame_pose(&self, name: &str, index: usize) -> Option<Pose> {
        let slot = self.frame_names.iter().position(|n| n == name)?;
        self.poses.get(index)?.get(slot).copied()
    }

    /// The tool's recorded pose at step index `index` (`/ee_pose`).
    pub fn tcp(&self, index: usize) -> Option<Pose> {
        self.tcp.get(index).copied().flatten()
    }

    /// The tool's recorded positions, in step order (the viewport draws its path).
    pub fn tool_path(&self) -> &[Vector] {
        &self.tool_path
    }

    /// The gripper opening (m) recorded in `obs_state`, per step index (steps whose state
    /// is too short to hold it are left out).
    pub fn gripper_widths(&self) -> Vec<(usize, f32)> {
        let at = 2 * self.joint_names.len() + 7;
        self.steps
            .iter()
            .enumerate()
            .filter_map(|(i, s)| Some((i, *s.obs_state.get(at)?)))
            .collect()
    }

    /// The recorded colour image of `camera` nearest step index `index`, read by seeking to
    /// the chunk that holds it.
    pub fn image(&self, camera: &str, index: usize) -> Result<Option<StoredImage>, ReadError> {
        let Some(step) = self.steps.get(index) else {
            return Ok(None);
        };
        self.file.image_near(camera, ImageKind::Color, step.t)
    }

    /// A reader of every camera's image at the steps asked for, on a thread of its own.
    pub fn image_reader(&self) -> std::io::Result<ImageReader> {
        ImageReader::start(
            self.file.clone(),
            self.steps.iter().map(|s| s.t).collect(),
            self.cameras().to_vec(),
        )
    }

    /// The first marker after step index `index`, if any.
    pub fn next_marker(&self, index: usize) -> Option<&Marker> {
        self.markers.iter().find(|m| m.index > index)
    }

    /// The last marker before step index `index`, if any.
    pub fn previous_marker(&self, index: usize) -> Option<&Marker> {
        self.markers.iter().rev().find(|m| m.index < index)
    }
}

/// Every recorded camera's colour image nearest one step, as an [`ImageReader`] read them.
#[derive(Debug)]
pub struct CameraImages {
    /// The step index asked for.
    pub index: usize,
    /// Per camera: its image (`None` when it has none), or why it could not be read.
    pub images: Vec<(String, Result<Option<StoredImage>, String>)>,
}

/// Reads the recorded images at the playhead on a thread of its own, so a playing replay
/// never waits for a seek: ask for a step, take what has been read. When asks come faster
/// than reads, only the newest is read.
pub struct ImageReader {
    requests: std::sync::mpsc::Sender<usize>,
    results: std::sync::mpsc::Receiver<CameraImages>,
}

impl ImageReader {
    fn start(file: EpisodeFile, times: Vec<f64>, cameras: Vec<String>) -> std::io::Result<Self> {
        let (requests, asked) = std::sync::mpsc::channel::<usize>();
        let (answer, results) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("replay-images".into())
            .spawn(move || {
                while let Ok(mut index) = asked.recv() {
                    while let Ok(newer) = asked.try_recv() {
                        index = newer;
                    }
                    let Some(&t) = times.get(index) else { continue };
                    let images = cameras
                        .iter()
                        .map(|camera| {
                            let image = file
                                .image_near(camera, ImageKind::Color, t)
                                .map_err(|e| e.to_string());
                            (camera.clone(), image)
                        })
                        .collect();
                    if answer.send(CameraImages { index, images }).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self { requests, results })
    }

    /// Asks for the images at step index `index`.
    pub fn request(&self, index: usize) {
        // The thread only ends when this reader is dropped.
        let _ = self.requests.send(index);
    }

    /// The newest images read since the last take, if any.
    pub fn take(&self) -> Option<CameraImages> {
        self.results.try_iter().last()
    }
}

/// The speeds the player offers (× real time).
pub const SPEEDS: [f32; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

/// Where a replay is and how it moves: the step index shown, whether it plays, at what
/// speed. Playing advances by wall-clock time × speed at the episode's control rate.
#[derive(Clone, Debug, PartialEq)]
pub struct Playhead {
    /// Step index shown.
    pub index: usize,
    /// Whether it advances by itself.
    pub playing: bool,
    /// Index into [`SPEEDS`].
    speed: usize,
    /// Steps' fraction carried from one frame to the next.
    carry: f64,
}

impl Default for Playhead {
    fn default() -> Self {
        Self {
            index: 0,
            playing: false,
            speed: 2,
            carry: 0.0,
        }
    }
}

impl Playhead {
    /// The speed (× real time).
    pub fn speed(&self) -> f32 {
        SPEEDS[self.speed]
    }

    /// One speed up (up to 4×).
    pub fn faster(&mut self) {
        self.speed = (self.speed + 1).min(SPEEDS.len() - 1);
    }

    /// One speed down (down to 0.25×).
    pub fn slower(&mut self) {
        self.speed = self.speed.saturating_sub(1);
    }

    /// Plays, or pauses. Playing from the last step starts again from the first.
    pub fn toggle(&mut self, len: usize) {
        self.playing = !self.playing && len > 0;
        if self.playing && self.index + 1 >= len {
            self.index = 0;
        }
        self.carry = 0.0;
    }

    /// Goes to step index `index` (clamped), keeping play / pause.
    pub fn seek(&mut self, index: usize, len: usize) {
        self.index = index.min(len.saturating_sub(1));
        self.carry = 0.0;
    }

    /// Moves `delta` steps (a frame step), and pauses.
    pub fn step_by(&mut self, delta: i64, len: usize) {
        self.playing = false;
        let index = (self.index as i64 + delta).max(0) as usize;
        self.seek(index, len);
    }

    /// Advances a playing replay by `dt` seconds of wall-clock time at `control_hz`; stops
    /// at the last step.
    pub fn advance(&mut self, dt: f64, control_hz: u32, len: usize) {
        if !self.playing || len == 0 {
            return;
        }
        self.carry += dt * f64::from(self.speed()) * f64::from(control_hz);
        let whole = self.carry.floor();
        self.carry -= whole;
        self.index = (self.index + whole as usize).min(len - 1);
        if self.index + 1 >= len {
            self.playing = false;
        }
    }
}

/// Runs of consecutive steps with the same label (the protocols' own [`Span`]s, over step
/// numbers, which in a file are its step indexes: every file is one trajectory from step 0);
/// steps `key` labels `None` are in none.
fn spans(steps: &[Step], key: impl Fn(&Step) -> Option<&str>) -> Vec<Span> {
    let mut out: Vec<Span> = Vec::new();
    for step in steps {
        match key(step) {
            Some(label) => extend_spans(&mut out, label, step.step),
            // A gap: the next labelled step starts a span of its own.
            None => extend_spans(&mut out, "", step.step),
        }
    }
    out.retain(|span| !span.label.is_empty());
    out
}

/// The timeline's markers: every event but phase changes (the phase spans show those) and
/// backpressure, and each monitor alarm's onset when the file has no alarm events of its own.
fn markers(steps: &[Step], events: &[Event], monitor: &[MonitorSample]) -> Vec<Marker> {
    let index = |step: u32| {
        steps
            .partition_point(|s| s.step < step)
            .min(steps.len().saturating_sub(1))
    };
    let mut out: Vec<Marker> = events
        .iter()
        .filter(|e| !matches!(e.kind, EventKind::PhaseChange | EventKind::Backpressure))
        .map(|e| Marker {
            index: index(e.step),
            kind: e.kind,
            message: e.message.clone(),
        })
        .collect();
    if !out.iter().any(|m| m.kind == EventKind::Alarm) {
        let mut was = false;
        for sample in monitor {
            if sample.alarm && !was {
                out.push(Marker {
                    index: index(sample.step),
                    kind: EventKind::Alarm,
                    message: "monitor alarm".into(),
                });
            }
            was = sample.alarm;
        }
    }
    out.sort_by_key(|m| m.index);
    out
}

/// A recorded transform's pose.
pub(crate) fn pose_of(tf: &FrameTransform) -> Option<Pose> {
    Some(pose_from(tf.translation.as_ref()?, tf.rotation.as_ref()?))
}

/// A recorded pose.
fn pose_parts(p: &foxglove::messages::Pose) -> Option<Pose> {
    Some(pose_from(p.position.as_ref()?, p.orientation.as_ref()?))
}

fn pose_from(t: &Vector3, r: &Quaternion) -> Pose {
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32).normalize(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_playhead_plays_at_its_speed_and_stops_at_the_end() {
        let mut head = Playhead::default();
        head.toggle(100);
        assert!(head.playing);
        // 1 s at 1× and 20 Hz: 20 steps.
        head.advance(0.5, 20, 100);
        head.advance(0.5, 20, 100);
        assert_eq!(head.index, 20);
        head.faster();
        head.faster();
        assert_eq!(head.speed(), 4.0);
        head.advance(0.25, 20, 100);
        assert_eq!(head.index, 40);
        head.advance(10.0, 20, 100);
        assert_eq!((head.index, head.playing), (99, false));
        // Playing from the end starts again.
        head.toggle(100);
        assert_eq!((head.index, head.playing), (0, true));
        head.step_by(-5, 100);
        assert_eq!((head.index, head.playing), (0, false));
        head.step_by(3, 100);
        assert_eq!(head.index, 3);
        for _ in 0..10 {
            head.slower();
        }
        assert_eq!(head.speed(), 0.25);
    }
}
