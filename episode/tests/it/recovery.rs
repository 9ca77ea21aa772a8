//! Crash recovery, relabelling, listing and damaged files: nothing recorded is lost, nothing
//! panics, every error names the file.

use crate::common;

use std::fs;
use std::path::Path;

use rand::{Rng, SeedableRng};
use tandem_episode::{
    EpisodeFile, EpisodeMessage, ImageKind, LabelEdit, Listing, ListingProblem, QueuedWriter,
    RecoverError, Termination, WriteConfig, recover, recover_folder, relabel, schema::EventKind,
};

const N: u32 = 40;

fn expected_steps() -> Vec<tandem_episode::Step> {
    (0..N).map(|i| common::step(i, N)).collect()
}

#[test]
fn a_part_cut_anywhere_recovers_to_a_prefix_of_its_steps() {
    let source = tempfile::tempdir().expect("tempdir");
    let part = common::write_part(source.path(), "ep", N, 5);
    let bytes = fs::read(&part).expect("read part");
    let expected = expected_steps();
    let mut previous = 0;
    let cuts: Vec<usize> = (0..=64).map(|k| bytes.len() * k / 64).collect();
    for cut in cuts {
        let dir = tempfile::tempdir().expect("tempdir");
        let cut_part = dir.path().join("ep.mcap.part");
        fs::write(&cut_part, &bytes[..cut]).expect("write");
        match recover(&cut_part) {
            Ok(r) => {
                let file = EpisodeFile::open(&r.path).expect("the recovered file opens");
                assert_eq!(file.outcome.termination, Termination::Interrupted);
                assert!(!file.outcome.success);
                assert_eq!(file.info, common::info("ep"), "the episode record is kept");
                let steps = file.steps().expect("steps");
                if !steps.is_empty() {
                    let robot = file
                        .robot_file()
                        .expect("read")
                        .expect("URDF attachment kept");
                    assert_eq!(robot.text, common::URDF);
                }
                assert_eq!(steps[..], expected[..steps.len()], "a prefix, identical");
                assert_eq!(file.outcome.num_steps as usize, steps.len());
                assert!(steps.len() >= previous, "a longer file never recovers less");
                previous = steps.len();
                // The camera streams (H.264, the default) decode to their last whole frame.
                let mut decoded = 0;
                file.for_each_image("wrist", ImageKind::Color, |_| {
                    decoded += 1;
                    std::ops::ControlFlow::Continue(())
                })
                .expect("the recovered H.264 stream decodes");
                assert_eq!(decoded, file.image_count("wrist"), "cut at {cut}");
                assert!(
                    !cut_part.exists(),
                    "the part is removed once the repair is on disk"
                );
            }
            Err(e @ RecoverError::Empty { .. }) => {
                // No step had reached the disk: nothing to keep, and the part goes to the
                // trash so that it never counts as an episode.
                assert!(e.to_string().contains("ep.mcap.part"), "{e}");
                assert_eq!(previous, 0, "only a cut before the first step is empty");
                assert!(!cut_part.exists(), "an empty part leaves the dataset");
            }
            Err(e) => {
                assert!(e.to_string().contains("ep.mcap.part"), "{e}");
                assert!(cut_part.exists(), "a failed recovery leaves the part alone");
                assert!(!dir.path().join("ep.mcap").exists());
            }
        }
    }
    // Syncs happened every 5 steps, so the whole part keeps steps 0..=35.
    assert!(
        previous >= 36,
        "recovered {previous} steps of the whole part"
    );
}

#[test]
fn a_finished_but_unrenamed_part_keeps_its_label_as_a_revision() {
    let dir = tempfile::tempdir().expect("tempdir");
    let finished = common::write_episode(dir.path(), "ep", N, &WriteConfig::default());
    let part = dir.path().join("ep.mcap.part");
    fs::rename(&finished.path, &part).expect("rename");
    let results = recover_folder(dir.path()).expect("folder");
    assert_eq!(results.len(), 1);
    let r = results.into_iter().next().expect("one").expect("recovered");
    let file = EpisodeFile::open(&r.path).expect("open");
    assert_eq!(file.steps().expect("steps"), expected_steps());
    assert_eq!(file.outcome.termination, Termination::Interrupted);
    assert_eq!(file.outcome.revision, 2);
    assert_eq!(file.revisions.len(), 1);
    assert_eq!(file.revisions[0].termination, Termination::Success);
    assert_eq!(file.image_count("wrist"), u64::from(N));
}

#[test]
fn relabelling_keeps_every_earlier_label_and_all_data() {
    let dir = tempfile::tempdir().expect("tempdir");
    let finished = common::write_episode(dir.path(), "ep", N, &WriteConfig::default());
    let first = relabel(
        &finished.path,
        &LabelEdit {
            success: Some(false),
            termination: Some(Termination::Failure),
            failure_reason: Some("dropped".into()),
            labeler: "alice".into(),
        },
    )
    .expect("relabel");
    assert_eq!(
        (first.revision, first.failure_reason.as_str()),
        (2, "dropped")
    );
    let second = relabel(
        &finished.path,
        &LabelEdit {
            failure_reason: Some("missed_grasp".into()),
            labeler: "bob".into(),
            ..LabelEdit::default()
        },
    )
    .expect("relabel again");
    let file = EpisodeFile::open(&finished.path).expect("open");
    assert_eq!(file.outcome, second);
    assert_eq!(
        file.outcome.termination,
        Termination::Failure,
        "unchanged fields stay"
    );
    assert_eq!(file.outcome.num_steps, N);
    let history: Vec<_> = file
        .revisions
        .iter()
        .map(|r| (r.revision, r.labeler.as_str()))
        .collect();
    assert_eq!(history, vec![(1, "task"), (2, "alice")]);
    assert!(file.revisions[0].success);
    assert_eq!(file.steps().expect("steps"), expected_steps());
    assert_eq!(file.info, common::info("ep"));
    let image = file
        .image_near("wrist", ImageKind::Color, 1.0)
        .expect("read")
        .expect("image");
    assert_eq!(image.step, 19);
    let only: Vec<_> = fs::read_dir(dir.path())
        .expect("ls")
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(
        only,
        vec![std::ffi::OsString::from("ep.mcap")],
        "no temporary left"
    );
    let refused = relabel(&finished.path, &LabelEdit::default());
    assert!(refused.is_err(), "a relabel without a labeler is refused");

    // A success that terminates in failure is refused, the file unchanged; one of the two
    // alone brings the other along.
    let contradiction = relabel(
        &finished.path,
        &LabelEdit {
            success: Some(true),
            termination: Some(Termination::Failure),
            labeler: "carol".into(),
            ..LabelEdit::default()
        },
    )
    .expect_err("contradictory")
    .to_string();
    assert!(
        contradiction.contains("outcome success with termination failure"),
        "{contradiction}"
    );
    assert_eq!(
        EpisodeFile::open(&finished.path).expect("open").outcome,
        second
    );
    let success = LabelEdit {
        success: Some(true),
        labeler: "carol".into(),
        ..LabelEdit::default()
    };
    let now = relabel(&finished.path, &success).expect("relabel");
    assert_eq!((now.success, now.termination), (true, Termination::Success));
    let timeout = LabelEdit {
        termination: Some(Termination::Timeout),
        labeler: "carol".into(),
        ..LabelEdit::default()
    };
    let now = relabel(&finished.path, &timeout).expect("relabel");
    assert_eq!(
        (now.success, now.termination),
        (false, Termination::Timeout)
    );
}

#[test]
fn damaged_files_give_errors_never_panics() {
    let dir = tempfile::tempdir().expect("tempdir");
    let finished = common::write_episode(dir.path(), "good", N, &WriteConfig::default());
    let bytes = fs::read(&finished.path).expect("read");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut variants: Vec<(String, Vec<u8>)> = vec![("zero".into(), Vec::new())];
    for k in 1..24 {
        variants.push((format!("cut{k}"), bytes[..bytes.len() * k / 24].to_vec()));
    }
    for k in 0..60 {
        let mut flipped = bytes.clone();
        for _ in 0..1 + k % 4 {
            let at = rng.random_range(0..flipped.len());
            flipped[at] ^= 1 << rng.random_range(0..8);
        }
        variants.push((format!("flip{k}"), flipped));
    }
    let bad_dir = tempfile::tempdir().expect("tempdir");
    for (name, data) in &variants {
        let path = bad_dir.path().join(format!("{name}.mcap"));
        fs::write(&path, data).expect("write");
        exercise_reader(&path);
        let part = bad_dir.path().join(format!("{name}.mcap.part"));
        fs::write(&part, data).expect("write");
        let _ = fs::remove_file(&path);
        if let Err(e) = recover(&part) {
            assert!(e.to_string().contains(name.as_str()), "{e}");
        }
    }
    // One corrupt file in a folder of good ones is one error row.
    let listing_dir = tempfile::tempdir().expect("tempdir");
    for id in ["a", "b", "c"] {
        common::write_episode(listing_dir.path(), id, 5, &WriteConfig::default());
    }
    fs::write(
        listing_dir.path().join("broken.mcap"),
        &bytes[..bytes.len() / 2],
    )
    .expect("write");
    fs::write(listing_dir.path().join("empty.mcap"), b"").expect("write");
    let listing = Listing::read(listing_dir.path()).expect("listing");
    assert_eq!(listing.rows.len(), 5);
    assert_eq!(listing.episodes().count(), 3);
    let errors: Vec<String> = listing
        .rows
        .iter()
        .filter_map(|(_, r)| match r {
            Err(ListingProblem::Unreadable(e)) => Some(e.to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(errors.len(), 2);
    assert!(
        errors.iter().any(|e| e.contains("broken.mcap")),
        "{errors:?}"
    );
    assert!(
        errors.iter().any(|e| e.contains("empty.mcap")),
        "{errors:?}"
    );
    assert_eq!(listing.totals().problems, 2);
}

/// Everything a reader can do with a file; errors are fine, panics are not.
fn exercise_reader(path: &Path) {
    if let Ok(file) = EpisodeFile::open(path) {
        let _ = file.steps();
        let _ = file.events();
        let _ = file.robot_file();
        let _ = file.image_near("wrist", ImageKind::Color, 0.7);
        let _ = file.topics();
    } else if let Err(e) = EpisodeFile::open(path) {
        assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    }
}

#[test]
fn a_full_queue_makes_the_sender_wait_and_is_recorded() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        queue_capacity: 1,
        compression: tandem_episode::ChunkCompression::Zstd,
        ..WriteConfig::default()
    };
    let mut recorder =
        QueuedWriter::start(dir.path(), &common::info("bp"), None, &config).expect("start");
    let n = 60;
    for i in 0..n {
        recorder
            .send(EpisodeMessage::Step(Box::new(common::step_frame(i, n))))
            .expect("send");
        let image = common::noisy_image(i);
        recorder
            .send(EpisodeMessage::Image(Box::new(
                tandem_episode::CameraFrame {
                    camera: "overhead".into(),
                    kind: ImageKind::Color,
                    step: i,
                    t: common::step(i, n).t,
                    image,
                },
            )))
            .expect("send");
    }
    let stats = recorder.stats();
    let finished = recorder
        .finish(common::label(), Default::default())
        .expect("finish");
    assert!(
        stats.backpressure_events > 0,
        "a one-slot queue fills: {stats:?}"
    );
    let file = EpisodeFile::open(&finished.path).expect("open");
    let waits = file
        .events()
        .expect("events")
        .iter()
        .filter(|e| e.kind == EventKind::Backpressure)
        .count() as u64;
    assert_eq!(
        waits, stats.backpressure_events,
        "every wait is in the file"
    );
    assert_eq!(
        file.image_count("overhead"),
        u64::from(n),
        "nothing dropped"
    );
    assert_eq!(file.steps().expect("steps").len(), n as usize);
}

#[test]
fn a_part_with_a_broken_episode_record_is_refused_and_kept() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = common::write_part(dir.path(), "ep", 10, 2);
    let mut bytes = fs::read(&part).expect("read");
    let key = b"app_version";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the key is in the file");
    bytes[at + key.len() - 1] = b'X';
    fs::write(&part, &bytes).expect("write");
    let error = recover(&part).expect_err("refused").to_string();
    assert!(
        error.contains("ep.mcap.part") && error.contains("app_version"),
        "{error}"
    );
    assert_eq!(
        fs::read(&part).expect("read"),
        bytes,
        "the part is left as it was"
    );
    assert!(!dir.path().join("ep.mcap").exists());
}

#[test]
fn a_recovery_interrupted_after_its_rename_finishes_on_the_next_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let part = common::write_part(dir.path(), "ep", 20, 5);
    let copy = fs::read(&part).expect("read");
    let first = recover(&part).expect("recover");
    // As if the process died between the rename and removing the part.
    fs::write(&part, &copy).expect("write");
    let again = recover(&part).expect("the leftover part is recognised");
    assert_eq!(again.path, first.path);
    assert!(!part.exists());
    assert_eq!(
        EpisodeFile::open(&first.path)
            .expect("open")
            .steps()
            .expect("steps")
            .len(),
        first.steps as usize
    );
    // A part next to a finished episode that is not a recovery is never deleted.
    common::write_episode(dir.path(), "done", 3, &WriteConfig::default());
    let stray = dir.path().join("done.mcap.part");
    fs::write(&stray, &copy).expect("write");
    let error = recover(&stray).expect_err("refused").to_string();
    assert!(error.contains("exists too"), "{error}");
    assert!(stray.exists());
}

#[test]
fn a_part_being_recorded_is_left_alone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut recorder = QueuedWriter::start(
        dir.path(),
        &common::info("live"),
        None,
        &WriteConfig::default(),
    )
    .expect("start");
    for i in 0..5 {
        recorder
            .send(EpisodeMessage::Step(Box::new(common::step_frame(i, 5))))
            .expect("send");
    }
    let results = recover_folder(dir.path()).expect("folder");
    assert_eq!(results.len(), 1);
    let error = results
        .into_iter()
        .next()
        .expect("one")
        .expect_err("in use")
        .to_string();
    assert!(
        error.contains("live.mcap.part") && error.contains("still being written"),
        "{error}"
    );
    assert!(Listing::read(dir.path()).expect("listing").rows.len() == 1);
    let finished = recorder
        .finish(common::label(), Default::default())
        .expect("the recording finishes untouched");
    assert_eq!(
        EpisodeFile::open(&finished.path)
            .expect("open")
            .outcome
            .num_steps,
        5
    );
}

#[test]
fn recovery_and_relabel_keep_the_recording_compression() {
    for compression in <tandem_episode::ChunkCompression as strum::IntoEnumIterator>::iter() {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = WriteConfig {
            compression,
            ..WriteConfig::default()
        };
        let finished = common::write_episode(dir.path(), "ep", 10, &config);
        let name = |path: &Path| {
            let file = EpisodeFile::open(path).expect("open");
            file.summary().chunk_indexes[0].compression.clone()
        };
        let original = name(&finished.path);
        relabel(
            &finished.path,
            &LabelEdit {
                labeler: "x".into(),
                ..LabelEdit::default()
            },
        )
        .expect("relabel");
        assert_eq!(
            name(&finished.path),
            original,
            "{compression:?} after relabel"
        );
        let part = dir.path().join("ep.mcap.part");
        fs::rename(&finished.path, &part).expect("rename");
        let recovered = recover(&part).expect("recover");
        assert_eq!(
            name(&recovered.path),
            original,
            "{compression:?} after recovery"
        );
    }
}
