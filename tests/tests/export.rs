//! `tandem export lerobot` through the library: what a trainer relies on of the dataset's
//! bytes and of a failed export. (CI reads the dataset back with pyarrow, HF datasets and
//! PyPI `av`: `tests/python/check_lerobot.py`.)

#![expect(
    clippy::unwrap_used,
    reason = "the helpers stop at the first thing that is not as it should be"
)]

use std::fs;
use std::path::{Path, PathBuf};

use tandem_episode::EpisodeFile;
use tandem_export::lerobot::{LerobotOptions, export};
use tandem_export::select::Selection;
use tandem_export::video::VideoSettings;
use tandem_protocols::camera_feed::TestPatternFeed;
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

fn recorded(dir: &Path) -> Vec<PathBuf> {
    let demo = record_with_cameras(
        dir,
        TaskKind::Lift,
        ProtocolKind::Demo,
        3,
        Some(Box::new(TestPatternFeed)),
    );
    let hg = record_with_cameras(
        dir,
        TaskKind::Lift,
        ProtocolKind::HgDagger,
        4,
        Some(Box::new(TestPatternFeed)),
    );
    vec![demo.file.path, hg.file.path]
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
