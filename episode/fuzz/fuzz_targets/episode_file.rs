//! Any bytes given to the reader, the listing, relabelling and recovery give errors, never
//! panics; a successful recovery or relabel always leaves a file the reader opens.

#![no_main]

use libfuzzer_sys::fuzz_target;
use tandem_episode::{EpisodeFile, ImageKind, LabelEdit, Listing, recover, relabel};

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let file = dir.path().join("fuzz.mcap");
    if std::fs::write(&file, data).is_err() {
        return;
    }
    if let Ok(episode) = EpisodeFile::open(&file) {
        let _ = episode.steps();
        let _ = episode.events();
        let _ = episode.monitor();
        let _ = episode.robot_file();
        let _ = episode.image_near("wrist", ImageKind::Color, 0.5);
        let edit = LabelEdit {
            labeler: "fuzz".into(),
            ..LabelEdit::default()
        };
        if relabel(&file, &edit).is_ok() {
            let reopened = EpisodeFile::open(&file);
            assert!(reopened.is_ok(), "a relabelled file must open: {reopened:?}");
        }
    }
    let _ = Listing::read(dir.path());
    let part = dir.path().join("other.mcap.part");
    if std::fs::write(&part, data).is_err() {
        return;
    }
    if let Ok(recovered) = recover(&part) {
        let reopened = EpisodeFile::open(&recovered.path);
        assert!(reopened.is_ok(), "a recovered file must open: {reopened:?}");
        let _ = reopened.map(|e| e.steps());
    }
});
