//! Copying an episode record by record into a new file: the common core of crash recovery
//! (tolerant: stops at the first incomplete or corrupt record) and relabelling (strict).
//!
//! Schemas and channels keep their ids, messages their headers, the `episode` record and the
//! attachments their place; label records (`outcome`, `label_revision`) are held back so the
//! caller can write the new ones last, and the derived `/episode/labels` (messages and their
//! `labels` record) are dropped, to be derived again for the new file.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::labels::{self, LabelRule, StepDriver};
use super::reader::RECORD_LIMIT;
use super::schema::{Step, StepLabel, StepTotals, json_schema, record, topic};
use super::writer::{
    ChunkCompression, WriteConfig, WriteError, json_schema_name, mcap_options, sim_time_ns,
    sync_parent,
};

/// How a copy treats a record it cannot read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Tolerance {
    /// Keep everything before it (recovery of a cut-off file).
    StopAtDamage,
    /// Fail (relabelling a finished file must not lose anything).
    Strict,
}

/// What a copy found in the source.
pub(crate) struct Copy {
    /// The new file, open for the caller's label records and `finish`.
    pub writer: mcap::Writer<BufWriter<File>>,
    /// Its path (a temporary name next to the source).
    pub temp_path: PathBuf,
    /// A handle for `fsync`.
    pub sync_handle: File,
    /// Label records of the source, in file order.
    pub labels: Vec<Metadata>,
    /// The source's `labels` record (its derivation rule), if it had one.
    pub labels_rule: Option<(LabelRule, u32)>,
    /// The source's `episode` record, if it had one.
    pub episode_record: Option<BTreeMap<String, String>>,
    pub totals: StepTotals,
    /// Who drove each copied step, for the labels derived again.
    pub drivers: Vec<StepDriver>,
    /// The channel id of the source's `/episode/labels`, reused for the new labels.
    labels_channel: Option<u16>,
    pub messages: u64,
    /// Why the copy stopped before the end of the data section, if it did.
    pub damage: Option<String>,
}

/// Copies `source` into `temp_path`, which must not exist (the caller holds the source's lock
/// and has removed any stale temporary of its own).
#[expect(
    clippy::too_many_lines,
    reason = "one pass over the source's messages, each kind kept or rewritten in order; split, the pass's state would be threaded through every piece"
)]
pub(crate) fn copy(
    source: &Path,
    temp_path: &Path,
    tolerance: Tolerance,
) -> Result<Copy, CopyError> {
    let src_err = |e: io::Error| CopyError::Source {
        path: source.to_path_buf(),
        message: e.to_string(),
    };
    let mut input = File::open(source).map_err(src_err)?;
    let compression = first_chunk_compression(source);
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(temp_path)
        .map_err(|source| WriteError::Io {
            path: temp_path.to_path_buf(),
            action: "creating the new file",
            cause: source,
        })?;
    let sync_handle = file.try_clone().map_err(|source| WriteError::Io {
        path: temp_path.to_path_buf(),
        action: "opening a sync handle",
        cause: source,
    })?;
    let mut writer: Option<mcap::Writer<BufWriter<File>>> = None;
    let mut file = Some(file);
    let mut out = Copied::default();
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mcap_err = |action: &'static str| {
        move |source| {
            CopyError::Write(WriteError::from_mcap(
                temp_path.to_path_buf(),
                action,
                source,
            ))
        }
    };
    // A damaged record ends a tolerant copy (its description is kept) and fails a strict one.
    let damaged = |e: mcap::McapError| match tolerance {
        Tolerance::StopAtDamage => Ok(e.to_string()),
        Tolerance::Strict => Err(CopyError::Source {
            path: source.to_path_buf(),
            message: e.to_string(),
        }),
    };
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let event = match reader.next_event() {
            None => break,
            Some(Ok(event)) => event,
            Some(Err(e)) => {
                out.damage = Some(damaged(e)?);
                break;
            }
        };
        let (opcode, data) = match event {
            LinearReadEvent::ReadRequest(n) => {
                let read = input.read(reader.insert(n)).map_err(src_err)?;
                reader.notify_read(read);
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        pending.clear();
        pending.extend_from_slice(data);
        let record = match mcap::parse_record(opcode, &pending) {
            Ok(record) => record,
            Err(e) => {
                out.damage = Some(damaged(e)?);
                break;
            }
        };
        if writer.is_none() {
            let config = WriteConfig {
                compression,
                ..WriteConfig::default()
            };
            let Some(file) = file.take() else { break };
            writer = Some(
                mcap_options(&config)
                    .create(BufWriter::with_capacity(1 << 20, file))
                    .map_err(mcap_err("writing the header"))?,
            );
        }
        let Some(w) = writer.as_mut() else { break };
        match record {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .map_err(mcap_err("writing a schema"))?;
            }
            Record::Channel(c) => {
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .map_err(mcap_err("writing a channel"))?;
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let topic_name = topics.get(&header.channel_id).map(String::as_str);
                if topic_name == Some(topic::LABELS) {
                    out.labels_channel = Some(header.channel_id);
                    continue;
                }
                if topic_name == Some(topic::STEP) {
                    out.step_messages += 1;
                    match serde_json::from_slice::<Step>(&data) {
                        Ok(step) => {
                            out.totals.add(&step);
                            out.drivers.push(StepDriver::of(&step));
                        }
                        Err(e) if tolerance == Tolerance::Strict => {
                            return Err(CopyError::Source {
                                path: source.to_path_buf(),
                                message: format!("step {} does not decode: {e}", header.sequence),
                            });
                        }
                        Err(_) => {}
                    }
                }
                w.write_to_known_channel(&header, &data)
                    .map_err(mcap_err("writing a message"))?;
                out.messages += 1;
            }
            Record::Metadata(m) => {
                if m.name == record::OUTCOME || m.name == record::LABEL_REVISION {
                    out.labels.push(m);
                } else if m.name == record::LABELS {
                    out.labels_rule = LabelRule::from_metadata(&m.metadata).ok();
                } else {
                    if m.name == record::EPISODE {
                        out.episode_record = Some(m.metadata.clone());
                    }
                    w.write_metadata(&m)
                        .map_err(mcap_err("writing a metadata record"))?;
                }
            }
            Record::Attachment { header, data, .. } => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(mcap_err("writing an attachment"))?;
            }
            Record::DataEnd(_) => break,
            _ => {}
        }
    }
    // Every step message counts, even one whose JSON did not decode.
    out.totals.num_steps = out.step_messages;
    // Not even a header: nothing to copy.
    let Some(writer) = writer else {
        return Err(CopyError::NoRecords {
            path: source.to_path_buf(),
            damage: out.damage,
        });
    };
    // A labels channel whose messages were all dropped is reused; so is one with none.
    out.labels_channel = out.labels_channel.or_else(|| {
        topics
            .iter()
            .find(|(_, t)| t.as_str() == topic::LABELS)
            .map(|(&id, _)| id)
    });
    Ok(Copy {
        writer,
        temp_path: temp_path.to_path_buf(),
        sync_handle,
        labels: out.labels,
        labels_rule: out.labels_rule,
        episode_record: out.episode_record,
        totals: out.totals,
        drivers: out.drivers,
        labels_channel: out.labels_channel,
        messages: out.messages,
        damage: out.damage,
    })
}

#[derive(Default)]
struct Copied {
    step_messages: u32,
    labels: Vec<Metadata>,
    labels_rule: Option<(LabelRule, u32)>,
    episode_record: Option<BTreeMap<String, String>>,
    totals: StepTotals,
    drivers: Vec<StepDriver>,
    labels_channel: Option<u16>,
    messages: u64,
    damage: Option<String>,
}

/// The compression of the source's first chunk (lz4 when it has none or cannot be read), so
/// a copy keeps the recording's choice.
fn first_chunk_compression(source: &Path) -> ChunkCompression {
    let Ok(mut input) = File::open(source) else {
        return ChunkCompression::default();
    };
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    while let Some(Ok(event)) = reader.next_event() {
        match event {
            LinearReadEvent::ReadRequest(n) => match input.read(reader.insert(n)) {
                Ok(read) => reader.notify_read(read),
                Err(_) => break,
            },
            LinearReadEvent::Record { opcode, data } => {
                if let Ok(Record::Chunk { header, .. }) = mcap::parse_record(opcode, data) {
                    return match header.compression.as_str() {
                        "zstd" => ChunkCompression::Zstd,
                        "" => ChunkCompression::None,
                        _ => ChunkCompression::Lz4,
                    };
                }
            }
        }
    }
    ChunkCompression::default()
}

/// How the copy's `/episode/labels` are derived: the rule, the new revision, and whether
/// the episode's (new) label is a success.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Labelling {
    pub rule: LabelRule,
    pub revision: u32,
    pub success: bool,
}

impl Copy {
    /// The protocol the source was recorded under (empty if its `episode` record is gone).
    fn protocol(&self) -> &str {
        self.episode_record
            .as_ref()
            .and_then(|m| m.get("protocol"))
            .map(String::as_str)
            .unwrap_or("")
    }

    /// The episode's start time (ns), for the labels' log times.
    fn start_time_ns(&self) -> u64 {
        self.episode_record
            .as_ref()
            .and_then(|m| m.get("start_time_ns"))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    }

    /// Derives `/episode/labels` again, writes them, their `labels` record, the label
    /// records and the summary, and `fsync`s the new file and its folder.
    pub(crate) fn finish(
        mut self,
        labels: &[Metadata],
        labelling: Labelling,
    ) -> Result<PathBuf, WriteError> {
        let path = self.temp_path.clone();
        let mcap_err = |action: &'static str| {
            let path = path.clone();
            move |source| WriteError::from_mcap(path, action, source)
        };
        let classes = labels::derive(
            self.protocol(),
            &self.drivers,
            labelling.success,
            labelling.rule,
        );
        let channel = match self.labels_channel {
            Some(id) => id,
            None => {
                let schema = self
                    .writer
                    .add_schema(
                        &json_schema_name::<StepLabel>(),
                        "jsonschema",
                        &json_schema::<StepLabel>(),
                    )
                    .map_err(mcap_err("writing a schema"))?;
                self.writer
                    .add_channel(schema, topic::LABELS, "json", &BTreeMap::new())
                    .map_err(mcap_err("writing a channel"))?
            }
        };
        let start = self.start_time_ns();
        for entry in labels::step_labels(&self.drivers, &classes) {
            let time = start.saturating_add(sim_time_ns(entry.t));
            let data = serde_json::to_vec(&entry).map_err(|e| WriteError::Encode {
                path: path.clone(),
                topic: topic::LABELS.to_string(),
                message: e.to_string(),
            })?;
            self.writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: entry.step,
                        log_time: time,
                        publish_time: time,
                    },
                    &data,
                )
                .map_err(mcap_err("writing a label message"))?;
        }
        self.writer
            .write_metadata(&Metadata {
                name: record::LABELS.into(),
                metadata: labelling.rule.to_metadata(&classes, labelling.revision),
            })
            .map_err(mcap_err("writing the labels record"))?;
        for label in labels {
            self.writer
                .write_metadata(label)
                .map_err(mcap_err("writing a label record"))?;
        }
        self.writer
            .finish()
            .map_err(mcap_err("writing the summary"))?;
        let buffered = self.writer.into_inner();
        buffered.into_inner().map_err(|e| WriteError::Io {
            path: path.clone(),
            action: "writing",
            cause: e.into_error(),
        })?;
        self.sync_handle
            .sync_all()
            .map_err(|source| WriteError::Io {
                path: path.clone(),
                action: "syncing to disk",
                cause: source,
            })?;
        sync_parent(&path)?;
        Ok(path)
    }
}

/// A copy that failed.
#[derive(Debug, thiserror::Error)]
pub enum CopyError {
    /// The source cannot be read (or, for a strict copy, is damaged).
    #[error("{}: {message}", path.display())]
    Source {
        /// The source file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Not one whole MCAP record in the source (an empty file, or one cut inside its header).
    #[error("{}: no MCAP records at all{}", path.display(), damage.as_deref().map(|d| format!(" ({d})")).unwrap_or_default())]
    NoRecords {
        /// The source.
        path: PathBuf,
        /// What cut it short, if anything was read.
        damage: Option<String>,
    },
    /// The new file cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}
