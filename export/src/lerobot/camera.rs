//! One camera's video stream over a dataset: its MP4 files, each episode's frames written
//! into them (remuxed from the episode's own H.264 stream where it can be, else encoded), and
//! the statistics of its pixels.

use std::ops::ControlFlow;
use std::path::Path;

use tandem_episode::h264::{self, H264Decoder};
use tandem_episode::{EpisodeFile, ImageKind, StoredVideoFrame, packed_rgb};

use super::meta::CameraRow;
use super::{VIDEO_FILE_MB, chunk_of, create_parent, video_path};
use crate::ExportError;
use crate::stats::FeatureStats;
use crate::video::{Origin, VideoSettings, VideoWriter};

/// One camera's video stream over the dataset: the open file and where it is.
pub(super) struct CameraStream {
    /// The camera's name.
    pub name: String,
    /// Its feature key (`observation.images.<camera>`).
    pub key: String,
    /// Its frame size, from its first image.
    pub size: Option<(u32, u32)>,
    /// The open video file.
    pub writer: Option<VideoWriter>,
    /// Files closed so far (the open one's number).
    file_number: usize,
    /// Per-channel histograms of every frame written.
    pub histograms: [[u64; 256]; 3],
    /// Distinct frames written (rows that repeat a frame are not counted).
    pub frames: i64,
}

impl CameraStream {
    /// The stream of camera `name`, before its first frame.
    pub fn new(name: &str) -> Self {
        CameraStream {
            name: name.to_string(),
            key: format!("observation.images.{name}"),
            size: None,
            writer: None,
            file_number: 0,
            histograms: [[0; 256]; 3],
            frames: 0,
        }
    }

    /// Closes the open file; the next frame starts the next one.
    fn roll(&mut self) -> Result<(), ExportError> {
        if let Some(writer) = self.writer.take() {
            writer.finish()?;
            self.file_number += 1;
        }
        Ok(())
    }

    /// The open file, or a new one of the stream's size.
    fn writer(
        &mut self,
        root: &Path,
        video: VideoSettings,
    ) -> Result<&mut VideoWriter, ExportError> {
        let writer = match self.writer.take() {
            Some(w) => w,
            None => {
                let (w, h) = self.size.unwrap_or((0, 0));
                let file = root.join(video_path(&self.key, self.file_number));
                create_parent(&file)?;
                VideoWriter::new(&file, w as usize, h as usize, video)?
            }
        };
        Ok(self.writer.insert(writer))
    }

    /// Writes `episode`'s frames, one per row: its own H.264 stream remuxed where it has one
    /// frame per step from a keyframe, else its images encoded (the image of each step, or
    /// where a step has none the latest earlier one). Returns where they went and how many
    /// rows repeat a frame.
    pub fn write_episode(
        &mut self,
        episode: &EpisodeFile,
        rows: usize,
        root: &Path,
        video: VideoSettings,
    ) -> Result<(CameraRow, usize), ExportError> {
        if self
            .writer
            .as_ref()
            .is_some_and(|w| w.bytes() > VIDEO_FILE_MB << 20)
        {
            self.roll()?;
        }
        if let Some(frames) = episode.video_frames(&self.name)?
            && remuxable(&frames, rows)
        {
            return self.remux(episode, &frames, root, video);
        }
        if self
            .writer
            .as_ref()
            .is_some_and(|w| !w.can_continue(Origin::Encoded, None))
        {
            self.roll()?;
        }
        encode(episode, self, rows, root, video)
    }

    /// Writes an episode's own stream as it is, decoding it only for the statistics.
    fn remux(
        &mut self,
        episode: &EpisodeFile,
        frames: &[StoredVideoFrame],
        root: &Path,
        video: VideoSettings,
    ) -> Result<(CameraRow, usize), ExportError> {
        let path = episode.path();
        let mismatch = |message: String| ExportError::Mismatch {
            path: path.to_path_buf(),
            message,
        };
        let units = h264::nal_units(&frames[0].annex_b);
        let find = |kind: u8| {
            units
                .iter()
                .find(|u| h264::nal_type(u) == Some(kind))
                .copied()
        };
        let params = find(7).zip(find(8));
        if self
            .writer
            .as_ref()
            .is_some_and(|w| !w.can_continue(Origin::Remuxed, params))
        {
            self.roll()?;
        }
        let mut decoder = H264Decoder::new().map_err(&mismatch)?;
        let mut histograms = [[0u64; 256]; 3];
        let mut from = None;
        for frame in frames {
            let picture = decoder
                .decode(&frame.annex_b)
                .map_err(|m| mismatch(format!("camera `{}`, step {}: {m}", self.name, frame.step)))?
                .ok_or_else(|| {
                    mismatch(format!(
                        "camera `{}`, step {}: no picture",
                        self.name, frame.step
                    ))
                })?;
            let size = (picture.width as u32, picture.height as u32);
            self.check_size(size, frame.step).map_err(&mismatch)?;
            count_pixels(&mut histograms, &picture.rgb);
            let writer = self.writer(root, video)?;
            from.get_or_insert(writer.next_timestamp());
            writer.push_encoded(&frame.annex_b)?;
        }
        let from = from.unwrap_or(0.0);
        Ok((
            self.placed(from, frames.len(), &histograms, frames.len(), video),
            0,
        ))
    }

    /// Takes the first frame's size; a later frame of another size is refused.
    fn check_size(&mut self, size: (u32, u32), step: u32) -> Result<(), String> {
        match self.size {
            None => {
                self.size = Some(size);
                Ok(())
            }
            Some(s) if s != size => Err(format!(
                "camera `{}` is {}×{} at step {step}, the dataset's {}×{}",
                self.name, size.0, size.1, s.0, s.1
            )),
            Some(_) => Ok(()),
        }
    }

    /// Adds an episode's histograms to the stream's, and says where its frames are.
    fn placed(
        &mut self,
        from: f64,
        rows: usize,
        histograms: &[[u64; 256]; 3],
        frames: usize,
        video: VideoSettings,
    ) -> CameraRow {
        for (mine, theirs) in self.histograms.iter_mut().zip(histograms) {
            for (m, n) in mine.iter_mut().zip(theirs) {
                *m += n;
            }
        }
        self.frames += frames as i64;
        let (chunk, file) = chunk_of(self.file_number);
        CameraRow {
            chunk,
            file,
            from_timestamp: from,
            to_timestamp: from + rows as f64 / f64::from(video.fps),
            stats: FeatureStats::of_histograms(histograms, frames as i64),
        }
    }
}

/// Adds packed `rgb8` pixels to per-channel histograms.
fn count_pixels(histograms: &mut [[u64; 256]; 3], rgb: &[u8]) {
    for (i, v) in rgb.iter().enumerate() {
        histograms[i % 3][*v as usize] += 1;
    }
}

/// Whether an episode's stream can be remuxed as its rows' frames: one frame per step, in
/// order, from a keyframe.
fn remuxable(frames: &[StoredVideoFrame], rows: usize) -> bool {
    frames.len() == rows
        && frames.iter().enumerate().all(|(i, f)| f.step as usize == i)
        && frames
            .first()
            .is_some_and(|f| h264::is_keyframe(&f.annex_b))
}

/// Encodes `episode`'s images of `camera`, one per row: the image of each step, or where a
/// step has none the latest earlier one (the first image before it).
fn encode(
    episode: &EpisodeFile,
    camera: &mut CameraStream,
    rows: usize,
    root: &Path,
    video: VideoSettings,
) -> Result<(CameraRow, usize), ExportError> {
    let path = episode.path();
    let mismatch = |message: String| ExportError::Mismatch {
        path: path.to_path_buf(),
        message,
    };
    let mut histograms = [[0u64; 256]; 3];
    let mut next_row = 0usize;
    let mut last: Option<Vec<u8>> = None;
    let mut repeated = 0usize;
    let mut failure: Option<ExportError> = None;
    let mut from = None;
    let mut push = |camera: &mut CameraStream, rgb: &[u8], count: usize| {
        let writer = camera.writer(root, video)?;
        if from.is_none() {
            from = Some(writer.next_timestamp());
            writer.start_episode();
        }
        for _ in 0..count {
            writer.push(rgb)?;
        }
        Ok::<(), ExportError>(())
    };
    let name = camera.name.clone();
    episode.for_each_image(&name, ImageKind::Color, |stored| {
        let step = stored.step as usize;
        if step < next_row || step >= rows {
            return ControlFlow::Continue(());
        }
        let result = (|| {
            let rgb = packed_rgb(&stored.image)
                .map_err(|m| mismatch(format!("camera `{name}`, step {step}: {m}")))?;
            camera
                .check_size((stored.image.width, stored.image.height), stored.step)
                .map_err(&mismatch)?;
            count_pixels(&mut histograms, &rgb);
            // Rows before this image: the previous image, or this one before the first.
            let gap = step - next_row;
            push(camera, last.as_deref().unwrap_or(&rgb), gap)?;
            repeated += gap;
            push(camera, &rgb, 1)?;
            next_row = step + 1;
            last = Some(rgb);
            Ok(())
        })();
        match result {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                failure = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    let Some(previous) = last else {
        return Err(mismatch(format!(
            "camera `{name}` has no image: the dataset's other episodes have it"
        )));
    };
    let tail = rows - next_row;
    push(camera, &previous, tail)?;
    repeated += tail;
    let from = from.unwrap_or(0.0);
    Ok((
        camera.placed(from, rows, &histograms, rows - repeated, video),
        repeated,
    ))
}
