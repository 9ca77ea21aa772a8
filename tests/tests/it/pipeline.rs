//! The recording pipeline across the crates: episodes recorded through the step engine are
//! listed, relabelled and their labels derived again without losing anything; a process
//! killed (SIGKILL) mid-recording leaves a part that recovery turns into an episode.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use tandem_episode::{
    EpisodeFile, LabelEdit, LabelRule, Listing, StepClass, Termination, WriteConfig, derive_labels,
    recover_folder, relabel,
};
use tandem_protocols::protocol::ProtocolKind;
use tandem_protocols::recorder::EpisodeRecorder;
use tandem_session::dataset::Dataset;
use tandem_session::headless::run_episode;
use tandem_sim::task::TaskKind;

/// Where the child process records (set only in the child).
const CHILD_DIR: &str = "TANDEM_TEST_CHILD_DIR";

#[test]
fn recorded_episodes_are_listed_relabelled_and_relabelled_again() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = tests::record(dir.path(), TaskKind::Lift, ProtocolKind::HgDagger, 2);
    let second = tests::record(dir.path(), TaskKind::Lift, ProtocolKind::Demo, 3);
    let listing = Listing::read(dir.path()).expect("listing");
    assert_eq!(listing.rows.len(), 2);
    let totals = listing.totals();
    assert_eq!(totals.episodes, 2);
    assert_eq!(
        totals.interventions,
        u64::from(first.file.outcome.num_interventions)
    );

    // Relabel the corrected episode a failure: the label is a new revision, the steps'
    // classes follow it (its last steps become failure), nothing else changes.
    let before = EpisodeFile::open(&first.file.path).expect("opens");
    let steps_before = before.steps().expect("steps");
    let outcome = relabel(
        &first.file.path,
        &LabelEdit {
            success: Some(false),
            termination: Some(Termination::Failure),
            failure_reason: Some("dropped".into()),
            labeler: "tester".into(),
        },
    )
    .expect("relabel");
    assert_eq!(outcome.revision, 2);
    let after = EpisodeFile::open(&first.file.path).expect("opens");
    assert_eq!(after.revisions.len(), 1, "the old label is kept");
    assert!(after.revisions[0].success);
    assert_eq!(after.steps().expect("steps"), steps_before);
    assert_eq!(
        after.outcome.checks, before.outcome.checks,
        "checks survive"
    );
    let labels = after.labels().expect("labels");
    let last_policy = labels
        .iter()
        .rev()
        .zip(steps_before.iter().rev())
        .find(|(_, s)| !s.intervention)
        .map(|(l, _)| l.class);
    assert_eq!(last_policy, Some(StepClass::Failure));
    assert_eq!(after.labels_rule.map(|(_, r)| r), Some(2));

    // Derive the labels again with a longer window: more failure steps, same outcome.
    let count = |file: &EpisodeFile| {
        file.labels()
            .expect("labels")
            .iter()
            .filter(|l| l.class == StepClass::Failure)
            .count()
    };
    let short = count(&after);
    derive_labels(
        &first.file.path,
        LabelRule {
            pre_intervention_steps: 40,
        },
    )
    .expect("derive");
    let longer = EpisodeFile::open(&first.file.path).expect("opens");
    assert!(count(&longer) > short, "{} > {short}", count(&longer));
    assert_eq!(longer.outcome, after.outcome);
    assert_eq!(
        longer.labels_rule,
        Some((
            LabelRule {
                pre_intervention_steps: 40
            },
            3
        ))
    );
    // The plain demo is untouched by all this.
    let demo = EpisodeFile::open(&second.file.path).expect("opens");
    assert_eq!(demo.outcome.revision, 1);
}

/// Not a test of its own: the child process of the kill test records an HG-DAgger episode
/// into `$TANDEM_TEST_CHILD_DIR`, marking each recorded step, until it is killed.
#[test]
#[ignore = "run by killed_mid_recording_the_episode_comes_back_from_its_part"]
fn child_records_until_killed() {
    let Some(dir) = std::env::var_os(CHILD_DIR).map(PathBuf::from) else {
        return;
    };
    let (dataset, _) = Dataset::open(&dir, "lift", "hg_dagger").expect("dataset");
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::HgDagger, 5);
    let info = dataset.episode_info(&engine, Vec::new());
    let config = WriteConfig {
        sync_interval: Duration::from_millis(100),
        ..WriteConfig::default()
    };
    let mut recorder =
        EpisodeRecorder::start(&dir, &info, engine.env(), &[], &config).expect("start");
    let marker = dir.join("steps");
    run_episode(&mut engine, Some(&mut recorder), |_, record| {
        // Written beside and renamed over, so the parent never reads a half-written count.
        let next = marker.with_extension("next");
        if std::fs::write(&next, record.step.to_string()).is_ok() {
            let _ = std::fs::rename(&next, &marker);
        }
        // Slow enough for the parent to kill it mid-episode.
        std::thread::sleep(Duration::from_millis(5));
    })
    .expect("run");
    // Finished before the kill: keep waiting for it.
    std::thread::sleep(Duration::from_secs(60));
}

fn steps_marked(dir: &Path) -> u32 {
    std::fs::read_to_string(dir.join("steps"))
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0)
}

#[test]
fn killed_mid_recording_the_episode_comes_back_from_its_part() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The child's name as the test harness knows it: its path below the test crate.
    let module = module_path!().split_once("::").map_or("", |(_, m)| m);
    let child_test = format!("{module}::child_records_until_killed");
    let mut child = Command::new(std::env::current_exe().expect("this test binary"))
        .args(["--exact", &child_test, "--ignored", "--nocapture"])
        .env(CHILD_DIR, dir.path())
        .spawn()
        .expect("start the child");
    let started = Instant::now();
    while steps_marked(dir.path()) < 60 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the child did not record"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // SIGKILL: no destructor, no flush, no finish.
    child.kill().expect("kill");
    child.wait().expect("reap");
    let marked = steps_marked(dir.path());
    let recovered = recover_folder(dir.path()).expect("recover");
    assert_eq!(recovered.len(), 1);
    let recovery = recovered
        .into_iter()
        .next()
        .expect("one")
        .expect("recovered");
    // Synced every 100 ms at 5+ ms a step: at most a few dozen steps are lost.
    assert!(
        recovery.steps + 40 >= marked && recovery.steps <= marked + 1,
        "recovered {} of {marked} steps",
        recovery.steps
    );
    let file = EpisodeFile::open(&recovery.path).expect("the recovered episode opens");
    assert_eq!(file.outcome.termination, Termination::Interrupted);
    assert_eq!(file.info.protocol, "hg_dagger");
    let steps = file.steps().expect("steps");
    assert_eq!(steps.len() as u32, recovery.steps);
    assert!(steps.windows(2).all(|w| w[1].step == w[0].step + 1));
    assert_eq!(file.labels().expect("labels").len(), steps.len());
    let listing = Listing::read(dir.path()).expect("listing");
    assert_eq!(listing.totals().episodes, 1);
}
