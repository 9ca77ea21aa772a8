//! The episode store against what a sceptical user does to a folder: links, permissions,
//! empty and cut-off files, FIFOs, a broken `dataset.json`, corrupted chunks, copies under
//! other names. Each case failed before its fix.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use std::error::Error as _;
use std::fs;
use std::time::Duration;

use tandem_episode::{
    EpisodeFile, EpisodeWriter, LabelEdit, Listing, ListingProblem, RecoverError, Termination,
    WriteConfig, recover, recover_folder, relabel, trash,
};

const N: u32 = 20;

fn edit(labeler: &str) -> LabelEdit {
    LabelEdit {
        success: Some(false),
        termination: Some(Termination::Failure),
        failure_reason: Some("dropped".into()),
        labeler: labeler.into(),
    }
}

/// Runs `f` on a thread and fails the test if it has not returned within `limit` (a FIFO
/// opened for reading blocks forever).
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("it hung")
}

#[cfg(unix)]
#[test]
fn an_episode_behind_a_link_is_listed_and_relabelled_only_inside_its_dataset() {
    let store = tempfile::tempdir().expect("tempdir");
    let data = tempfile::tempdir().expect("tempdir");
    let real = common::write_episode(store.path(), "real", N, &WriteConfig::default()).path;
    let before = fs::read(&real).expect("read");
    let link = data.path().join("linked.mcap");
    std::os::unix::fs::symlink(&real, &link).expect("symlink");
    let listing = Listing::read(data.path()).expect("listing");
    assert_eq!(listing.totals().episodes, 1, "{:?}", listing.rows);
    assert_eq!(
        listing.files[0].link_target.as_deref(),
        Some(real.as_path())
    );

    // Relabelling through it would rewrite another folder's file: refused, nothing changed.
    let refused = relabel(&link, &edit("tester"))
        .expect_err("a link out of the dataset is not relabelled")
        .to_string();
    assert!(
        refused.contains("linked.mcap") && refused.contains("outside this dataset"),
        "{refused}"
    );
    assert_eq!(
        fs::read(&real).expect("read"),
        before,
        "the target unchanged"
    );

    // A link to an episode of the same folder is followed, and stays a link.
    let alias = store.path().join("alias.mcap");
    std::os::unix::fs::symlink(&real, &alias).expect("symlink");
    relabel(&alias, &edit("tester")).expect("relabel through the link");
    assert!(
        fs::symlink_metadata(&alias)
            .expect("link")
            .file_type()
            .is_symlink(),
        "the link stays a link"
    );
    let target = EpisodeFile::open(&real).expect("the target opens");
    assert_eq!(
        target.outcome.labeler, "tester",
        "the target has the new label"
    );
    assert_eq!(target.revisions.len(), 1);
    let leftovers: Vec<_> = fs::read_dir(store.path())
        .expect("ls")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("relabel") || n.ends_with(".lock"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "no temporary or lock left: {leftovers:?}"
    );
}

#[test]
fn concurrent_changes_wait_for_each_other_and_none_is_lost() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = common::write_episode(dir.path(), "ep", N, &WriteConfig::default()).path;
    let before = EpisodeFile::open(&path).expect("opens");
    let (first, labels_first) = (
        before.outcome.revision,
        before.labels_rule.map(|(_, r)| r).expect("labels"),
    );
    let labelers: Vec<String> = (0..6).map(|i| format!("labeler{i}")).collect();
    // Six relabels, two derivations of the labels and two replay checks at once: each
    // waits for the one before (the old lock made the losers fail, or lost an update).
    std::thread::scope(|scope| {
        for labeler in &labelers {
            let path = &path;
            scope.spawn(move || relabel(path, &edit(labeler)).expect("each relabel lands"));
        }
        for _ in 0..2 {
            let path = &path;
            scope.spawn(move || {
                tandem_episode::derive_labels(path, tandem_episode::LabelRule::default())
                    .expect("each derivation lands")
            });
            scope.spawn(move || {
                tandem_episode::record_replay_check(path, &replay_check())
                    .expect("each replay check lands")
            });
        }
    });
    let episode = EpisodeFile::open(&path).expect("opens");
    let mut seen: Vec<String> = episode
        .revisions
        .iter()
        .chain(std::iter::once(&episode.outcome))
        .map(|o| o.labeler.clone())
        .filter(|l| l.starts_with("labeler"))
        .collect();
    seen.sort();
    assert_eq!(seen, labelers, "every relabel is in the history");
    assert_eq!(
        episode.outcome.revision,
        first + labelers.len() as u32,
        "one revision each"
    );
    assert_eq!(
        episode.labels_rule.map(|(_, r)| r),
        Some(labels_first + labelers.len() as u32 + 2),
        "a labels revision per relabel and derivation, none per replay check"
    );
    assert!(episode.replay_check.is_some());
    let leftovers: Vec<_> = fs::read_dir(dir.path())
        .expect("ls")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "ep.mcap")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

fn replay_check() -> tandem_episode::ReplayCheck {
    tandem_episode::ReplayCheck {
        steps: N,
        max_position_error_m: 0.0,
        max_angle_error_rad: 0.0,
        worst_step: 0,
        passed: true,
        tolerance_m: 1e-3,
        tolerance_rad: 1e-3,
    }
}

#[test]
fn a_replay_check_record_is_no_new_labels_revision() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = common::write_episode(dir.path(), "ep", N, &WriteConfig::default()).path;
    let before = EpisodeFile::open(&path).expect("opens").labels_rule;
    tandem_episode::record_replay_check(&path, &replay_check()).expect("recorded");
    let after = EpisodeFile::open(&path).expect("opens");
    assert_eq!(after.labels_rule, before, "the labels' revision unchanged");
    assert!(after.replay_check.is_some());
}

#[cfg(unix)]
#[test]
fn a_relabel_keeps_the_files_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("tempdir");
    for mode in [0o600, 0o640, 0o444] {
        let path = common::write_episode(
            dir.path(),
            &format!("m{mode:o}"),
            N,
            &WriteConfig::default(),
        )
        .path;
        fs::set_permissions(&path, fs::Permissions::from_mode(mode)).expect("chmod");
        relabel(&path, &edit("tester")).expect("relabel");
        let now = fs::metadata(&path).expect("stat").permissions().mode() & 0o777;
        assert_eq!(now, mode, "mode {mode:o} became {now:o}");
    }
}

#[test]
fn parts_from_which_no_step_can_be_read_go_to_the_trash_never_deleted() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The disk filled just as an episode started: an empty part.
    let empty = dir.path().join("empty.mcap.part");
    fs::write(&empty, b"").expect("write");
    // Killed within the first second: the header and the episode record, no step.
    let writer = EpisodeWriter::create(
        dir.path(),
        &common::info("early"),
        Some(&common::robot()),
        &WriteConfig::default(),
    )
    .expect("create");
    let early = writer.part_path().to_path_buf();
    writer.abandon();
    // Cut inside the MCAP header.
    let cut = dir.path().join("cut.mcap.part");
    fs::write(&cut, &fs::read(&early).expect("read")[..12]).expect("write");
    // Not episodes at all: a README renamed, random bytes.
    let readme = dir.path().join("readme.mcap.part");
    fs::write(&readme, b"# My notes\nkeep these\n").expect("write");
    let noise = dir.path().join("noise.mcap.part");
    let random: Vec<u8> = (0..100_000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    fs::write(&noise, &random).expect("write");
    let before: Vec<(String, Vec<u8>)> = [&empty, &early, &cut, &readme, &noise]
        .iter()
        .map(|p| {
            let name = p.file_name().expect("name").to_string_lossy().into_owned();
            (name, fs::read(p).expect("read"))
        })
        .collect();

    let results = recover_folder(dir.path()).expect("recover");
    assert_eq!(results.len(), 5);
    for result in &results {
        let Err(e @ RecoverError::Empty { trashed, .. }) = result else {
            panic!("{result:?}");
        };
        assert!(e.to_string().contains("moved to"), "{e}");
        assert!(trashed.starts_with(trash::trash_dir(dir.path())), "{e}");
    }
    // Out of the dataset, in its trash with every byte.
    for (name, bytes) in &before {
        assert!(!dir.path().join(name).exists(), "{name} left the dataset");
        let trashed = trash::trash_dir(dir.path()).join(name);
        assert_eq!(&fs::read(&trashed).expect("in the trash"), bytes, "{name}");
    }
    let listing = Listing::read(dir.path()).expect("listing");
    assert!(
        listing.rows.is_empty(),
        "nothing counts: {:?}",
        listing.rows
    );
}

#[test]
fn a_cut_off_finished_episode_is_repaired_beside_itself() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        chunk_size: 8 << 10,
        ..WriteConfig::default()
    };
    let whole = common::write_episode(dir.path(), "ep", N, &config).path;
    assert!(matches!(recover(&whole), Err(RecoverError::Whole { .. })));
    let bytes = fs::read(&whole).expect("read");
    let cut = dir.path().join("copy.mcap");
    fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let opened = EpisodeFile::open(&cut).expect_err("a cut copy does not open");
    assert!(opened.to_string().contains("copy.mcap"), "{opened}");

    let recovery = recover(&cut).expect("recover a damaged finished file");
    assert_eq!(recovery.path, dir.path().join("copy.recovered.mcap"));
    assert!(cut.exists(), "the damaged original is kept");
    let repaired = EpisodeFile::open(&recovery.path).expect("the repaired copy opens");
    assert_eq!(repaired.outcome.termination, Termination::Interrupted);
    assert!(
        recovery.steps > 0 && recovery.steps < N,
        "{} steps",
        recovery.steps
    );
}

#[cfg(unix)]
#[test]
fn a_fifo_named_like_an_episode_is_refused_not_waited_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = dir.path().join("x.mcap");
    let c = std::ffi::CString::new(fifo.to_string_lossy().as_bytes()).expect("path");
    // SAFETY: mkfifo with a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo");
    let limit = Duration::from_secs(5);
    let path = fifo.clone();
    let opened = within(limit, move || {
        EpisodeFile::open(&path)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    let message = opened.expect_err("refused");
    assert!(message.contains("not a regular file (a FIFO)"), "{message}");
    let path = fifo.clone();
    let relabelled = within(limit, move || {
        relabel(&path, &edit("tester"))
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    assert!(relabelled.expect_err("refused").contains("FIFO"));
    let path = fifo.clone();
    let recovered = within(limit, move || {
        recover(&path).map(|_| ()).map_err(|e| e.to_string())
    });
    assert!(recovered.expect_err("refused").contains("FIFO"));
    let listing = Listing::read(dir.path()).expect("listing");
    assert!(matches!(
        listing.rows[0].1,
        Err(ListingProblem::NotAFile(_))
    ));
}

#[test]
fn a_broken_dataset_json_does_not_hide_the_episodes() {
    let dir = tempfile::tempdir().expect("tempdir");
    common::write_episode(dir.path(), "ep", N, &WriteConfig::default());
    fs::write(dir.path().join("dataset.json"), "{ not json").expect("write");
    let listing = Listing::read(dir.path()).expect("listing");
    assert_eq!(listing.totals().episodes, 1);
    let problem = listing
        .description
        .expect_err("the description is a problem");
    assert!(problem.to_string().contains("dataset.json"), "{problem}");
}

#[test]
fn verifying_finds_a_corrupted_chunk_the_summary_does_not_show() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        chunk_size: 8 << 10,
        ..WriteConfig::default()
    };
    let path = common::write_episode(dir.path(), "ep", 40, &config).path;
    let mut bytes = fs::read(&path).expect("read");
    // Flip bytes inside the data section, well before the summary.
    let at = bytes.len() / 3;
    for b in &mut bytes[at..at + 64] {
        *b ^= 0x5a;
    }
    fs::write(&path, bytes).expect("write");
    let mut listing = Listing::read(dir.path()).expect("listing");
    assert_eq!(listing.totals().episodes, 1, "the summary alone reads fine");
    let mut calls = 0;
    listing.verify(|_, _| calls += 1);
    assert_eq!(calls, 1);
    let verdict = listing.verified[0].clone().expect("checked");
    assert!(verdict.is_err(), "the corruption is found: {verdict:?}");
}

#[test]
fn copies_under_other_names_are_flagged_as_duplicates() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = common::write_episode(dir.path(), "ep", N, &WriteConfig::default()).path;
    fs::copy(&path, dir.path().join("ep-copy.mcap")).expect("copy");
    let listing = Listing::read(dir.path()).expect("listing");
    assert_eq!(listing.rows.len(), 2);
    assert!(listing.duplicate_ids.contains("ep"));
}

#[test]
fn errors_name_each_cause_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.mcap");
    fs::write(&bad, b"not an mcap file at all, just some bytes").expect("write");
    let error = EpisodeFile::open(&bad).expect_err("refused");
    let mut chain = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        chain.push_str(&format!(": {cause}"));
        source = cause.source();
    }
    let parts: Vec<&str> = chain.split(": ").collect();
    let unique: std::collections::BTreeSet<&str> = parts.iter().copied().collect();
    assert_eq!(unique.len(), parts.len(), "a cause repeats: {chain}");
    assert!(
        chain.contains("bad.mcap") && chain.contains("not a valid MCAP file"),
        "{chain}"
    );

    // A write error: the OS's message once, with the file.
    let missing = dir.path().join("no").join("such");
    fs::write(dir.path().join("no"), b"a file where a folder is wanted").expect("write");
    let error = EpisodeWriter::create(&missing, &common::info("x"), None, &WriteConfig::default())
        .err()
        .expect("refused");
    assert!(
        error.source().is_none(),
        "{error}: the cause is in the message only"
    );
}

#[test]
fn a_changed_digit_in_an_uncompressed_chunk_is_refused_by_every_reader_and_repaired() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        compression: tandem_episode::ChunkCompression::None,
        chunk_size: 8 << 10,
        ..WriteConfig::default()
    };
    let path = common::write_episode(dir.path(), "ep", 40, &config).path;
    let mut bytes = fs::read(&path).expect("read");
    // One digit of a step's `t` ("t":0.35 → 0.95): the JSON still decodes, only the
    // chunk's CRC tells.
    let at = bytes
        .windows(8)
        .position(|w| w == b"\"t\":0.35")
        .expect("step 6 is in the file")
        + 6;
    bytes[at] = b'9';
    fs::write(&path, bytes).expect("write");

    let episode = EpisodeFile::open(&path).expect("the summary reads fine");
    for (what, read) in [
        ("steps", episode.steps().map(|s| s.len())),
        ("events", episode.events().map(|e| e.len())),
        ("labels", episode.labels().map(|l| l.len())),
    ] {
        let error = read.expect_err(what).to_string();
        assert!(
            error.contains("ep.mcap") && error.contains("CRC"),
            "{what}: {error}"
        );
    }
    EpisodeFile::verify(&path).expect_err("verify calls it damaged");

    // `recover FILE` repairs it beside itself up to the damaged chunk, instead of calling it
    // whole.
    let recovery = recover(&path).expect("a damaged finished file is repaired");
    assert_eq!(recovery.path, dir.path().join("ep.recovered.mcap"));
    let repaired = EpisodeFile::open(&recovery.path).expect("the repair opens");
    let steps = repaired.steps().expect("its steps read");
    assert!(
        !steps.is_empty() && steps.len() < 40 && steps.iter().all(|s| s.step < 6),
        "{} steps, the changed one not among them",
        steps.len()
    );
    EpisodeFile::verify(&recovery.path).expect("the repair is whole");
}
