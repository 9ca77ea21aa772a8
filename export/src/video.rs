//! H.264 video files: RGB frames encoded with OpenH264 and muxed into MP4.
//!
//! One [`VideoWriter`] per file; frames arrive at a constant rate, so frame `k` is shown at
//! `k / fps` exactly (the MP4 time scale is a multiple of the rate), which is what LeRobot's
//! decoders look frames up by. There are no B-frames (OpenH264's baseline profile), an IDR frame
//! starts every episode ([`VideoWriter::start_episode`]) and every `keyframe_interval` frames,
//! and the encoder runs on one thread, so the same frames give the same bytes.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use mp4::{AvcConfig, MediaConfig, Mp4Config, Mp4Sample, Mp4Writer, TrackConfig, TrackType};
use tandem_episode::h264::{self, H264Encoder, H264Settings};

use crate::ExportError;

/// MP4 ticks per frame: the track's time scale is `fps × TICKS_PER_FRAME`.
const TICKS_PER_FRAME: u32 = 1000;

/// The default quantiser (the episode writer's).
pub use tandem_episode::h264::DEFAULT_QP;

/// How the frames are encoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VideoSettings {
    /// Frames per second (the episodes' control rate).
    pub fps: u32,
    /// Frames between keyframes within an episode (seeking decodes from the previous one).
    pub keyframe_interval: u32,
    /// The quantiser of every frame (0-51; lower keeps more detail and takes more bytes):
    /// constant quality, with no rate control that could drop a frame.
    pub qp: u8,
}

impl VideoSettings {
    /// The defaults at `fps`: a keyframe a second, quantiser [`DEFAULT_QP`].
    pub fn at(fps: u32) -> Self {
        let h264 = H264Settings::at(fps);
        VideoSettings {
            fps,
            keyframe_interval: h264.keyframe_interval,
            qp: h264.qp,
        }
    }
}

/// Where a file's frames come from. One MP4 track has one set of parameter sets, so a file
/// holds frames of one origin only.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    /// Encoded here from RGB frames.
    Encoded,
    /// An episode's own H.264 stream, remuxed without re-encoding.
    Remuxed,
}

/// An MP4 file of one camera being written, frame by frame.
pub struct VideoWriter {
    path: PathBuf,
    width: usize,
    height: usize,
    settings: VideoSettings,
    encoder: H264Encoder,
    /// Opened at the first frame, whose parameter sets the track's configuration needs.
    mp4: Option<Mp4Writer<BufWriter<File>>>,
    /// The first frame's origin and the track's SPS and PPS.
    track: Option<(Origin, Vec<u8>, Vec<u8>)>,
    frames: u64,
    bytes: u64,
}

impl VideoWriter {
    /// A writer of `width` × `height` RGB frames into `path` (created at the first frame).
    /// Both sides must be even (4:2:0 chroma).
    pub fn new(
        path: &Path,
        width: usize,
        height: usize,
        settings: VideoSettings,
    ) -> Result<Self, ExportError> {
        let h264 = H264Settings {
            keyframe_interval: settings.keyframe_interval,
            qp: settings.qp,
        };
        let encoder = H264Encoder::new(width, height, settings.fps, h264).map_err(|message| {
            ExportError::Video {
                path: path.to_path_buf(),
                message,
            }
        })?;
        Ok(VideoWriter {
            path: path.to_path_buf(),
            width,
            height,
            settings,
            encoder,
            mp4: None,
            track: None,
            frames: 0,
            bytes: 0,
        })
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Bytes of encoded video written so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The time at which the next frame is shown (s from the file's start).
    pub fn next_timestamp(&self) -> f64 {
        self.frames as f64 / f64::from(self.settings.fps)
    }

    /// Makes the next frame a keyframe: an episode starts there, and decoding it needs no
    /// earlier frame.
    pub fn start_episode(&mut self) {
        self.encoder.force_keyframe();
    }

    /// Whether frames of `origin` with these parameter sets (`None`: the encoder's) can go on
    /// in this file: it has none yet, or its own are the same.
    pub fn can_continue(&self, origin: Origin, params: Option<(&[u8], &[u8])>) -> bool {
        match &self.track {
            None => true,
            Some((o, sps, pps)) => {
                *o == origin
                    && params.is_none_or(|(s, p)| s == sps.as_slice() && p == pps.as_slice())
            }
        }
    }

    /// Encodes one frame of tightly packed `rgb8` pixels (`width × height × 3` bytes).
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), ExportError> {
        let frame = self
            .encoder
            .encode(rgb)
            .map_err(|message| self.error(message))?;
        self.write_unit(&frame.annex_b, frame.keyframe, Origin::Encoded)
    }

    /// Writes one access unit of an episode's own H.264 stream as it is (Annex B).
    pub fn push_encoded(&mut self, annex_b: &[u8]) -> Result<(), ExportError> {
        self.write_unit(annex_b, h264::is_keyframe(annex_b), Origin::Remuxed)
    }

    fn write_unit(
        &mut self,
        annex_b: &[u8],
        keyframe: bool,
        origin: Origin,
    ) -> Result<(), ExportError> {
        let mut sps = None;
        let mut pps = None;
        let mut sample = Vec::new();
        for nal in h264::nal_units(annex_b) {
            match h264::nal_type(nal) {
                Some(7) => sps = Some(nal.to_vec()),
                Some(8) => pps = Some(nal.to_vec()),
                Some(_) => {
                    // AVCC: each NAL unit behind its 4-byte big-endian length.
                    sample.extend_from_slice(&(nal.len() as u32).to_be_bytes());
                    sample.extend_from_slice(nal);
                }
                None => {}
            }
        }
        if sample.is_empty() {
            return Err(self.error(format!("frame {}: holds no picture", self.frames)));
        }
        match (&self.track, sps, pps) {
            (None, Some(sps), Some(pps)) => {
                self.mp4 = Some(self.open(sps.clone(), pps.clone())?);
                self.track = Some((origin, sps, pps));
            }
            (None, _, _) => {
                return Err(self.error("the first frame carries no SPS / PPS"));
            }
            (Some(_), sps, pps) => {
                let params = sps.as_deref().zip(pps.as_deref());
                if !self.can_continue(origin, params) {
                    return Err(self.error(format!(
                        "frame {}: its stream's parameters differ from the file's",
                        self.frames
                    )));
                }
            }
        }
        let ticks = u64::from(TICKS_PER_FRAME);
        let sample = Mp4Sample {
            start_time: self.frames * ticks,
            duration: TICKS_PER_FRAME,
            rendering_offset: 0,
            is_sync: keyframe,
            bytes: Bytes::from(sample),
        };
        self.bytes += sample.bytes.len() as u64;
        let path = self.path.clone();
        if let Some(mp4) = self.mp4.as_mut() {
            mp4.write_sample(1, &sample)
                .map_err(|e| ExportError::Video {
                    path,
                    message: e.to_string(),
                })?;
        }
        self.frames += 1;
        Ok(())
    }

    fn open(&self, sps: Vec<u8>, pps: Vec<u8>) -> Result<Mp4Writer<BufWriter<File>>, ExportError> {
        let file = File::create(&self.path).map_err(|e| ExportError::io(&self.path, e))?;
        let brand = |s: &str| s.parse().map_err(|e: mp4::Error| self.error(e.to_string()));
        let config = Mp4Config {
            major_brand: brand("isom")?,
            minor_version: 512,
            compatible_brands: vec![
                brand("isom")?,
                brand("iso2")?,
                brand("avc1")?,
                brand("mp41")?,
            ],
            timescale: self.settings.fps * TICKS_PER_FRAME,
        };
        let mut mp4 = Mp4Writer::write_start(BufWriter::new(file), &config)
            .map_err(|e| self.error(e.to_string()))?;
        let track = TrackConfig {
            track_type: TrackType::Video,
            timescale: self.settings.fps * TICKS_PER_FRAME,
            language: "und".to_string(),
            media_conf: MediaConfig::AvcConfig(AvcConfig {
                width: self.width as u16,
                height: self.height as u16,
                seq_param_set: sps,
                pic_param_set: pps,
            }),
        };
        mp4.add_track(&track)
            .map_err(|e| self.error(e.to_string()))?;
        Ok(mp4)
    }

    /// Finishes the file (its index) and flushes it to disk. A writer that saw no frame
    /// writes no file.
    pub fn finish(self) -> Result<(), ExportError> {
        let Some(mut mp4) = self.mp4 else {
            return Ok(());
        };
        let path = self.path;
        let fail = |message: String| ExportError::Video {
            path: path.clone(),
            message,
        };
        mp4.write_end().map_err(|e| fail(e.to_string()))?;
        let file = mp4
            .into_writer()
            .into_inner()
            .map_err(|e| ExportError::io(&path, e.into_error()))?;
        file.sync_all().map_err(|e| ExportError::io(&path, e))
    }

    fn error(&self, message: impl Into<String>) -> ExportError {
        let message = message.into();
        ExportError::Video {
            path: self.path.clone(),
            message,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_episode::h264::{H264Decoder, psnr};

    /// Gradients drifting with `k` (frames of 64 × 48).
    fn frame(width: usize, height: usize, k: usize) -> Vec<u8> {
        (0..width * height)
            .flat_map(|i| {
                let (x, y) = (i % width, i / width);
                [(2 * x + k) as u8, (3 * y) as u8, 100]
            })
            .collect()
    }

    #[test]
    fn frames_come_back_close_and_the_file_is_deterministic() {
        let (w, h) = (64, 48);
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str| {
            let path = dir.path().join(name);
            let settings = VideoSettings {
                qp: 16,
                ..VideoSettings::at(20)
            };
            let mut video = VideoWriter::new(&path, w, h, settings).unwrap();
            video.start_episode();
            for k in 0..30 {
                video.push(&frame(w, h, k)).unwrap();
            }
            assert_eq!(video.frames(), 30);
            video.finish().unwrap();
            std::fs::read(path).unwrap()
        };
        let (a, b) = (write("a.mp4"), write("b.mp4"));
        assert_eq!(a, b, "the same frames gave different files");

        // Read the samples back out of the MP4 and decode them.
        let size = a.len() as u64;
        let mut reader = mp4::Mp4Reader::read_header(std::io::Cursor::new(a), size).unwrap();
        let track = reader.tracks().get(&1).unwrap();
        assert_eq!(track.sample_count(), 30);
        let sps = track.sequence_parameter_set().unwrap().to_vec();
        let pps = track.picture_parameter_set().unwrap().to_vec();
        let mut decoder = H264Decoder::new().unwrap();
        let annexb = |nal: &[u8]| [&[0u8, 0, 0, 1][..], nal].concat();
        for k in 0..30u32 {
            let sample = reader.read_sample(1, k + 1).unwrap().unwrap();
            assert_eq!(
                sample.start_time,
                u64::from(k) * 1000,
                "frame {k} is not at k/fps"
            );
            assert_eq!(sample.is_sync, k % 20 == 0, "frame {k}");
            // The MP4's parameter sets before each keyframe, as an Annex B stream has them.
            let mut stream = if sample.is_sync {
                [annexb(&sps), annexb(&pps)].concat()
            } else {
                Vec::new()
            };
            let mut rest = &sample.bytes[..];
            while rest.len() >= 4 {
                let n = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
                stream.extend(annexb(&rest[4..4 + n]));
                rest = &rest[4 + n..];
            }
            let picture = decoder.decode(&stream).unwrap().unwrap();
            assert_eq!((picture.width, picture.height), (w, h));
            let p = psnr(&picture.rgb, &frame(w, h, k as usize));
            assert!(p > 34.0, "frame {k}: PSNR {p:.1} dB");
        }
    }

    #[test]
    fn odd_sizes_are_refused_by_name() {
        let e = VideoWriter::new(Path::new("x.mp4"), 63, 48, VideoSettings::at(20))
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("x.mp4") && e.to_string().contains("even"),
            "{e}"
        );
    }
}
