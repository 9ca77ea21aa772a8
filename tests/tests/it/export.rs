//! `tandem export lerobot` through the library: what a trainer relies on of the dataset's
//! bytes and of a failed export. (CI reads the dataset back with pyarrow, HF datasets and
//! PyPI `av`: `tests/python/check_lerobot.py`.)

#![expect(
    clippy::unwrap_used,
    reason = "the helpers stop at the first thing that is not as it should be"
)]

use std::fs;
use std::path::{Path, PathBuf};

use tandem_episode::{EpisodeFile, VideoCodec};
use tandem_export::lerobot::{LerobotOptions, export};
use tandem_export::select::Selection;
use tandem_export::video::VideoSettings;
use tandem_protocols::camera_feed::{CameraFeed, TestPatternFeed};
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::task::TaskKind;
use tests::record_with_cameras;

/// Every file under `dir`, relative, with its bytes.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push((
                    path.strip_prefix(dir).unwrap().to_path_buf(),
                    fs::read(&path).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn options(out: PathBuf) -> LerobotOptions {
    LerobotOptions {
        out,
        video: VideoSettings::at(20),
    }
}

/// A demo and an HG-DAgger episode of lift with test-pattern cameras, stored as `video`.
fn recorded_as(dir: &Path, video: VideoCodec) -> Vec<PathBuf> {
    [(ProtocolKind::Demo, 3), (ProtocolKind::HgDagger, 4)]
        .into_iter()
        .map(|(protocol, seed)| {
            let feed = Some(Box::new(TestPatternFeed) as Box<dyn CameraFeed>);
            record_with_cameras(dir, TaskKind::Lift, protocol, seed, feed, video)
                .file
                .path
        })
        .collect()
}

fn recorded(dir: &Path) -> Vec<PathBuf> {
    recorded_as(dir, VideoCodec::default())
}

/// The NAL units of every sample of an MP4 file's first track (its AVCC length prefixes
/// taken off).
fn mp4_units(path: &Path) -> Vec<Vec<u8>> {
    let bytes = fs::read(path).unwrap();
    let size = bytes.len() as u64;
    let mut reader = mp4::Mp4Reader::read_header(std::io::Cursor::new(bytes), size).unwrap();
    let count = reader.tracks()[&1].sample_count();
    let mut units = Vec::new();
    for k in 1..=count {
        let sample = reader.read_sample(1, k).unwrap().unwrap();
        let mut rest = &sample.bytes[..];
        while rest.len() >= 4 {
            let n = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
            units.push(rest[4..4 + n].to_vec());
            rest = &rest[4 + n..];
        }
    }
    units
}

#[test]
fn the_same_episodes_export_to_the_same_bytes_with_every_step_and_frame() {
    let dir = tempfile::tempdir().unwrap();
    let paths = recorded(&dir.path().join("data"));
    let episodes = Selection::default()
        .open(&[dir.path().join("data")])
        .unwrap()
        .episodes;
    let steps: usize = episodes.iter().map(|e| e.steps().unwrap().len()).sum();
    let a = export(&episodes, &options(dir.path().join("a")), |_| {}).unwrap();
    let b = export(&episodes, &options(dir.path().join("b")), |_| {}).unwrap();
    assert_eq!(a, b);
    assert_eq!((a.episodes, a.frames), (paths.len(), steps));
    assert_eq!(a.cameras.len(), 2, "{:?}", a.cameras);
    let (fa, fb) = (files(&dir.path().join("a")), files(&dir.path().join("b")));
    assert_eq!(
        fa.len(),
        7,
        "{:?}",
        fa.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((pa, ba), (pb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(pa, pb);
        assert!(ba == bb, "{} differs between two exports", pa.display());
    }
    let info: serde_json::Value =
        serde_json::from_slice(&fs::read(dir.path().join("a/meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["total_frames"], steps);
    assert_eq!(
        info["features"]["observation.images.overhead"]["dtype"],
        "video"
    );
    assert!(
        info["features"]["policy_action"].is_object(),
        "HG-DAgger's policy actions are exported"
    );
}

#[test]
fn h264_episodes_are_remuxed_as_recorded_and_raw_ones_encoded() {
    let dir = tempfile::tempdir().unwrap();
    let h264 = recorded_as(&dir.path().join("h264"), VideoCodec::default());
    let raw = recorded_as(&dir.path().join("raw"), VideoCodec::Raw);
    let export_of = |paths: &[PathBuf], out: &str| {
        let episodes: Vec<EpisodeFile> = paths
            .iter()
            .map(|p| EpisodeFile::open(p).unwrap())
            .collect();
        export(&episodes, &options(dir.path().join(out)), |_| {}).unwrap();
        episodes
    };
    let episodes = export_of(&h264, "from-h264");
    // The video's frames are the episodes' own, unit for unit (parameter sets aside).
    let mut recorded = Vec::new();
    for e in &episodes {
        for frame in e
            .video_frames("overhead")
            .unwrap()
            .expect("an H.264 stream")
        {
            recorded.extend(
                tandem_episode::h264::nal_units(&frame.annex_b)
                    .into_iter()
                    .filter(|u| !matches!(tandem_episode::h264::nal_type(u), Some(7 | 8)))
                    .map(<[u8]>::to_vec),
            );
        }
    }
    let video = dir
        .path()
        .join("from-h264/videos/observation.images.overhead/chunk-000/file-000.mp4");
    assert_eq!(mp4_units(&video), recorded, "the recorded stream, remuxed");
    // Raw episodes are encoded: a stream of the same frames, not the same bytes.
    export_of(&raw, "from-raw");
    let encoded = mp4_units(
        &dir.path()
            .join("from-raw/videos/observation.images.overhead/chunk-000/file-000.mp4"),
    );
    assert!(!encoded.is_empty());
    let steps: usize = episodes.iter().map(|e| e.steps().unwrap().len()).sum();
    let samples = {
        let bytes = fs::read(&video).unwrap();
        let size = bytes.len() as u64;
        mp4::Mp4Reader::read_header(std::io::Cursor::new(bytes), size)
            .unwrap()
            .tracks()[&1]
            .sample_count() as usize
    };
    assert_eq!(samples, steps, "a frame per row");
}

#[test]
fn a_failed_export_names_the_file_and_leaves_no_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let paths = recorded(&dir.path().join("data"));
    // A file whose data chunks are overwritten in the middle.
    let bytes = fs::read(&paths[1]).unwrap();
    let damaged = dir.path().join("damaged.mcap");
    let mut cut = bytes.clone();
    for b in &mut cut[bytes.len() / 3..bytes.len() / 2] {
        *b = 0xAA;
    }
    fs::write(&damaged, &cut).unwrap();
    // Its summary is intact: it opens, and fails only when its steps are read.
    let episodes = vec![
        EpisodeFile::open(&paths[0]).unwrap(),
        EpisodeFile::open(&damaged).unwrap(),
    ];
    let out = dir.path().join("out");
    let err = export(&episodes, &options(out.clone()), |_| {}).unwrap_err();
    assert!(err.to_string().contains("damaged.mcap"), "{err}");
    assert!(!out.exists(), "a failed export left a dataset");
    assert!(
        !dir.path().join(".out.partial").exists(),
        "a failed export left its staging folder"
    );
    // An existing folder is never written into.
    fs::create_dir(&out).unwrap();
    let err = export(&episodes[..1], &options(out.clone()), |_| {}).unwrap_err();
    assert!(err.to_string().contains("exists"), "{err}");
}

#[test]
fn the_filters_select_by_outcome_and_protocol() {
    let dir = tempfile::tempdir().unwrap();
    recorded(&dir.path().join("data"));
    let data = [dir.path().join("data")];
    let hg = Selection {
        protocol: Some("hg-dagger".to_string()),
        ..Selection::default()
    }
    .open(&data)
    .unwrap();
    assert_eq!((hg.episodes.len(), hg.filtered_out), (1, 1));
    assert_eq!(hg.episodes[0].info.protocol, "hg_dagger");
    let none = Selection {
        round: Some(99),
        ..Selection::default()
    }
    .open(&data);
    let err = none.err().unwrap().to_string();
    assert!(err.contains("2 left out"), "{err}");
}
