//! Writing one episode file: `<id>.mcap.part`, synced as it grows, renamed to `<id>.mcap`
//! when finished.
//!
//! [`EpisodeWriter`] does the encoding and the file handling on the calling thread; the
//! [`QueuedWriter`](super::QueuedWriter) runs it on a thread of its own so the control loop never
//! waits on the disk.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use foxglove::Encode;
use foxglove::messages::{
    CameraCalibration, CompressedVideo, FrameTransforms, JointStates, PoseInFrame, RawImage,
};
use serde::Serialize;

use super::h264::{H264Encoder, H264Settings};
use super::labels::{self, LabelRule, StepDriver};
use super::schema::{
    EpisodeInfo, Event, MonitorSample, Outcome, PROFILE_MEDIA_TYPE, RobotDescriptionMessage, Step,
    StepTotals, Termination, URDF_MEDIA_TYPE, json_schema, record, topic,
};

/// Extension of an episode being written.
pub const PART_EXTENSION: &str = "mcap.part";
/// Extension of a finished episode.
pub const EPISODE_EXTENSION: &str = "mcap";

/// Chunk compression of an episode file (named `lz4`, `zstd-1` (or `zstd`), `none`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    strum::EnumIter,
    strum::EnumString,
    strum::IntoStaticStr,
)]
#[strum(serialize_all = "snake_case")]
pub enum ChunkCompression {
    /// lz4 frame: fast enough for two cameras on one core (the default).
    #[default]
    Lz4,
    /// zstd level 1: smaller files, more CPU.
    #[strum(to_string = "zstd-1", serialize = "zstd")]
    Zstd,
    /// Uncompressed chunks.
    None,
}

impl ChunkCompression {
    /// The name used on the command line and in the benchmark table.
    pub fn name(self) -> &'static str {
        self.into()
    }

    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Self::Lz4 => Some(mcap::Compression::Lz4),
            Self::Zstd => Some(mcap::Compression::Zstd),
            Self::None => None,
        }
    }
}

/// How an episode file is written.
#[derive(Clone, Debug, PartialEq)]
pub struct WriteConfig {
    /// Chunk compression (lz4 by default).
    pub compression: ChunkCompression,
    /// Uncompressed bytes after which a chunk is closed.
    pub chunk_size: u64,
    /// Longest time between two `fsync`s while recording (events sync at once).
    pub sync_interval: std::time::Duration,
    /// Messages the writer thread's queue holds before the control loop has to wait.
    pub queue_capacity: usize,
    /// How `/episode/labels` is derived when the episode is finished.
    pub labels: LabelRule,
    /// How RGB camera images are stored.
    pub video: VideoCodec,
}

/// How an episode stores its RGB camera images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoCodec {
    /// `foxglove.RawImage` rgb8 on `/camera/<name>/image`, and depth as `32FC1` metres:
    /// lossless, 2.5 GB per hour of two rendered 640×360 cameras at 20 Hz (95 GB with sensor
    /// noise; depth adds about 60 GB).
    Raw,
    /// `foxglove.CompressedVideo` H.264 on `/camera/<name>/video`, encoded on the writer
    /// thread: 0.12 GB per hour of the same cameras, 39-41 dB PSNR (the default); depth as
    /// `16UC1` millimetres (see [`depth_in_millimetres`]).
    H264 {
        /// The quantiser of every frame (0-51).
        qp: u8,
        /// Frames between keyframes (`None`: one a second at the episode's control rate).
        keyframe_interval: Option<u32>,
    },
}

impl Default for VideoCodec {
    /// H.264 at the default quantiser, a keyframe a second.
    fn default() -> Self {
        VideoCodec::H264 {
            qp: crate::h264::DEFAULT_QP,
            keyframe_interval: None,
        }
    }
}

impl Default for WriteConfig {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Lz4,
            chunk_size: 4 << 20,
            sync_interval: std::time::Duration::from_secs(1),
            queue_capacity: 256,
            labels: LabelRule::default(),
            video: VideoCodec::default(),
        }
    }
}

/// The robot's URDF, recorded as an attachment and on `/robot_description`, and an
/// operator's robot's profile as driven (an attachment of its own), so the episode can be
/// replayed with the same robot.
#[derive(Clone, Debug)]
pub struct RobotFile {
    /// Attachment name, e.g. `arm7.urdf`.
    pub name: String,
    /// The URDF text.
    pub text: String,
    /// The robot profile as TOML (`None` for a built-in robot), attached as
    /// `<name without .urdf>.tandem.toml`.
    pub profile: Option<String>,
}

/// The state topics of one control step, recorded together.
#[derive(Clone, Debug)]
pub struct StepFrame {
    /// The `/episode/step` message.
    pub step: Step,
    /// `/joint_states` (timestamp set by the writer).
    pub joints: JointStates,
    /// `/tf` (timestamps set by the writer).
    pub transforms: FrameTransforms,
    /// `/ee_pose` (timestamp set by the writer).
    pub ee_pose: PoseInFrame,
}

/// The profile attachment's name for the URDF attachment `urdf_name`.
fn profile_attachment_name(urdf_name: &str) -> String {
    let stem = urdf_name.strip_suffix(".urdf").unwrap_or(urdf_name);
    format!("{stem}.tandem.toml")
}

/// Which image topic of a camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    /// `rgb8` on `/camera/<name>/image`.
    Color,
    /// `32FC1` metres on `/camera/<name>/depth`.
    Depth,
}

/// One camera frame, from the renderer or any other source.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    /// Name of the camera (the `<name>` in its topics).
    pub camera: String,
    /// Which of the camera's image topics it goes on.
    pub kind: ImageKind,
    /// Control step the frame belongs to (the MCAP `sequence`).
    pub step: u32,
    /// Simulation time (s).
    pub t: f64,
    /// The image (timestamp set by the writer).
    pub image: RawImage,
}

/// One encoded frame of a camera's H.264 stream.
#[derive(Clone, Debug)]
pub struct VideoFrame {
    /// Name of the camera.
    pub camera: String,
    /// Control step the frame belongs to (the MCAP `sequence`).
    pub step: u32,
    /// Simulation time (s).
    pub t: f64,
    /// The frame (timestamp set by the writer).
    pub video: CompressedVideo,
}

/// A camera's intrinsics, recorded once and again when they change.
#[derive(Clone, Debug)]
pub struct CalibrationFrame {
    /// Name of the camera.
    pub camera: String,
    /// Control step it is recorded at (the MCAP `sequence`).
    pub step: u32,
    /// Simulation time (s).
    pub t: f64,
    /// The intrinsics (timestamp set by the writer).
    pub calibration: CameraCalibration,
}

/// Anything the recorder writes during an episode.
#[derive(Clone, Debug)]
pub enum EpisodeMessage {
    /// The state topics of one control step.
    Step(Box<StepFrame>),
    /// One camera image.
    Image(Box<CameraFrame>),
    /// One frame of a camera's H.264 stream as already encoded (a rewound take's copy of its
    /// parent's), written as it is.
    Video(Box<VideoFrame>),
    /// A camera's intrinsics, for `/camera/<name>/calibration`.
    Calibration(Box<CalibrationFrame>),
    /// An entry of `/episode/events`.
    Event(Event),
    /// A monitor's sample, for `/monitor`.
    Monitor(MonitorSample),
}

/// The failure reason of an episode the operator discarded (it is in the trash).
pub const DISCARDED: &str = "discarded";

/// The operator's or the task's verdict, turned into the [`Outcome`] when the file is finished.
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    /// Whether the episode succeeded.
    pub success: bool,
    /// How the episode ended.
    pub termination: Termination,
    /// Empty when none.
    pub failure_reason: String,
    /// Who gave the verdict (`task`, `recovery` or an operator's name).
    pub labeler: String,
}

impl Label {
    /// The outcome of an episode with these step totals and protocol checks.
    pub fn outcome(
        &self,
        totals: &StepTotals,
        revision: u32,
        checks: &BTreeMap<String, String>,
    ) -> Outcome {
        Outcome {
            success: self.success,
            termination: self.termination,
            failure_reason: self.failure_reason.clone(),
            num_steps: totals.num_steps,
            num_interventions: totals.num_interventions,
            total_reward: totals.total_reward,
            labeler: self.labeler.clone(),
            revision,
            checks: checks.clone(),
        }
    }
}

/// A recording that could not be written. The `.part` written so far stays on disk and can be
/// recovered; no other file is touched.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file operation failed. (Its message holds the cause, so the cause is not also
    /// chained as the error's source: each is printed once.)
    #[error("{}: {action}: {cause}", path.display())]
    Io {
        /// The file or folder it was on.
        path: PathBuf,
        /// What was being done (e.g. `syncing to disk`).
        action: &'static str,
        /// The operating system's error.
        cause: io::Error,
    },
    /// The MCAP writer failed, other than by an I/O error.
    #[error("{}: {action}: {cause}", path.display())]
    Mcap {
        /// The file being written.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The MCAP library's error.
        cause: mcap::McapError,
    },
    /// The file already exists (or another writer holds the part); nothing is overwritten.
    #[error("{}: already exists; an episode is never overwritten", path.display())]
    Exists {
        /// The file in the way.
        path: PathBuf,
    },
    /// A message cannot be encoded.
    #[error("{}: cannot encode a {topic} message: {message}", path.display())]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// Topic of the message.
        topic: String,
        /// The encoder's error.
        message: String,
    },
}

impl WriteError {
    /// An MCAP error about `path`; an I/O error underneath (disk full, file too large) is
    /// reported as such, with the operating system's message.
    pub(crate) fn from_mcap(path: PathBuf, action: &'static str, error: mcap::McapError) -> Self {
        match error {
            mcap::McapError::Io(source) => Self::Io {
                path,
                action,
                cause: source,
            },
            cause => Self::Mcap {
                path,
                action,
                cause,
            },
        }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::Mcap { path, .. }
            | Self::Exists { path }
            | Self::Encode { path, .. } => path,
        }
    }
}

/// A finished episode on disk.
#[derive(Clone, Debug)]
pub struct FinishedEpisode {
    /// The finished `<id>.mcap`.
    pub path: PathBuf,
    /// The `outcome` record written.
    pub outcome: Outcome,
    /// Size of the file.
    pub file_bytes: u64,
    /// Encoded message bytes before compression.
    pub payload_bytes: u64,
    /// Messages written (all topics).
    pub messages: u64,
}

/// Writes one episode file on the calling thread.
pub struct EpisodeWriter {
    part_path: PathBuf,
    final_path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    /// A second handle on the part file, for `fsync`.
    sync_handle: File,
    channels: HashMap<String, u16>,
    start_time_ns: u64,
    totals: StepTotals,
    /// Who drove each step so far, for the labels derived at the end.
    drivers: Vec<StepDriver>,
    protocol: String,
    label_rule: LabelRule,
    payload_bytes: u64,
    messages: u64,
    buffer: Vec<u8>,
    /// How RGB images are stored, and the H.264 settings at this episode's rate.
    video: Option<H264Settings>,
    /// One encoder per camera (H.264 only), made at its first frame.
    encoders: HashMap<String, H264Encoder>,
    control_hz: u32,
}

impl EpisodeWriter {
    /// Creates `<dir>/<episode_id>.mcap.part` and writes the `episode` record, the URDF
    /// attachment and `/robot_description`. Refuses to replace an existing episode.
    pub fn create(
        dir: &Path,
        info: &EpisodeInfo,
        robot: Option<&RobotFile>,
        config: &WriteConfig,
    ) -> Result<Self, WriteError> {
        let final_path = dir.join(format!("{}.{EPISODE_EXTENSION}", info.episode_id));
        let part_path = dir.join(format!("{}.{PART_EXTENSION}", info.episode_id));
        if final_path.exists() {
            return Err(WriteError::Exists { path: final_path });
        }
        let io_err = |action| {
            let path = part_path.clone();
            move |source| WriteError::Io {
                path,
                action,
                cause: source,
            }
        };
        fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "creating the dataset folder",
            cause: source,
        })?;
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&part_path)
            .map_err(|e| {
                if e.kind() == io::ErrorKind::AlreadyExists {
                    WriteError::Exists {
                        path: part_path.clone(),
                    }
                } else {
                    io_err("creating the file")(e)
                }
            })?;
        // Held until the file is finished: recovery leaves a part alone while it is locked.
        if !try_lock(&file, &part_path)? {
            return Err(WriteError::Exists { path: part_path });
        }
        // A part that cannot even take its first records (a full disk) could never become an
        // episode: it is removed rather than left for every later recovery to trip on.
        Self::start(file, part_path.clone(), final_path, info, robot, config).inspect_err(|_| {
            let _ = fs::remove_file(&part_path);
        })
    }

    /// Writes the opening records of a newly created, locked part file.
    fn start(
        file: File,
        part_path: PathBuf,
        final_path: PathBuf,
        info: &EpisodeInfo,
        robot: Option<&RobotFile>,
        config: &WriteConfig,
    ) -> Result<Self, WriteError> {
        let io_err = |action| {
            let path = part_path.clone();
            move |cause| WriteError::Io {
                path,
                action,
                cause,
            }
        };
        sync_parent(&part_path)?;
        let sync_handle = file.try_clone().map_err(io_err("opening a sync handle"))?;
        let mcap = mcap_options(config)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| WriteError::from_mcap(part_path.clone(), "writing the header", e))?;
        let mut writer = Self {
            part_path,
            final_path,
            mcap,
            sync_handle,
            channels: HashMap::new(),
            start_time_ns: info.start_time_ns,
            totals: StepTotals::default(),
            drivers: Vec::new(),
            protocol: info.protocol.clone(),
            label_rule: config.labels,
            payload_bytes: 0,
            messages: 0,
            buffer: Vec::new(),
            video: match config.video {
                VideoCodec::Raw => None,
                VideoCodec::H264 {
                    qp,
                    keyframe_interval,
                } => Some(H264Settings {
                    qp,
                    keyframe_interval: keyframe_interval
                        .unwrap_or(H264Settings::at(info.control_hz).keyframe_interval),
                }),
            },
            encoders: HashMap::new(),
            control_hz: info.control_hz,
        };
        writer.write_metadata(record::EPISODE, info.to_metadata())?;
        if let Some(robot) = robot {
            writer
                .mcap
                .attach(&mcap::Attachment {
                    log_time: info.start_time_ns,
                    create_time: info.start_time_ns,
                    name: robot.name.clone(),
                    media_type: URDF_MEDIA_TYPE.into(),
                    data: robot.text.as_bytes().into(),
                })
                .map_err(writer.mcap_err("writing the URDF attachment"))?;
            if let Some(profile) = &robot.profile {
                writer
                    .mcap
                    .attach(&mcap::Attachment {
                        log_time: info.start_time_ns,
                        create_time: info.start_time_ns,
                        name: profile_attachment_name(&robot.name),
                        media_type: PROFILE_MEDIA_TYPE.into(),
                        data: profile.as_bytes().into(),
                    })
                    .map_err(writer.mcap_err("writing the robot profile attachment"))?;
            }
            let description = RobotDescriptionMessage {
                data: robot.text.clone(),
            };
            writer.write_json(topic::ROBOT_DESCRIPTION, 0, 0.0, &description)?;
        }
        writer.sync()?;
        Ok(writer)
    }

    /// Where the episode is being written.
    pub fn part_path(&self) -> &Path {
        &self.part_path
    }

    /// Totals of the steps written so far.
    pub fn totals(&self) -> &StepTotals {
        &self.totals
    }

    /// Writes one message (taken by value: images are stamped in place, not copied).
    pub fn write(&mut self, message: EpisodeMessage) -> Result<(), WriteError> {
        match message {
            EpisodeMessage::Step(frame) => self.write_step(*frame),
            EpisodeMessage::Image(frame) => {
                let CameraFrame {
                    camera,
                    kind,
                    step,
                    t,
                    mut image,
                } = *frame;
                if let Some(settings) = self.video {
                    match kind {
                        ImageKind::Color => {
                            return self.write_video(&camera, step, t, &image, settings);
                        }
                        ImageKind::Depth if image.encoding == "32FC1" => {
                            image = depth_in_millimetres(&image).map_err(|message| {
                                WriteError::Encode {
                                    path: self.part_path.clone(),
                                    topic: topic::camera_depth(&camera),
                                    message,
                                }
                            })?;
                        }
                        ImageKind::Depth => {}
                    }
                }
                let topic = match kind {
                    ImageKind::Color => topic::camera_image(&camera),
                    ImageKind::Depth => topic::camera_depth(&camera),
                };
                image.timestamp = Some(self.timestamp(t));
                self.write_protobuf(&topic, step, t, &image)
            }
            EpisodeMessage::Video(frame) => {
                let VideoFrame {
                    camera,
                    step,
                    t,
                    mut video,
                } = *frame;
                video.timestamp = Some(self.timestamp(t));
                self.write_protobuf(&topic::camera_video(&camera), step, t, &video)
            }
            EpisodeMessage::Calibration(frame) => {
                let mut calibration = frame.calibration;
                calibration.timestamp = Some(self.timestamp(frame.t));
                let topic = topic::camera_calibration(&frame.camera);
                self.write_protobuf(&topic, frame.step, frame.t, &calibration)
            }
            EpisodeMessage::Event(event) => {
                self.write_json(topic::EVENTS, event.step, event.t, &event)
            }
            EpisodeMessage::Monitor(sample) => {
                self.write_json(topic::MONITOR, sample.step, sample.t, &sample)
            }
        }
    }

    /// Encodes an RGB image as the next frame of its camera's H.264 stream (a camera whose
    /// size changes starts a new stream, at a keyframe).
    fn write_video(
        &mut self,
        camera: &str,
        step: u32,
        t: f64,
        image: &RawImage,
        settings: H264Settings,
    ) -> Result<(), WriteError> {
        let topic = topic::camera_video(camera);
        let refuse = |message: String| WriteError::Encode {
            path: self.part_path.clone(),
            topic: topic.clone(),
            message,
        };
        let rgb = packed_rgb(image).map_err(&refuse)?;
        let size = (image.width as usize, image.height as usize);
        if self.encoders.get(camera).is_none_or(|e| e.size() != size) {
            let encoder =
                H264Encoder::new(size.0, size.1, self.control_hz, settings).map_err(&refuse)?;
            self.encoders.insert(camera.to_string(), encoder);
        }
        let frame = match self.encoders.get_mut(camera) {
            Some(encoder) => encoder.encode(&rgb).map_err(&refuse)?,
            None => return Err(refuse("no encoder".to_string())),
        };
        let video = CompressedVideo {
            timestamp: Some(self.timestamp(t)),
            frame_id: camera.to_string(),
            data: frame.annex_b.into(),
            format: "h264".to_string(),
        };
        self.write_protobuf(&topic, step, t, &video)
    }

    fn write_step(&mut self, frame: StepFrame) -> Result<(), WriteError> {
        let StepFrame {
            step: record,
            mut joints,
            mut transforms,
            ee_pose: mut pose,
        } = frame;
        let (step, t) = (record.step, record.t);
        self.write_json(topic::STEP, step, t, &record)?;
        self.totals.add(&record);
        self.drivers.push(StepDriver::of(&record));
        let stamp = self.timestamp(t);
        joints.timestamp = Some(stamp);
        self.write_protobuf(topic::JOINT_STATES, step, t, &joints)?;
        for tf in &mut transforms.transforms {
            tf.timestamp = Some(stamp);
        }
        self.write_protobuf(topic::TF, step, t, &transforms)?;
        pose.timestamp = Some(stamp);
        self.write_protobuf(topic::EE_POSE, step, t, &pose)
    }

    /// Ends the open chunk, hands everything to the kernel and `fsync`s it.
    pub fn sync(&mut self) -> Result<(), WriteError> {
        self.mcap.flush().map_err(self.mcap_err("flushing"))?;
        self.sync_handle
            .sync_data()
            .map_err(|source| WriteError::Io {
                path: self.part_path.clone(),
                action: "syncing to disk",
                cause: source,
            })
    }

    /// Writes the derived `/episode/labels`, the `labels` and `outcome` records (with the
    /// protocol's `checks`) and the summary, syncs, and renames the file to `<id>.mcap`.
    pub fn finish(
        mut self,
        label: &Label,
        checks: &BTreeMap<String, String>,
    ) -> Result<FinishedEpisode, WriteError> {
        let outcome = label.outcome(&self.totals, 1, checks);
        let drivers = std::mem::take(&mut self.drivers);
        let classes = labels::derive(&self.protocol, &drivers, outcome.success, self.label_rule);
        for entry in labels::step_labels(&drivers, &classes) {
            self.write_json(topic::LABELS, entry.step, entry.t, &entry)?;
        }
        self.write_metadata(record::LABELS, self.label_rule.to_metadata(&classes, 1))?;
        self.write_metadata(record::OUTCOME, outcome.to_metadata())?;
        self.mcap
            .finish()
            .map_err(self.mcap_err("writing the summary"))?;
        let io_err = |path: &Path, action| {
            let path = path.to_path_buf();
            move |source| WriteError::Io {
                path,
                action,
                cause: source,
            }
        };
        let Self {
            mcap,
            sync_handle,
            part_path,
            final_path,
            payload_bytes,
            messages,
            ..
        } = self;
        mcap.into_inner()
            .into_inner()
            .map_err(|e| io_err(&part_path, "writing")(e.into_error()))?;
        sync_handle
            .sync_all()
            .map_err(io_err(&part_path, "syncing to disk"))?;
        let file_bytes = sync_handle
            .metadata()
            .map_err(io_err(&part_path, "reading the size"))?
            .len();
        publish(&part_path, &final_path)?;
        Ok(FinishedEpisode {
            path: final_path,
            outcome,
            file_bytes,
            payload_bytes,
            messages,
        })
    }

    /// Stops writing after an error: what reached the file stays for recovery.
    pub fn abandon(self) {
        let file = self.mcap.into_inner();
        drop(file);
        let _ = self.sync_handle.sync_data();
    }

    /// Finishes the episode labelled as discarded (an abort, reason [`DISCARDED`]) and moves
    /// it to the dataset's trash: the operator discarded it; it is never deleted, the trash
    /// holds finished episodes only, and restoring one gives a file every reader opens.
    /// Returns where it went. If it cannot be finished (a full disk), the part file goes to
    /// the trash as it is, for `tandem episode recover` to read back.
    pub fn discard(self) -> Result<PathBuf, WriteError> {
        let part = self.part_path.clone();
        let label = Label {
            success: false,
            termination: Termination::Abort,
            failure_reason: DISCARDED.into(),
            labeler: "operator".into(),
        };
        match self.finish(&label, &BTreeMap::new()) {
            Ok(finished) => super::trash::discard(&finished.path),
            Err(_) => super::trash::discard(&part),
        }
    }

    fn timestamp(&self, t: f64) -> foxglove::messages::Timestamp {
        let ns = self.log_time(t);
        foxglove::messages::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
    }

    fn log_time(&self, t: f64) -> u64 {
        self.start_time_ns.saturating_add(sim_time_ns(t))
    }

    fn mcap_err(&self, action: &'static str) -> impl FnOnce(mcap::McapError) -> WriteError + use<> {
        let path = self.part_path.clone();
        move |source| WriteError::from_mcap(path, action, source)
    }

    fn write_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata,
            })
            .map_err(self.mcap_err("writing a metadata record"))
    }

    fn channel(
        &mut self,
        topic: &str,
        schema: (&str, &str, &[u8]),
        encoding: &str,
    ) -> Result<u16, WriteError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let (name, schema_encoding, data) = schema;
        let schema_id = self
            .mcap
            .add_schema(name, schema_encoding, data)
            .map_err(self.mcap_err("writing a schema"))?;
        let id = self
            .mcap
            .add_channel(schema_id, topic, encoding, &BTreeMap::new())
            .map_err(self.mcap_err("writing a channel"))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_json<T: Serialize + schemars::JsonSchema>(
        &mut self,
        topic: &str,
        sequence: u32,
        t: f64,
        value: &T,
    ) -> Result<(), WriteError> {
        if !self.channels.contains_key(topic) {
            let name = json_schema_name::<T>();
            let schema = json_schema::<T>();
            self.channel(topic, (&name, "jsonschema", &schema), "json")?;
        }
        self.write_encoded(topic, sequence, t, |buffer| {
            serde_json::to_writer(buffer, value).map_err(|e| e.to_string())
        })
    }

    fn write_protobuf<T: Encode>(
        &mut self,
        topic: &str,
        sequence: u32,
        t: f64,
        value: &T,
    ) -> Result<(), WriteError> {
        if !self.channels.contains_key(topic) {
            let Some(schema) = T::get_schema() else {
                return Err(WriteError::Encode {
                    path: self.part_path.clone(),
                    topic: topic.to_string(),
                    message: "the message type has no schema".into(),
                });
            };
            let encoding = T::get_message_encoding();
            self.channel(
                topic,
                (&schema.name, &schema.encoding, &schema.data),
                &encoding,
            )?;
        }
        self.write_encoded(topic, sequence, t, |buffer| {
            if let Some(len) = value.encoded_len() {
                buffer.reserve(len);
            }
            value.encode(buffer).map_err(|e| e.to_string())
        })
    }

    /// Encodes a message into the reusable buffer and writes it.
    fn write_encoded(
        &mut self,
        topic: &str,
        sequence: u32,
        t: f64,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), String>,
    ) -> Result<(), WriteError> {
        let mut buffer = std::mem::take(&mut self.buffer);
        buffer.clear();
        let encoded = encode(&mut buffer).map_err(|message| WriteError::Encode {
            path: self.part_path.clone(),
            topic: topic.to_string(),
            message,
        });
        let result = encoded.and_then(|()| self.write_raw(topic, sequence, t, &buffer));
        self.buffer = buffer;
        result
    }

    fn write_raw(
        &mut self,
        topic: &str,
        sequence: u32,
        t: f64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let channel_id = self.channels[topic];
        let time = self.log_time(t);
        self.mcap
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time: time,
                    publish_time: time,
                },
                data,
            )
            .map_err(self.mcap_err("writing a message"))?;
        self.payload_bytes += data.len() as u64;
        self.messages += 1;
        Ok(())
    }
}

/// MCAP writer options of every episode file Tandem writes.
/// A `32FC1` depth image in metres as `16UC1` millimetres (rounded; 0, no hit, stays 0, and
/// anything past 65.535 m or not finite is 0 too): what the compact storage records, a
/// thirtieth of the raw floats' size under lz4 at most 0.5 mm from them.
pub fn depth_in_millimetres(image: &RawImage) -> Result<RawImage, String> {
    let mut data = Vec::with_capacity(image.width as usize * image.height as usize * 2);
    for row in pixel_rows(image, 4)? {
        for px in row.chunks_exact(4) {
            let metres = f32::from_le_bytes([px[0], px[1], px[2], px[3]]);
            let mm = (metres * 1000.0).round();
            let mm = if mm.is_finite() && (0.0..=65535.0).contains(&mm) {
                mm as u16
            } else {
                0
            };
            data.extend_from_slice(&mm.to_le_bytes());
        }
    }
    Ok(RawImage {
        timestamp: image.timestamp,
        frame_id: image.frame_id.clone(),
        width: image.width,
        height: image.height,
        encoding: "16UC1".to_string(),
        step: image.width * 2,
        data: data.into(),
    })
}

/// An `rgb8` image's pixels without row padding (what an encoder takes).
pub fn packed_rgb(image: &RawImage) -> Result<Vec<u8>, String> {
    if image.encoding != "rgb8" {
        return Err(format!("encoding `{}`, not rgb8", image.encoding));
    }
    let mut rgb = Vec::with_capacity(image.width as usize * image.height as usize * 3);
    for row in pixel_rows(image, 3)? {
        rgb.extend_from_slice(row);
    }
    Ok(rgb)
}

/// The rows of `image`'s pixels of `bytes_per_pixel`, without the padding after them, or why
/// its data cannot hold them.
fn pixel_rows(
    image: &RawImage,
    bytes_per_pixel: usize,
) -> Result<impl Iterator<Item = &[u8]>, String> {
    let (w, h, step) = (
        image.width as usize,
        image.height as usize,
        image.step as usize,
    );
    if step < w * bytes_per_pixel || image.data.len() < step * h {
        return Err(format!(
            "{} bytes cannot hold {w}×{h} {} rows of {step} bytes",
            image.data.len(),
            image.encoding
        ));
    }
    Ok(image
        .data
        .chunks(step.max(1))
        .take(h)
        .map(move |row| &row[..w * bytes_per_pixel]))
}

pub(crate) fn mcap_options(config: &WriteConfig) -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(config.compression.mcap())
        .compression_level(1)
        .chunk_size(Some(config.chunk_size))
        // Whole chunks are built in memory and written at once: a crash leaves either a
        // complete chunk or a cut-off tail that recovery drops.
        .disable_seeking(true)
        .profile("")
        .library(concat!("tandem/", env!("CARGO_PKG_VERSION")))
}

/// Simulation time in whole nanoseconds (negative or non-finite times count as 0).
pub fn sim_time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

/// Schema name of a JSON message type: `tandem.<Type>`.
pub(crate) fn json_schema_name<T: schemars::JsonSchema>() -> String {
    format!("tandem.{}", T::schema_name())
}

/// Moves a synced file to its final name without ever replacing one (a hard link fails if
/// the name is taken, atomically), then syncs the folder so the new name survives a power
/// cut. A crash between the link and the unlink leaves two names for one whole file, which
/// recovery recognises.
pub(crate) fn publish(from: &Path, to: &Path) -> Result<(), WriteError> {
    fs::hard_link(from, to).map_err(|source| {
        if source.kind() == io::ErrorKind::AlreadyExists {
            WriteError::Exists {
                path: to.to_path_buf(),
            }
        } else {
            WriteError::Io {
                path: to.to_path_buf(),
                action: "linking the finished file into place",
                cause: source,
            }
        }
    })?;
    fs::remove_file(from).map_err(|source| WriteError::Io {
        path: from.to_path_buf(),
        action: "removing the temporary name",
        cause: source,
    })?;
    sync_parent(to)
}

/// Takes the advisory lock that marks a file as being written (by a recorder, a recovery or
/// a relabel); `Ok(false)` when another process or handle holds it.
pub(crate) fn try_lock(file: &File, path: &Path) -> Result<bool, WriteError> {
    match file.try_lock() {
        Ok(()) => Ok(true),
        Err(fs::TryLockError::WouldBlock) => Ok(false),
        Err(fs::TryLockError::Error(source)) => Err(WriteError::Io {
            path: path.to_path_buf(),
            action: "locking",
            cause: source,
        }),
    }
}

/// `fsync`s the folder holding `path`.
pub(crate) fn sync_parent(path: &Path) -> Result<(), WriteError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            action: "syncing the folder",
            cause: source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_goes_to_millimetres_with_no_hit_and_nonsense_at_zero() {
        let metres = [
            0.0f32,
            1.25,
            0.0004,
            2.0006,
            f32::NAN,
            70.0,
            -1.0,
            f32::INFINITY,
        ];
        // Two rows of four, each row padded by four bytes.
        let mut data = Vec::new();
        for row in metres.chunks(4) {
            for m in row {
                data.extend_from_slice(&m.to_le_bytes());
            }
            data.extend_from_slice(&[9, 9, 9, 9]);
        }
        let image = RawImage {
            timestamp: None,
            frame_id: "wrist".into(),
            width: 4,
            height: 2,
            encoding: "32FC1".into(),
            step: 20,
            data: data.into(),
        };
        let mm = depth_in_millimetres(&image).unwrap();
        assert_eq!(
            (mm.encoding.as_str(), mm.step, mm.width, mm.height),
            ("16UC1", 8, 4, 2)
        );
        let values: Vec<u16> = mm
            .data
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(values, vec![0, 1250, 0, 2001, 0, 0, 0, 0]);
        let short = RawImage {
            data: vec![0; 10].into(),
            ..image
        };
        assert!(
            depth_in_millimetres(&short)
                .unwrap_err()
                .contains("cannot hold")
        );
    }
}
