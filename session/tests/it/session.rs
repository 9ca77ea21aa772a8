//! The operator session without a window: record, review, keep or discard, seeds, refusals,
//! unattended collection, rewinding in practice and a paused operator, stepped directly (no thread).

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};

use tandem_command::TeleopCommand;
use tandem_episode::{ActionSource, EpisodeFile, EventKind, Label, Termination, WriteConfig};
use tandem_protocols::camera_feed::TestPatternFeed;
use tandem_protocols::engine::Engine;
use tandem_protocols::operator::{
    ExpertOperator, Operator, OperatorAction, OperatorContext, Operators,
};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::dataset::Dataset;
use tandem_session::{Session, SessionRequest, SessionState};
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::ExpertConfig;
use tandem_sim::task::TaskKind;

fn env(seed: u64) -> Env {
    Env::new(EnvConfig::new(TaskKind::Lift, seed)).expect("lift builds")
}

/// A demo session of the lift task driven by the expert, with test-pattern cameras.
fn session(dir: &Path, seed: u64) -> Session {
    let env = env(seed);
    let operator = ExpertOperator::new(&env, ExpertConfig::default()).expect("expert");
    let operators = Operators {
        policy: Some(Box::new(operator)),
        human: None,
    };
    let engine = Engine::new(env, ProtocolKind::Demo.build(), operators)
        .with_cameras(Some(Box::new(TestPatternFeed)));
    let (dataset, _) = Dataset::open(&dir.join("data"), "lift", "demo").expect("dataset");
    Session::new(engine, dataset, WriteConfig::default())
}

/// A person holding still at the devices, and no policy.
fn human(still: StillHuman) -> Operators {
    Operators {
        policy: None,
        human: Some(Box::new(still)),
    }
}

/// Steps until `done` holds, at most `limit` steps.
fn step_until(session: &mut Session, limit: u32, done: impl Fn(&Session) -> bool) {
    for _ in 0..limit {
        if done(session) {
            return;
        }
        session.step();
    }
    assert!(
        done(session),
        "not reached in {limit} steps: {:?}",
        session.state()
    );
}

fn review_part(session: &Session) -> PathBuf {
    match session.state() {
        SessionState::Review { part, .. } => part.clone(),
        other => panic!("not in review: {other:?}"),
    }
}

/// Stops the recording and keeps it as aborted by "tester"; the first saved episode.
fn stop_and_keep_aborted(session: &mut Session) -> EpisodeFile {
    session.handle(SessionRequest::StopRecording);
    let part = review_part(session);
    session.handle(SessionRequest::Keep {
        part,
        label: Label {
            success: false,
            termination: Termination::Abort,
            failure_reason: String::new(),
            labeler: "tester".into(),
        },
    });
    EpisodeFile::open(&session.saved()[0].path).expect("the kept episode opens")
}

fn episodes(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("data"))
        .expect("dataset folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

#[test]
fn an_episode_the_task_ends_is_reviewed_with_its_suggested_label_and_kept() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 3);
    // Practice a little first: the recording still starts from a reset of this seed.
    for _ in 0..5 {
        session.step();
    }
    session.handle(SessionRequest::StartRecording);
    assert!(matches!(session.state(), SessionState::Recording { .. }));
    step_until(&mut session, 400, |s| {
        matches!(s.state(), SessionState::Review { .. })
    });
    let SessionState::Review {
        suggested, steps, ..
    } = session.state().clone()
    else {
        unreachable!()
    };
    assert!(
        suggested.success,
        "the expert lifts the cube: {suggested:?}"
    );
    // A Keep naming another part does nothing.
    session.handle(SessionRequest::Keep {
        part: dir.path().join("other.mcap.part"),
        label: suggested.clone(),
    });
    assert!(matches!(session.state(), SessionState::Review { .. }));
    let part = review_part(&session);
    session.handle(SessionRequest::Keep {
        part,
        label: suggested,
    });
    assert_eq!(session.saved().len(), 1);
    assert_eq!(
        session.env().config().seed,
        4,
        "the next episode gets the next seed"
    );

    let file = EpisodeFile::open(&session.saved()[0].path).expect("the episode opens");
    assert_eq!(file.info.seed, 3);
    assert_eq!(file.info.protocol, "demo");
    assert_eq!(file.info.operator, "expert");
    assert!(file.outcome.success);
    let recorded = file.steps().expect("steps");
    assert_eq!(recorded.len() as u32, steps);
    assert_eq!(recorded[0].step, 0, "each episode starts at step 0");
    assert!(recorded.windows(2).all(|w| w[1].step == w[0].step + 1));
    assert!(
        recorded
            .iter()
            .all(|s| s.action_source == ActionSource::Policy)
    );
    assert_eq!(recorded.iter().filter(|s| s.reward > 0.0).count(), 1);
    for camera in ["overhead", "wrist"] {
        assert_eq!(file.image_count(camera), steps as u64, "{camera}");
    }
}

#[test]
fn a_stopped_recording_suggests_abort_and_a_discarded_one_goes_to_the_trash() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 0);
    session.handle(SessionRequest::ToggleRecording);
    for _ in 0..10 {
        session.step();
    }
    // Changing the task or resetting mid-recording is refused.
    assert!(
        session
            .replace(env(9), ProtocolKind::Demo.build(), human(IDLE))
            .is_err()
    );
    session.handle(SessionRequest::Reset(Some(9)));
    assert!(matches!(
        session.state(),
        SessionState::Recording { steps: 10, .. }
    ));

    session.handle(SessionRequest::ToggleRecording);
    let SessionState::Review { suggested, .. } = session.state().clone() else {
        panic!("not in review");
    };
    assert_eq!(suggested.termination.name(), "abort");
    let part = review_part(&session);
    assert!(part.exists());
    // Nothing steps during review.
    let at = session.env().step_index();
    session.step();
    assert_eq!(session.env().step_index(), at);
    session.handle(SessionRequest::Discard { part: part.clone() });
    assert!(!part.exists(), "the part left the dataset");
    assert!(episodes(dir.path()).is_empty());
    // Kept in the trash, never deleted, as a finished episode labelled discarded (the trash
    // holds no part files).
    let trashed = tandem_episode::trash::trashed(&dir.path().join("data"));
    let finished = part.with_extension("").with_extension("mcap");
    assert_eq!(
        trashed.iter().map(|p| p.file_name()).collect::<Vec<_>>(),
        vec![finished.file_name()],
    );
    let discarded = EpisodeFile::open(&trashed[0]).expect("the discarded episode opens");
    assert_eq!(discarded.outcome.failure_reason, tandem_episode::DISCARDED);
    assert_eq!(discarded.outcome.termination.name(), "abort");
    assert_eq!(discarded.outcome.num_steps, 10);
    assert!(matches!(session.state(), SessionState::Practice));

    // Kept instead, the stop is an event in the file.
    session.handle(SessionRequest::StartRecording);
    for _ in 0..5 {
        session.step();
    }
    let file = stop_and_keep_aborted(&mut session);
    assert_eq!(file.outcome.labeler, "tester");
    let events = file.events().expect("events");
    assert!(events.iter().any(|e| e.kind == EventKind::OperatorStop));
    // The kept episode's determinism check runs beside the session and is said, and its
    // result is in the file.
    let started = std::time::Instant::now();
    let said = loop {
        session.step();
        if let Some(n) = session
            .take_notices()
            .into_iter()
            .find(|n| n.text.contains("replay"))
        {
            break n;
        }
        assert!(started.elapsed().as_secs() < 60, "no replay check reported");
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    assert!(
        !said.error && said.text.contains("replays exactly"),
        "{}",
        said.text
    );
    let checked = EpisodeFile::open(&session.saved()[0].path).expect("opens");
    assert!(checked.replay_check.is_some_and(|c| c.passed));
    assert_eq!(checked.outcome, file.outcome, "the label is untouched");
}

#[test]
fn unattended_collection_records_consecutive_seeds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 10);
    session.set_unattended(true);
    session.handle(SessionRequest::StartRecording);
    step_until(&mut session, 1200, |s| s.saved().len() >= 3);
    let seeds: Vec<u64> = session
        .saved()
        .iter()
        .map(|f| EpisodeFile::open(&f.path).expect("opens").info.seed)
        .collect();
    assert_eq!(seeds, [10, 11, 12]);
    assert!(matches!(session.state(), SessionState::Recording { .. }));
}

#[test]
fn unattended_collection_with_a_limit_starts_no_take_after_the_last() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 10);
    session.set_unattended(true);
    session.set_episode_limit(Some(2));
    session.handle(SessionRequest::StartRecording);
    step_until(&mut session, 1200, |s| s.saved().len() >= 2);
    for _ in 0..20 {
        session.step();
    }
    assert_eq!(session.saved().len(), 2);
    // Nothing open for an exit to leave behind as a part file.
    assert!(!session.has_episode_open(), "{:?}", session.state());
    let parts: Vec<_> = std::fs::read_dir(dir.path().join("data"))
        .expect("the dataset")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".mcap.part"))
        .collect();
    assert!(parts.is_empty(), "{parts:?}");
}

/// A human operator holding still: at the keyboard, or with an unplugged gamepad (which
/// pauses the episode).
struct StillHuman {
    unplugged: bool,
}

/// Holds still at the keyboard.
const IDLE: StillHuman = StillHuman { unplugged: false };
/// Its gamepad is unplugged.
const UNPLUGGED: StillHuman = StillHuman { unplugged: true };

impl Operator for StillHuman {
    fn name(&self) -> String {
        if self.unplugged {
            "gamepad"
        } else {
            "keyboard"
        }
        .into()
    }
    fn act(&mut self, _context: &OperatorContext) -> OperatorAction {
        OperatorAction {
            command: TeleopCommand::idle(),
            held: self.unplugged.then(|| "device disconnected".into()),
            pause: self.unplugged,
            ..OperatorAction::default()
        }
    }
    fn reset(&mut self, _env: &Env) {}
}

#[test]
fn an_unplugged_device_pauses_the_recording_and_nothing_is_written_meanwhile() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 0);
    session.set_operators(human(IDLE));
    session.handle(SessionRequest::StartRecording);
    for _ in 0..4 {
        session.step();
    }
    session.set_operators(human(UNPLUGGED));
    for _ in 0..20 {
        session.step();
    }
    assert_eq!(session.env().step_index(), 4, "paused: no step taken");
    assert!(session.engine().last_step().paused.is_some());
    session.set_operators(human(IDLE));
    for _ in 0..3 {
        session.step();
    }
    let file = stop_and_keep_aborted(&mut session);
    assert_eq!(file.steps().expect("steps").len(), 7);
    assert_eq!(file.info.operator, "keyboard");
}

#[test]
fn rewind_in_practice_puts_the_world_back() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 0);
    for _ in 0..60 {
        session.step();
    }
    assert_eq!(session.env().step_index(), 60);
    let at_20 = {
        // What the world looked like at step 20 in a fresh run of the same seed.
        let mut again = self::session(dir.path(), 0);
        for _ in 0..20 {
            again.step();
        }
        again.env().tcp_pose()
    };
    // Two seconds at 20 Hz: back to step 20, exactly where the world was.
    session.handle(SessionRequest::Rewind(2.0));
    assert_eq!(session.env().step_index(), 20);
    assert_eq!(session.env().tcp_pose(), at_20);
    assert!(
        session
            .take_notices()
            .iter()
            .any(|n| n.text.contains("rewound 2.0 s to step 20")),
    );
    // The drive goes on from there.
    session.step();
    assert_eq!(session.env().step_index(), 21);
    // Further back than the history: to its oldest moment.
    session.handle(SessionRequest::Rewind(60.0));
    assert_eq!(session.env().step_index(), 1);
}

#[test]
fn practice_that_runs_out_of_steps_starts_again_and_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut session = session(dir.path(), 3);
    session.set_operators(human(IDLE));
    let limit = session.env().max_steps();
    for _ in 0..limit {
        session.step();
    }
    // Not left at "Episode over: timeout": the scene is back at its reset, same seed.
    assert!(
        matches!(session.state(), SessionState::Practice),
        "{:?}",
        session.state()
    );
    assert_eq!(session.env().step_index(), 0);
    assert_eq!(session.env().config().seed, 3);
    assert!(
        session
            .take_notices()
            .iter()
            .any(|n| n.text.contains("practice ran its") && !n.error)
    );
    // A recording is not cut short that way: it ends in review.
    session.handle(SessionRequest::StartRecording);
    step_until(&mut session, limit + 5, |s| {
        matches!(s.state(), SessionState::Review { .. })
    });
    assert!(
        episodes(dir.path()).is_empty(),
        "nothing kept without a keep"
    );
}

#[test]
fn a_dataset_declaring_another_task_is_said_and_the_episodes_still_go_in() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    let (dataset, _) = Dataset::open(&data, "door", "vbt").expect("dataset");
    assert_eq!(
        dataset.declared_task, None,
        "it declares what it was created for"
    );
    // Opened again for lift demos: said, not refused; another protocol alone is not (a
    // DAgger dataset holds demos and corrections).
    let (dataset, _) = Dataset::open(&data, "lift", "demo").expect("dataset");
    assert_eq!(dataset.declared_task.as_deref(), Some("door"));
    let (dataset, _) = Dataset::open(&data, "door", "hg_dagger").expect("dataset");
    assert_eq!(dataset.declared_task, None);
    let spec = tandem_session::SessionSpec {
        task: TaskKind::Lift,
        dataset: data,
        ..tandem_session::SessionSpec::default()
    };
    let (_, notices) = spec.open_dataset().expect("opens");
    assert!(
        notices
            .iter()
            .any(|n| n.text.contains("declares the door task") && n.text.contains("lift")),
        "{notices:?}"
    );
}

/// The files of the dataset folder (and its trash) whose names end in `suffix`.
fn files_ending(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    [dir.join("data"), dir.join("data").join(".trash")]
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(suffix))
        .collect()
}

#[test]
fn closing_finishes_an_open_take_as_abort_and_waits_for_the_checks() {
    for in_review in [false, true] {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut session = session(dir.path(), 12);
        // A kept episode, whose determinism check (a rewrite beside it) is still running.
        session.handle(SessionRequest::StartRecording);
        step_until(
            &mut session,
            40,
            |s| matches!(s.state(), SessionState::Recording { steps, .. } if steps >= 30),
        );
        stop_and_keep_aborted(&mut session);
        // The next take, open when the session closes.
        session.handle(SessionRequest::StartRecording);
        step_until(
            &mut session,
            40,
            |s| matches!(s.state(), SessionState::Recording { steps, .. } if steps >= 20),
        );
        if in_review {
            session.handle(SessionRequest::StopRecording);
        }
        session.close();

        assert!(!session.has_episode_open(), "{:?}", session.state());
        assert_eq!(session.saved().len(), 2);
        let closed = EpisodeFile::open(&session.saved()[1].path).expect("the closed take opens");
        assert_eq!(closed.outcome.termination, Termination::Abort);
        assert_eq!(closed.outcome.failure_reason, tandem_session::CLOSED);
        assert!(closed.outcome.num_steps >= 20, "{:?}", closed.outcome);
        assert_eq!(
            closed.steps().expect("steps").len() as u32,
            closed.outcome.num_steps
        );
        for suffix in [".mcap.part", ".mcap.relabel"] {
            assert_eq!(files_ending(dir.path(), suffix), Vec::<PathBuf>::new());
        }
        // Both checks ran to the end and said so.
        let said: Vec<String> = session.take_notices().into_iter().map(|n| n.text).collect();
        let checked = said
            .iter()
            .filter(|t| t.contains("replays exactly"))
            .count();
        assert_eq!(checked, 2, "{said:?}");
    }
}

#[test]
fn a_take_the_expert_times_out_says_where_it_stalled_and_a_person_s_says_nothing_more() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = env(0);
    let config = ExpertConfig {
        inject: Some(tandem_sim::task::FailureReason::Timeout),
        ..ExpertConfig::default()
    };
    let operators = Operators {
        policy: Some(Box::new(ExpertOperator::new(&env, config).expect("expert"))),
        human: None,
    };
    let engine = Engine::new(env, ProtocolKind::Demo.build(), operators);
    let (dataset, _) = Dataset::open(&dir.path().join("data"), "lift", "demo").expect("dataset");
    let mut session = Session::new(engine, dataset, WriteConfig::default());
    let limit = session.env().max_steps();
    session.handle(SessionRequest::StartRecording);
    step_until(&mut session, limit + 5, |s| {
        matches!(s.state(), SessionState::Review { .. })
    });
    let notices = session.take_notices();
    assert!(
        notices.iter().any(|n| !n.error
            && n.text
                .starts_with("timeout: the scripted expert was told to time out")),
        "{notices:?}"
    );

    // A person's practice that runs out says only that the scene was reset.
    let mut session = self::session(dir.path(), 3);
    session.set_operators(human(IDLE));
    for _ in 0..limit {
        session.step();
    }
    let notices = session.take_notices();
    assert!(
        notices.iter().any(|n| n.text.contains("practice ran its"))
            && notices.iter().all(|n| !n.text.starts_with("timeout:")),
        "{notices:?}"
    );
}

#[test]
fn an_expert_that_cannot_reach_the_cube_stalls_into_the_last_steps_event() {
    // The cube beyond the arm's reach: the engine's last step carries where the expert
    // stalled, measured, not a canned sentence.
    let mut env = env(0);
    let tandem_sim::task::Task::Lift(lift) = env.task() else {
        panic!("a lift env runs lift");
    };
    let cube = lift.cube;
    let corner = tandem_sim::Vector::new(0.83, 0.38, tandem_sim::task::lift::CUBE_HALF);
    env.world_mut()
        .bodies
        .get_mut(cube)
        .expect("the cube")
        .set_translation(corner, true);
    let operators = Operators {
        policy: Some(Box::new(
            ExpertOperator::new(&env, ExpertConfig::default()).expect("expert"),
        )),
        human: None,
    };
    let mut engine = Engine::new(env, ProtocolKind::Demo.build(), operators);
    let last = loop {
        let record = engine.step(None).record.expect("a step");
        if record.done() {
            break record;
        }
    };
    let stalled: Vec<&String> = last
        .events
        .iter()
        .filter(|(kind, _)| *kind == EventKind::Stalled)
        .map(|(_, message)| message)
        .collect();
    assert_eq!(stalled.len(), 1, "{:?}", last.events);
    assert!(
        stalled[0].starts_with("the scripted expert was still at `approach`: its tool was"),
        "{}",
        stalled[0]
    );
}
