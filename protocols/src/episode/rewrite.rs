//! Copying an episode record by record into a new file: the common core of crash recovery
//! (tolerant: stops at the first incomplete or corrupt record) and relabelling (strict).
//!
//! Schemas and channels keep their ids, messages their headers, the `episode` record and the
//! attachments their place; label records (`outcome`, `label_revision`) are held back so the
//! caller can write the new ones last.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::reader::RECORD_LIMIT;
use super::schema::{Step, StepTotals, record, topic};
use super::writer::{ChunkCompression, WriteConfig, WriteError, mcap_options, sync_parent};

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
    /// The source's `episode` record, if it had one.
    pub episode_record: Option<BTreeMap<String, String>>,
    pub totals: StepTotals,
    pub messages: u64,
    /// Why the copy stopped before the end of the data section, if it did.
    pub damage: Option<String>,
}

/// Copies `source` into `temp_path`, which must not exist (the caller holds the source's lock
/// and has removed any stale temporary of its own).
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
            source,
        })?;
    let sync_handle = file.try_clone().map_err(|source| WriteError::Io {
        path: temp_path.to_path_buf(),
        action: "opening a sync handle",
        source,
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
                if topics.get(&header.channel_id).map(String::as_str) == Some(topic::STEP) {
                    out.step_messages += 1;
                    match serde_json::from_slice::<Step>(&data) {
                        Ok(step) => out.totals.add(&step),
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
        return Err(CopyError::Source {
            path: source.to_path_buf(),
            message: out
                .damage
                .unwrap_or_else(|| "no MCAP records at all".to_string()),
        });
    };
    Ok(Copy {
        writer,
        temp_path: temp_path.to_path_buf(),
        sync_handle,
        labels: out.labels,
        episode_record: out.episode_record,
        totals: out.totals,
        messages: out.messages,
        damage: out.damage,
    })
}

#[derive(Default)]
struct Copied {
    step_messages: u32,
    labels: Vec<Metadata>,
    episode_record: Option<BTreeMap<String, String>>,
    totals: StepTotals,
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

impl Copy {
    /// Writes label records, the summary, and `fsync`s the new file and its folder.
    pub(crate) fn finish(mut self, labels: &[Metadata]) -> Result<PathBuf, WriteError> {
        let path = self.temp_path.clone();
        let mcap_err = |action: &'static str| {
            let path = path.clone();
            move |source| WriteError::from_mcap(path, action, source)
        };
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
            source: e.into_error(),
        })?;
        self.sync_handle
            .sync_all()
            .map_err(|source| WriteError::Io {
                path: path.clone(),
                action: "syncing to disk",
                source,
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
    Source { path: PathBuf, message: String },
    /// The new file cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}
