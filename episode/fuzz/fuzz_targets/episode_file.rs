//! Any bytes given to the reader, the verifier, the listing, relabelling, deriving labels
//! and recovery (of a part, and of a damaged finished file) give errors, never panics; a
//! successful recovery, relabel or derivation always leaves a file the reader opens, with a
//! label for every step.

#![no_main]

use libfuzzer_sys::fuzz_target;
use tandem_episode::{
    EpisodeFile, ImageKind, LabelEdit, LabelRule, Listing, derive_labels, recover, relabel,
};

/// A rewritten file opens and labels every step.
fn check_rewritten(path: &std::path::Path, what: &str) {
    let reopened = EpisodeFile::open(path);
    assert!(reopened.is_ok(), "a {what} file must open: {reopened:?}");
    if let Ok(episode) = reopened
        && let (Ok(steps), Ok(labels)) = (episode.steps(), episode.labels())
    {
        assert_eq!(steps.len(), labels.len(), "a {what} file labels every step");
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let file = dir.path().join("fuzz.mcap");
    if std::fs::write(&file, data).is_err() {
        return;
    }
    let _ = EpisodeFile::verify(&file);
    if let Ok(episode) = EpisodeFile::open(&file) {
        let _ = episode.steps();
        let _ = episode.labels();
        let _ = episode.events();
        let _ = episode.monitor();
        let _ = episode.robot_file();
        let _ = episode.image_near("wrist", ImageKind::Color, 0.5);
        let edit = LabelEdit {
            labeler: "fuzz".into(),
            ..LabelEdit::default()
        };
        if relabel(&file, &edit).is_ok() {
            check_rewritten(&file, "relabelled");
        }
        let rule = LabelRule {
            pre_intervention_steps: u32::from(data.first().copied().unwrap_or(0)),
        };
        if derive_labels(&file, rule).is_ok() {
            check_rewritten(&file, "relabelled");
        }
    } else if let Ok(repaired) = recover(&file) {
        check_rewritten(&repaired.path, "repaired");
    }
    if let Ok(mut listing) = Listing::read(dir.path()) {
        listing.verify(|_, _| {});
        let _ = listing.totals();
    }
    let part = dir.path().join("other.mcap.part");
    if std::fs::write(&part, data).is_err() {
        return;
    }
    if let Ok(recovered) = recover(&part) {
        check_rewritten(&recovered.path, "recovered");
    }
});
