//! A rewound take's file begins with its parent's steps: the parent's messages before the
//! branch step (state topics, events, monitor samples, camera images) read back from the
//! finished parent and handed to the branch's writer, which writes them again with its own
//! indexes. The URDF and the calibrations are the branch writer's own, written at its start;
//! the derived labels are derived again when the branch is finished.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use foxglove::messages::{CompressedVideo, FrameTransforms, JointStates, PoseInFrame, RawImage};
use mcap::sans_io::IndexedReaderOptions;
use prost::Message as _;

use super::queued_writer::{QueuedWriter, WriterStopped};
use super::reader::{EpisodeFile, ReadError, ReadProblem};
use super::schema::{Event, MonitorSample, Step, topic};
use super::writer::{CameraFrame, EpisodeMessage, ImageKind, StepFrame, VideoFrame, WriteError};

/// Why a branch could not be started from its parent.
#[derive(Debug, thiserror::Error)]
pub enum BranchError {
    /// The branch's file cannot be started.
    #[error(transparent)]
    Start(#[from] WriteError),
    /// The parent cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The branch's writer stopped.
    #[error(transparent)]
    Writer(#[from] WriterStopped),
    /// The thread that copies the parent's steps could not be started.
    #[error("cannot start the thread that copies the parent's steps: {0}")]
    Thread(String),
    /// The parent's topics do not line up (a step without its `/tf`, say).
    #[error("{}: {why}", path.display())]
    Inconsistent {
        /// The parent file.
        path: std::path::PathBuf,
        /// What does not line up.
        why: String,
    },
}

/// What was copied into the branch.
#[derive(Clone, Debug, PartialEq)]
pub struct Prefix {
    /// Steps copied (the parent's steps `0..steps`).
    pub steps: u32,
    /// Colour images copied, over every camera.
    pub color_images: u64,
}

/// Sends the messages of the steps before `before_step` of the finished `parent` to
/// `writer`, in step order (each step's events, then the step, then its monitor sample), then
/// its images. The parent is read through the handle it was opened with, so it may be moved
/// (to the trash) meanwhile.
pub fn copy_prefix(
    parent: &EpisodeFile,
    before_step: u32,
    writer: &mut QueuedWriter,
) -> Result<Prefix, BranchError> {
    let inconsistent = |why: String| BranchError::Inconsistent {
        path: parent.path().to_path_buf(),
        why,
    };
    let read = parent.read_topics(&[
        topic::STEP,
        topic::JOINT_STATES,
        topic::TF,
        topic::EE_POSE,
        topic::EVENTS,
        topic::MONITOR,
    ])?;
    let steps: Vec<Step> = read.json(topic::STEP)?;
    let joints = read.protobuf::<JointStates>(topic::JOINT_STATES)?;
    let transforms = read.protobuf::<FrameTransforms>(topic::TF)?;
    let poses = read.protobuf::<PoseInFrame>(topic::EE_POSE)?;
    let events: Vec<Event> = read.json(topic::EVENTS)?;
    let samples: Vec<MonitorSample> = read.json(topic::MONITOR)?;
    if [joints.len(), transforms.len(), poses.len()] != [steps.len(); 3] {
        return Err(inconsistent(format!(
            "{} steps, but {} joint states, {} /tf and {} /ee_pose messages",
            steps.len(),
            joints.len(),
            transforms.len(),
            poses.len()
        )));
    }
    let mut prefix = Prefix {
        steps: 0,
        color_images: 0,
    };
    let mut events = events.into_iter().peekable();
    let mut samples = samples.into_iter().peekable();
    let frames = steps
        .into_iter()
        .zip(joints)
        .zip(transforms)
        .zip(poses)
        .take_while(|(((step, _), _), _)| step.step < before_step);
    for (((step, (_, joints)), (_, transforms)), (_, ee_pose)) in frames {
        while let Some(event) = events.next_if(|e| e.step <= step.step) {
            writer.send_copied(EpisodeMessage::Event(event))?;
        }
        let number = step.step;
        writer.send_copied(EpisodeMessage::Step(Box::new(StepFrame {
            step,
            joints,
            transforms,
            ee_pose,
        })))?;
        while let Some(sample) = samples.next_if(|s| s.step <= number) {
            writer.send_copied(EpisodeMessage::Monitor(sample))?;
        }
        prefix.steps += 1;
    }
    prefix.color_images = copy_images(parent, before_step, writer)?;
    Ok(prefix)
}

/// Sends `parent`'s images of the steps before `before_step` to `writer`; returns how many
/// colour images (raw or H.264 frames) it sent.
fn copy_images(
    parent: &EpisodeFile,
    before_step: u32,
    writer: &mut QueuedWriter,
) -> Result<u64, BranchError> {
    let mut color_images = 0;
    // Every camera's images in one pass, in log-time order (each pass decompresses every
    // chunk), up to the first of the branch's own steps.
    // An H.264 stream is copied frame by frame as it was encoded; the branch's own frames
    // start a stream of their own at a keyframe.
    let mut topics: Vec<(String, String, ImageKind)> = Vec::new();
    for camera in &parent.info.cameras {
        topics.push((
            topic::camera_image(camera),
            camera.clone(),
            ImageKind::Color,
        ));
        topics.push((
            topic::camera_video(camera),
            camera.clone(),
            ImageKind::Color,
        ));
        topics.push((
            topic::camera_depth(camera),
            camera.clone(),
            ImageKind::Depth,
        ));
    }
    let of_channel: BTreeMap<u16, (String, ImageKind)> = parent
        .summary()
        .channels
        .iter()
        .filter_map(|(id, channel)| {
            let (_, camera, kind) = topics.iter().find(|(t, _, _)| *t == channel.topic)?;
            Some((*id, (camera.clone(), *kind)))
        })
        .collect();
    let video_channels: Vec<u16> = parent
        .summary()
        .channels
        .iter()
        .filter(|(_, c)| {
            c.schema
                .as_ref()
                .is_some_and(|s| s.name == "foxglove.CompressedVideo")
        })
        .map(|(id, _)| *id)
        .collect();
    let names: Vec<&str> = topics.iter().map(|(t, _, _)| t.as_str()).collect();
    let mut failed = None;
    parent.visit(IndexedReaderOptions::new(), &names, |header, data| {
        if header.sequence >= before_step {
            return Ok(ControlFlow::Break(()));
        }
        let Some((camera, kind)) = of_channel.get(&header.channel_id) else {
            return Ok(ControlFlow::Continue(()));
        };
        let bad = |e: prost::DecodeError| ReadProblem::Message {
            topic: format!("/camera/{camera}"),
            sequence: header.sequence,
            message: e.to_string(),
        };
        let t = header.log_time.saturating_sub(parent.info.start_time_ns) as f64 * 1e-9;
        let step = header.sequence;
        let camera = camera.clone();
        let message = if video_channels.contains(&header.channel_id) {
            let video = CompressedVideo::decode(data).map_err(bad)?;
            EpisodeMessage::Video(Box::new(VideoFrame {
                camera,
                step,
                t,
                video,
            }))
        } else {
            let image = RawImage::decode(data).map_err(bad)?;
            EpisodeMessage::Image(Box::new(CameraFrame {
                camera,
                kind: *kind,
                step,
                t,
                image,
            }))
        };
        if let Err(e) = writer.send_copied(message) {
            failed = Some(e);
            return Ok(ControlFlow::Break(()));
        }
        if *kind == ImageKind::Color {
            color_images += 1;
        }
        Ok(ControlFlow::Continue(()))
    })?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    Ok(color_images)
}
