//! Reading finished episode files through their summary and indexes: metadata and labels
//! without touching the data, steps in order, and the image nearest a time by seeking to the
//! one chunk that holds it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use foxglove::messages::{CompressedVideo, RawImage};
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, SummaryReadEvent, SummaryReader,
    SummaryReaderOptions, indexed_reader::ReadOrder,
};
use prost::Message as _;
use serde::de::DeserializeOwned;

use super::h264::{H264Decoder, is_keyframe};
use super::labels::LabelRule;
use super::schema::{
    EpisodeInfo, Event, MetadataError, MonitorSample, Outcome, ReplayCheck, Step, StepLabel,
    record, topic,
};
use super::writer::{ImageKind, RobotFile, sim_time_ns};

/// Largest record the reader will load (a corrupt length must not exhaust memory).
pub(crate) const RECORD_LIMIT: usize = 256 << 20;

/// What is wrong with an episode file. The messages hold their causes, so no cause is also
/// chained as a source: printed with its chain, each cause appears once.
#[derive(Debug, thiserror::Error)]
pub enum ReadProblem {
    /// An I/O error while reading the file.
    #[error("{0}")]
    Io(io::Error),
    /// The file is not valid MCAP.
    #[error("not a valid MCAP file: {0}")]
    Mcap(mcap::McapError),
    /// Not a regular file (a FIFO, a folder, a device): never opened, as reading it could
    /// block forever.
    #[error("not a regular file ({0}); only episode files are read")]
    NotAFile(&'static str),
    /// No summary section: an unfinished recording (`tandem episode recover` repairs it).
    #[error(
        "no summary section (the recording was not finished; `tandem episode recover` repairs it)"
    )]
    NoSummary,
    /// The named metadata record (`episode` or `outcome`) is missing.
    #[error("no `{0}` metadata record")]
    MissingRecord(&'static str),
    /// A metadata record does not say what the contract requires.
    #[error("{0}")]
    Metadata(MetadataError),
    /// An index points outside the file, or at a record larger than the reader loads.
    #[error("the index points outside the file")]
    BadIndex,
    /// A message (or the URDF attachment) does not decode.
    #[error("message {sequence} on {topic} does not decode: {message}")]
    Message {
        /// Topic of the message (`attachment <name>` for the URDF).
        topic: String,
        /// MCAP `sequence` of the message (0 for the attachment).
        sequence: u32,
        /// Why it does not decode.
        message: String,
    },
}

/// An episode file that cannot be read, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct ReadError {
    /// The episode file.
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: ReadProblem,
}

impl From<io::Error> for ReadProblem {
    fn from(error: io::Error) -> Self {
        Self::Io(error)
    }
}

impl From<mcap::McapError> for ReadProblem {
    fn from(error: mcap::McapError) -> Self {
        Self::Mcap(error)
    }
}

impl From<MetadataError> for ReadProblem {
    fn from(error: MetadataError) -> Self {
        Self::Metadata(error)
    }
}

/// Opens `path` for reading if it is a regular file (a FIFO would block the open forever).
fn open_regular(path: &Path) -> Result<File, ReadError> {
    let err = |problem: ReadProblem| ReadError {
        path: path.to_path_buf(),
        problem,
    };
    if let Some(kind) = not_a_file(path).map_err(|e| err(e.into()))? {
        return Err(err(ReadProblem::NotAFile(kind)));
    }
    File::open(path).map_err(|e| err(e.into()))
}

/// What kind of file system object `path` is when it is not a regular file (`None` for a
/// regular file, or a link to one). Episodes are read only from regular files.
pub fn not_a_file(path: &Path) -> Result<Option<&'static str>, io::Error> {
    let kind = std::fs::metadata(path)?.file_type();
    if kind.is_file() {
        return Ok(None);
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if kind.is_fifo() {
            return Ok(Some("a FIFO"));
        }
        if kind.is_socket() {
            return Ok(Some("a socket"));
        }
        if kind.is_block_device() || kind.is_char_device() {
            return Ok(Some("a device"));
        }
    }
    Ok(Some(if kind.is_dir() {
        "a folder"
    } else {
        "not a file"
    }))
}

/// Messages on one topic.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name (e.g. `tandem.Step`, `foxglove.RawImage`; empty without a schema).
    pub schema: String,
    /// Message encoding (`json` or `protobuf`).
    pub encoding: String,
    /// Messages on the topic, from the summary's statistics.
    pub messages: u64,
}

/// One message as stored.
#[derive(Clone, Debug)]
struct RawMessage {
    sequence: u32,
    log_time: u64,
    data: Vec<u8>,
}

/// The messages of some topics of one episode, read in one pass ([`EpisodeFile::read_topics`])
/// and decoded topic by topic.
#[derive(Clone, Debug)]
pub struct TopicMessages {
    path: PathBuf,
    messages: BTreeMap<String, Vec<RawMessage>>,
}

impl TopicMessages {
    /// The messages of a JSON topic, decoded, in log-time order (none if it was not read or
    /// has none).
    pub fn json<T: DeserializeOwned>(&self, topic: &str) -> Result<Vec<T>, ReadError> {
        self.decode(topic, |data| {
            serde_json::from_slice(data).map_err(|e| e.to_string())
        })
        .map(|v| v.into_iter().map(|(_, value)| value).collect())
    }

    /// The messages of a protobuf topic, decoded, with their log times, in log-time order.
    pub fn protobuf<T: prost::Message + Default>(
        &self,
        topic: &str,
    ) -> Result<Vec<(u64, T)>, ReadError> {
        self.decode(topic, |data| T::decode(data).map_err(|e| e.to_string()))
    }

    fn decode<T>(
        &self,
        topic: &str,
        decode: impl Fn(&[u8]) -> Result<T, String>,
    ) -> Result<Vec<(u64, T)>, ReadError> {
        let Some(messages) = self.messages.get(topic) else {
            return Ok(Vec::new());
        };
        messages
            .iter()
            .map(|m| {
                let value = decode(&m.data).map_err(|message| ReadError {
                    path: self.path.clone(),
                    problem: ReadProblem::Message {
                        topic: topic.to_string(),
                        sequence: m.sequence,
                        message,
                    },
                })?;
                Ok((m.log_time, value))
            })
            .collect()
    }
}

/// An image read back from an episode.
#[derive(Clone, Debug)]
pub struct StoredImage {
    /// Simulation time (s).
    pub t: f64,
    /// The control step it belongs to.
    pub step: u32,
    /// The image as recorded.
    pub image: RawImage,
}

/// One frame of a camera's H.264 stream, as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredVideoFrame {
    /// The control step it belongs to.
    pub step: u32,
    /// The access unit, Annex B.
    pub annex_b: Vec<u8>,
}

/// An opened episode: its summary, metadata and labels (the data is read on demand).
#[derive(Clone, Debug)]
pub struct EpisodeFile {
    path: PathBuf,
    /// The file as opened: reads go to it, not to whatever is at `path` later (a relabel or
    /// a determinism check replaces the file, and the summary read here would not fit the
    /// new one).
    file: Arc<Mutex<File>>,
    /// Size of the file (bytes).
    pub size: u64,
    summary: mcap::Summary,
    /// The `episode` record.
    pub info: EpisodeInfo,
    /// The current label.
    pub outcome: Outcome,
    /// Earlier labels, oldest first.
    pub revisions: Vec<Outcome>,
    /// The rule `/episode/labels` was derived with and its revision (`None` in files
    /// written before labels were derived).
    pub labels_rule: Option<(LabelRule, u32)>,
    /// The last determinism check written into the file (`None`: never checked).
    pub replay_check: Option<ReplayCheck>,
}

impl EpisodeFile {
    /// Reads the summary and the metadata records only.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let err = |problem: ReadProblem| ReadError {
            path: path.to_path_buf(),
            problem,
        };
        let mut file = open_regular(path)?;
        let size = file.metadata().map_err(|e| err(e.into()))?.len();
        let summary = read_summary(&mut file, size)
            .map_err(err)?
            .ok_or_else(|| err(ReadProblem::NoSummary))?;
        let mut info = None;
        let mut outcome = None;
        let mut revisions = Vec::new();
        let mut labels_rule = None;
        let mut replay_check = None;
        for index in &summary.metadata_indexes {
            let wanted = [
                record::EPISODE,
                record::OUTCOME,
                record::LABEL_REVISION,
                record::LABELS,
                record::REPLAY_CHECK,
            ];
            if !wanted.contains(&index.name.as_str()) {
                continue;
            }
            let metadata = read_metadata(&mut file, size, index).map_err(err)?;
            match index.name.as_str() {
                record::EPISODE => {
                    info = Some(EpisodeInfo::from_metadata(&metadata).map_err(|e| err(e.into()))?)
                }
                record::OUTCOME => {
                    outcome = Some(
                        Outcome::from_metadata(record::OUTCOME, &metadata)
                            .map_err(|e| err(e.into()))?,
                    )
                }
                record::LABELS => {
                    labels_rule =
                        Some(LabelRule::from_metadata(&metadata).map_err(|e| err(e.into()))?)
                }
                record::REPLAY_CHECK => {
                    replay_check =
                        Some(ReplayCheck::from_metadata(&metadata).map_err(|e| err(e.into()))?)
                }
                _ => revisions.push(
                    Outcome::from_metadata(record::LABEL_REVISION, &metadata)
                        .map_err(|e| err(e.into()))?,
                ),
            }
        }
        revisions.sort_by_key(|r| r.revision);
        Ok(Self {
            path: path.to_path_buf(),
            file: Arc::new(Mutex::new(file)),
            size,
            summary,
            info: info.ok_or_else(|| err(ReadProblem::MissingRecord(record::EPISODE)))?,
            outcome: outcome.ok_or_else(|| err(ReadProblem::MissingRecord(record::OUTCOME)))?,
            revisions,
            labels_rule,
            replay_check,
        })
    }

    /// Reads the whole file record by record, checking every chunk's CRC and the data
    /// section's: the listing's summaries alone do not notice a corrupted chunk.
    pub fn verify(path: &Path) -> Result<(), ReadError> {
        let mut file = open_regular(path)?;
        for_each_record_checked(&mut file, |_, _| Ok(())).map_err(|problem| ReadError {
            path: path.to_path_buf(),
            problem,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The MCAP summary (channels, schemas, statistics, indexes).
    pub fn summary(&self) -> &mcap::Summary {
        &self.summary
    }

    /// Every topic with its schema and message count, sorted by topic.
    pub fn topics(&self) -> Vec<TopicInfo> {
        let counts = self
            .summary
            .stats
            .as_ref()
            .map(|s| s.channel_message_counts.clone())
            .unwrap_or_default();
        let mut topics: Vec<TopicInfo> = self
            .summary
            .channels
            .values()
            .map(|c| TopicInfo {
                topic: c.topic.clone(),
                schema: c
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                encoding: c.message_encoding.clone(),
                messages: counts.get(&c.id).copied().unwrap_or(0),
            })
            .collect();
        topics.sort_by(|a, b| a.topic.cmp(&b.topic));
        topics
    }

    /// First and last message log time (ns since the Unix epoch).
    pub fn time_range(&self) -> Option<(u64, u64)> {
        self.summary
            .stats
            .as_ref()
            .filter(|s| s.message_count > 0)
            .map(|s| (s.message_start_time, s.message_end_time))
    }

    /// Messages on a topic, from the summary.
    pub fn message_count(&self, topic: &str) -> u64 {
        let Some(stats) = &self.summary.stats else {
            return 0;
        };
        self.summary
            .channels
            .values()
            .filter(|c| c.topic == topic)
            .filter_map(|c| stats.channel_message_counts.get(&c.id))
            .sum()
    }

    /// The URDF attachment, with the robot profile attachment if there is one.
    pub fn robot_file(&self) -> Result<Option<RobotFile>, ReadError> {
        let Some((name, text)) = self.text_attachment(super::schema::URDF_MEDIA_TYPE)? else {
            return Ok(None);
        };
        let profile = self
            .text_attachment(super::schema::PROFILE_MEDIA_TYPE)?
            .map(|(_, text)| text);
        Ok(Some(RobotFile {
            name,
            text,
            profile,
        }))
    }

    /// The first attachment of `media_type`: its name and text.
    fn text_attachment(&self, media_type: &str) -> Result<Option<(String, String)>, ReadError> {
        let Some(index) = self
            .summary
            .attachment_indexes
            .iter()
            .find(|a| a.media_type == media_type)
        else {
            return Ok(None);
        };
        let mut file = self.handle()?;
        let bytes = read_range(&mut file, self.size, index.offset, index.length)
            .map_err(|p| self.err(p))?;
        let local = mcap::records::AttachmentIndex {
            offset: 0,
            ..index.clone()
        };
        let attachment = mcap::read::attachment(&bytes, &local).map_err(|e| self.err(e.into()))?;
        let text = String::from_utf8(attachment.data.into_owned()).map_err(|_| {
            self.err(ReadProblem::Message {
                topic: format!("attachment {}", attachment.name),
                sequence: 0,
                message: "the attachment is not UTF-8".into(),
            })
        })?;
        Ok(Some((attachment.name, text)))
    }

    /// Every step, in order.
    pub fn steps(&self) -> Result<Vec<Step>, ReadError> {
        self.json_messages(topic::STEP)
    }

    /// Every event, in order.
    pub fn events(&self) -> Result<Vec<Event>, ReadError> {
        self.json_messages(topic::EVENTS)
    }

    /// The derived class of every step, in order (empty in files written before labels).
    pub fn labels(&self) -> Result<Vec<StepLabel>, ReadError> {
        self.json_messages(topic::LABELS)
    }

    /// Every monitor sample, in order.
    pub fn monitor(&self) -> Result<Vec<MonitorSample>, ReadError> {
        self.json_messages(topic::MONITOR)
    }

    /// Every message of a JSON topic, decoded, in log-time order.
    pub fn json_messages<T: DeserializeOwned>(&self, topic: &str) -> Result<Vec<T>, ReadError> {
        self.read_topics(&[topic])?.json(topic)
    }

    /// Every message of a protobuf topic, decoded, with its log time, in log-time order.
    pub fn protobuf_messages<T: prost::Message + Default>(
        &self,
        topic: &str,
    ) -> Result<Vec<(u64, T)>, ReadError> {
        self.read_topics(&[topic])?.protobuf(topic)
    }

    /// Every message of `topics`, undecoded, in log-time order, read in one pass over the
    /// whole file that checks every chunk's CRC and the data section's (as
    /// [`Self::verify`]): what trains a monitor, evaluates one or is replayed never comes
    /// from a damaged chunk, even an uncompressed one whose bytes still decode. The state
    /// topics share chunks with the images, so a pass decompresses every chunk anyway: read
    /// together, a replay's topics cost one pass instead of one each.
    pub fn read_topics(&self, topics: &[&str]) -> Result<TopicMessages, ReadError> {
        let wanted: BTreeMap<u16, &str> = self
            .summary
            .channels
            .iter()
            .filter(|(_, c)| topics.contains(&c.topic.as_str()))
            .map(|(id, c)| (*id, c.topic.as_str()))
            .collect();
        let mut messages: BTreeMap<String, Vec<RawMessage>> = BTreeMap::new();
        if !wanted.is_empty() {
            let mut file = self.handle()?;
            file.seek(SeekFrom::Start(0))
                .map_err(|e| self.err(e.into()))?;
            for_each_record_checked(&mut file, |opcode, data| {
                if opcode != mcap::records::op::MESSAGE {
                    return Ok(());
                }
                let mcap::records::Record::Message { header, data } =
                    mcap::parse_record(opcode, data)?
                else {
                    return Ok(());
                };
                if let Some(topic) = wanted.get(&header.channel_id) {
                    messages
                        .entry(topic.to_string())
                        .or_default()
                        .push(RawMessage {
                            sequence: header.sequence,
                            log_time: header.log_time,
                            data: data.into_owned(),
                        });
                }
                Ok(())
            })
            .map_err(|p| self.err(p))?;
        }
        for list in messages.values_mut() {
            // Stable: messages of one time keep the order they were written in.
            list.sort_by_key(|m| m.log_time);
        }
        Ok(TopicMessages {
            path: self.path.clone(),
            messages,
        })
    }

    /// The image of `camera` closest in time to `t` (s of simulation time), found through the
    /// chunk index: only the chunks around `t` are read. An H.264 stream is decoded from the
    /// keyframe before that image (at most a keyframe interval of frames).
    pub fn image_near(
        &self,
        camera: &str,
        kind: ImageKind,
        t: f64,
    ) -> Result<Option<StoredImage>, ReadError> {
        let topic = self.image_topic(camera, kind);
        let target = self.info.start_time_ns.saturating_add(sim_time_ns(t));
        let after = self.first_message(IndexedReaderOptions::new().starting_at(target), &topic)?;
        let before = self.first_message(
            IndexedReaderOptions::new()
                .ending_before(target)
                .with_order(ReadOrder::ReverseLogTime),
            &topic,
        )?;
        let nearest = match (before, after) {
            (Some(b), Some(a)) => Some(if target - b.0.log_time <= a.0.log_time - target {
                b
            } else {
                a
            }),
            (b, a) => b.or(a),
        };
        let Some((header, data)) = nearest else {
            return Ok(None);
        };
        if self.is_video(&topic) {
            return self.decode_video_at(&topic, &header);
        }
        let image = RawImage::decode(data.as_slice()).map_err(|e| {
            self.err(ReadProblem::Message {
                topic: topic.clone(),
                sequence: header.sequence,
                message: e.to_string(),
            })
        })?;
        Ok(Some(self.stored(&header, image)))
    }

    /// Calls `f` on every image of `camera`, in log-time order, one decoded at a time (an
    /// H.264 stream through one decoder): an exporter reads a long camera stream without
    /// holding it in memory. `f` returning `Break` stops the read.
    pub fn for_each_image(
        &self,
        camera: &str,
        kind: ImageKind,
        mut f: impl FnMut(StoredImage) -> ControlFlow<()>,
    ) -> Result<(), ReadError> {
        let topic = self.image_topic(camera, kind);
        let video = self.is_video(&topic);
        let mut decoder = None;
        self.visit(IndexedReaderOptions::new(), &[&topic], |header, data| {
            let image = if video {
                let decoder = match decoder.as_mut() {
                    Some(d) => d,
                    None => decoder.insert(H264Decoder::new().map_err(|message| {
                        ReadProblem::Message {
                            topic: topic.clone(),
                            sequence: header.sequence,
                            message,
                        }
                    })?),
                };
                match decode_frame(decoder, &topic, header, data)? {
                    Some(image) => image,
                    None => return Ok(ControlFlow::Continue(())),
                }
            } else {
                RawImage::decode(data).map_err(|e| ReadProblem::Message {
                    topic: topic.clone(),
                    sequence: header.sequence,
                    message: e.to_string(),
                })?
            };
            Ok(f(self.stored(header, image)))
        })
    }

    /// `camera`'s H.264 stream as recorded, frame by frame (`None` if its images are raw):
    /// what an exporter remuxes without decoding.
    pub fn video_frames(&self, camera: &str) -> Result<Option<Vec<StoredVideoFrame>>, ReadError> {
        let topic = topic::camera_video(camera);
        if !self.is_video(&topic) {
            return Ok(None);
        }
        let mut frames = Vec::new();
        self.visit(IndexedReaderOptions::new(), &[&topic], |header, data| {
            let video = CompressedVideo::decode(data).map_err(|e| ReadProblem::Message {
                topic: topic.clone(),
                sequence: header.sequence,
                message: e.to_string(),
            })?;
            if video.format != "h264" {
                return Err(ReadProblem::Message {
                    topic: topic.clone(),
                    sequence: header.sequence,
                    message: format!("video format `{}`, not h264", video.format),
                });
            }
            frames.push(StoredVideoFrame {
                step: header.sequence,
                annex_b: video.data.to_vec(),
            });
            Ok(ControlFlow::Continue(()))
        })?;
        Ok(Some(frames))
    }

    /// How many RGB images of `camera` the file holds (raw or H.264).
    pub fn image_count(&self, camera: &str) -> u64 {
        self.message_count(&self.image_topic(camera, ImageKind::Color))
    }

    /// The topic `camera`'s images of `kind` are on: its H.264 stream where the file has one.
    fn image_topic(&self, camera: &str, kind: ImageKind) -> String {
        match kind {
            ImageKind::Color => {
                let video = topic::camera_video(camera);
                if self.is_video(&video) {
                    video
                } else {
                    topic::camera_image(camera)
                }
            }
            ImageKind::Depth => topic::camera_depth(camera),
        }
    }

    /// Whether `topic` is a channel of this file holding `foxglove.CompressedVideo`.
    fn is_video(&self, topic: &str) -> bool {
        self.summary.channels.values().any(|c| {
            c.topic == topic
                && c.schema
                    .as_ref()
                    .is_some_and(|s| s.name == "foxglove.CompressedVideo")
        })
    }

    /// Decodes the H.264 frame `header` names: reads back to the keyframe before it, then
    /// decodes forward.
    fn decode_video_at(
        &self,
        topic: &str,
        target: &mcap::records::MessageHeader,
    ) -> Result<Option<StoredImage>, ReadError> {
        let mut frames: Vec<(mcap::records::MessageHeader, Vec<u8>)> = Vec::new();
        let options = IndexedReaderOptions::new()
            .ending_before(target.log_time.saturating_add(1))
            .with_order(ReadOrder::ReverseLogTime);
        self.visit(options, &[topic], |header, data| {
            let video = CompressedVideo::decode(data).map_err(|e| ReadProblem::Message {
                topic: topic.to_string(),
                sequence: header.sequence,
                message: e.to_string(),
            })?;
            let key = is_keyframe(&video.data);
            frames.push((*header, data.to_vec()));
            Ok(if key {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            })
        })?;
        frames.reverse();
        let mut decoder = H264Decoder::new().map_err(|message| {
            self.err(ReadProblem::Message {
                topic: topic.to_string(),
                sequence: target.sequence,
                message,
            })
        })?;
        let mut last = None;
        for (header, data) in &frames {
            if let Some(image) =
                decode_frame(&mut decoder, topic, header, data).map_err(|p| self.err(p))?
            {
                last = Some(self.stored(header, image));
            }
        }
        Ok(last)
    }

    fn stored(&self, header: &mcap::records::MessageHeader, image: RawImage) -> StoredImage {
        StoredImage {
            t: header.log_time.saturating_sub(self.info.start_time_ns) as f64 * 1e-9,
            step: header.sequence,
            image,
        }
    }

    fn first_message(
        &self,
        options: IndexedReaderOptions,
        topic: &str,
    ) -> Result<Option<(mcap::records::MessageHeader, Vec<u8>)>, ReadError> {
        let mut found = None;
        self.visit(options, &[topic], |header, data| {
            found = Some((*header, data.to_vec()));
            Ok(ControlFlow::Break(()))
        })?;
        Ok(found)
    }

    /// Runs `f` on the selected messages, reading only the chunks the index says hold them.
    pub(crate) fn visit(
        &self,
        mut options: IndexedReaderOptions,
        topics: &[&str],
        mut f: impl FnMut(&mcap::records::MessageHeader, &[u8]) -> Result<ControlFlow<()>, ReadProblem>,
    ) -> Result<(), ReadError> {
        // The index reader reads every topic when none of the requested ones exists.
        let present: Vec<&str> = topics
            .iter()
            .copied()
            .filter(|t| self.summary.channels.values().any(|c| c.topic == *t))
            .collect();
        if present.is_empty() {
            return Ok(());
        }
        options.record_length_limit = Some(RECORD_LIMIT);
        options = options.include_topics(present);
        let mut file = self.handle()?;
        let mut reader = IndexedReader::new_with_options(&self.summary, options)
            .map_err(|e| self.err(e.into()))?;
        loop {
            let request = match reader.next_event() {
                None => return Ok(()),
                Some(Err(e)) => return Err(self.err(e.into())),
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => (offset, length),
                Some(Ok(IndexedReadEvent::Message { header, data })) => {
                    match f(&header, data).map_err(|p| self.err(p))? {
                        ControlFlow::Continue(()) => continue,
                        ControlFlow::Break(()) => return Ok(()),
                    }
                }
            };
            let (offset, length) = request;
            let buffer =
                read_range(&mut file, self.size, offset, length as u64).map_err(|p| self.err(p))?;
            reader
                .insert_chunk_record_data(offset, &buffer)
                .map_err(|e| self.err(e.into()))?;
        }
    }

    /// The file as opened, for this read.
    fn handle(&self) -> Result<MutexGuard<'_, File>, ReadError> {
        self.file.lock().map_err(|_| {
            self.err(ReadProblem::Io(io::Error::other(
                "a read of this file panicked on another thread",
            )))
        })
    }

    fn err(&self, problem: ReadProblem) -> ReadError {
        ReadError {
            path: self.path.clone(),
            problem,
        }
    }
}

/// Hands every record of `file` (from where it is, the start) to `f` in file order, the
/// chunks' contents in place of the chunks, checking every chunk's CRC and the data and
/// summary sections'.
fn for_each_record_checked(
    file: &mut File,
    mut f: impl FnMut(u8, &[u8]) -> Result<(), ReadProblem>,
) -> Result<(), ReadProblem> {
    let mut reader = mcap::sans_io::LinearReader::new_with_options(
        mcap::sans_io::LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            mcap::sans_io::LinearReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            mcap::sans_io::LinearReadEvent::Record { opcode, data } => f(opcode, data)?,
        }
    }
    Ok(())
}

/// Reads the summary section, if the file has one.
pub(crate) fn read_summary(
    file: &mut File,
    size: u64,
) -> Result<Option<mcap::Summary>, ReadProblem> {
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(RECORD_LIMIT),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

fn read_metadata(
    file: &mut File,
    size: u64,
    index: &mcap::records::MetadataIndex,
) -> Result<BTreeMap<String, String>, ReadProblem> {
    let bytes = read_range(file, size, index.offset, index.length)?;
    let local = mcap::records::MetadataIndex {
        offset: 0,
        ..index.clone()
    };
    Ok(mcap::read::metadata(&bytes, &local)?.metadata)
}

/// Reads `length` bytes at `offset`, refusing ranges outside the file.
fn read_range(
    file: &mut File,
    size: u64,
    offset: u64,
    length: u64,
) -> Result<Vec<u8>, ReadProblem> {
    let end = offset.checked_add(length).ok_or(ReadProblem::BadIndex)?;
    if end > size || length > RECORD_LIMIT as u64 {
        return Err(ReadProblem::BadIndex);
    }
    let mut buffer = vec![0; length as usize];
    file.seek(SeekFrom::Start(offset))?;
    file.read_exact(&mut buffer)?;
    Ok(buffer)
}

/// One `foxglove.CompressedVideo` message through `decoder`: the picture as `rgb8`, or `None`
/// where the stream has none yet (frames before the first keyframe).
fn decode_frame(
    decoder: &mut H264Decoder,
    topic: &str,
    header: &mcap::records::MessageHeader,
    data: &[u8],
) -> Result<Option<RawImage>, ReadProblem> {
    let problem = |message: String| ReadProblem::Message {
        topic: topic.to_string(),
        sequence: header.sequence,
        message,
    };
    let video = CompressedVideo::decode(data).map_err(|e| problem(e.to_string()))?;
    if video.format != "h264" {
        return Err(problem(format!(
            "video format `{}`, not h264",
            video.format
        )));
    }
    let Some(frame) = decoder.decode(&video.data).map_err(problem)? else {
        return Ok(None);
    };
    Ok(Some(RawImage {
        timestamp: video.timestamp,
        frame_id: video.frame_id,
        width: frame.width as u32,
        height: frame.height as u32,
        encoding: "rgb8".to_string(),
        step: frame.width as u32 * 3,
        data: frame.rgb.into(),
    }))
}
