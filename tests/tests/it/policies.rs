//! A learned policy in the loop, headless and in real time: a served policy drives
//! HG-DAgger and its answers are what the episode records; a slow server is never waited
//! on (late steps hold and are marked, the loop keeps its rate); a server that dies, or
//! answers NaN, a wrong shape or an error, gives the documented events and the file reads;
//! an ONNX policy drives, and one of the wrong width or for another task is refused naming
//! the file; the dataset moves on to the next DAgger round between episodes, never during
//! one; behaviour cloning on a few demos lifts on held-out seeds.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use tandem_episode::{EpisodeFile, EventKind, Step};
use tandem_policy::fit::FitConfig;
use tandem_policy::server::{Answer, PolicyServer};
use tandem_policy::source::{FilePolicy, PolicySource};
use tandem_policy::wire::{NdArray, Value, reply_value};
use tandem_policy::{PolicyChoice, PolicyError};
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::headless::{record_episode, run_episode};
use tandem_session::runner::SessionRunner;
use tandem_session::{SessionRequest, SessionState};
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

/// The action a test server answers to a state: a small twist that depends on the state's
/// first entries, the gripper half open.
fn answer_to(state: &[f32]) -> [f32; 9] {
    [
        0.05 * state[0].sin(),
        0.05 * state[1].cos(),
        -0.02,
        0.0,
        0.0,
        0.1 * state[2].sin(),
        0.04,
        0.0,
        0.0,
    ]
}

/// The state an observation holds.
fn state_of(observation: &Value) -> Vec<f32> {
    let map = observation.as_map().expect("a map");
    let (_, array) = map
        .iter()
        .find(|(k, _)| k.as_str() == Some("observation/state"))
        .expect("observation/state");
    NdArray::from_value(array)
        .expect("an array")
        .to_f32()
        .expect("float32")
}

fn reply_to(observation: &Value) -> Value {
    reply_value(&answer_to(&state_of(observation)), 1, 9, 0.1)
}

/// A server of [`answer_to`] that says what it serves, `fault` turning the n-th answer into
/// something else.
fn server(fault: impl Fn(usize, &Value) -> Option<Answer> + Send + 'static) -> PolicyServer {
    let metadata = Value::Map(vec![
        (Value::from("action_layout"), Value::from("twist")),
        (Value::from("frame"), Value::from("world")),
        (Value::from("task"), Value::from("lift")),
    ]);
    let mut n = 0;
    PolicyServer::start(metadata, move |observation| {
        n += 1;
        fault(n, observation).unwrap_or_else(|| Answer::Reply(reply_to(observation)))
    })
    .expect("the server starts")
}

/// A server of [`answer_to`] that takes `delay` over every answer.
fn slow_server(delay: Duration) -> PolicyServer {
    server(move |_, observation| {
        std::thread::sleep(delay);
        Some(Answer::Reply(reply_to(observation)))
    })
}

fn spec(protocol: ProtocolKind, policy: PolicyChoice, dir: &Path) -> SessionSpec {
    SessionSpec {
        task: TaskKind::Lift,
        protocol,
        operator: OperatorChoice::Expert,
        policy,
        dataset: dir.to_path_buf(),
        ..SessionSpec::default()
    }
}

/// Records one episode of `spec` headless; its file's steps and events.
fn record(spec: &SessionSpec) -> (Vec<Step>, Vec<tandem_episode::Event>, EpisodeFile) {
    let (mut engine, _) = spec.engine(None, None).expect("the engine builds");
    let (dataset, _) = spec.open_dataset().expect("the dataset opens");
    let recorded =
        record_episode(&mut engine, &dataset, &spec.write, |_, _| {}).expect("the episode records");
    let file = EpisodeFile::open(&recorded.file.path).expect("the file reads");
    let steps = file.steps().expect("its steps read");
    let events = file.events().expect("its events read");
    (steps, events, file)
}

#[test]
fn a_served_policy_drives_hg_dagger_and_its_answers_are_the_recorded_policy_actions() {
    let dir = tempfile::tempdir().expect("tempdir");
    let server = server(|_, _| None);
    let spec = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server(server.url()),
        dir.path(),
    );
    let (steps, _, file) = record(&spec);
    assert_eq!(file.info.policy.get("url"), Some(&server.url()));
    let mut checked = 0;
    for pair in steps.windows(2) {
        let (before, step) = (&pair[0], &pair[1]);
        let proposed = step
            .policy_action
            .as_ref()
            .expect("the policy's action, every step");
        assert!(step.policy_latency_ms.is_some(), "step {}", step.step);
        if step.policy_late {
            continue;
        }
        // The policy was shown the state before the step: the previous step's.
        let expected = answer_to(&before.obs_state);
        for (got, want) in proposed.iter().zip(expected) {
            assert!(
                (got - want).abs() < 1e-5,
                "step {}: {proposed:?} vs {expected:?}",
                step.step
            );
        }
        checked += 1;
    }
    assert!(
        checked * 10 >= steps.len() * 9,
        "{checked} of {} steps answered in time on localhost",
        steps.len()
    );
}

/// Headless and unpaced (`tandem eval`, `dagger`, the benches), every step waits for its
/// answer: a server slower than half the control period leaves no step late, and each
/// executed step is what it answered to the state before it, so a loaded machine changes
/// no episode.
#[test]
fn an_unpaced_run_waits_for_every_answer_of_a_slow_server() {
    let dir = tempfile::tempdir().expect("tempdir");
    let server = slow_server(Duration::from_millis(40));
    let spec = SessionSpec {
        policy_pace: tandem_policy::PolicyPace::Unpaced,
        ..spec(
            ProtocolKind::Demo,
            PolicyChoice::Server(server.url()),
            dir.path(),
        )
    };
    let (mut engine, _) = spec.engine(None, None).expect("the engine builds");
    let (dataset, _) = spec.open_dataset().expect("the dataset opens");
    let recorded = record_episode(&mut engine, &dataset, &spec.write, |_, record| {
        if record.step >= 30 {
            tandem_session::headless::Next::Stop
        } else {
            tandem_session::headless::Next::Continue
        }
    })
    .expect("the episode records");
    let steps = EpisodeFile::open(&recorded.file.path)
        .expect("the file reads")
        .steps()
        .expect("its steps read");
    assert!(steps.len() > 30, "{} steps", steps.len());
    for pair in steps.windows(2) {
        let (before, step) = (&pair[0], &pair[1]);
        assert!(!step.policy_late, "step {} late", step.step);
        assert!(step.policy_latency_ms.is_some_and(|ms| ms >= 40.0));
        let proposed = step.policy_action.as_ref().expect("proposed");
        for (got, want) in proposed.iter().zip(answer_to(&before.obs_state)) {
            assert!((got - want).abs() < 1e-5, "step {}", step.step);
        }
    }
}

#[test]
fn a_slow_server_is_never_waited_on_late_steps_hold_still_and_are_marked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let server = slow_server(Duration::from_millis(300));
    let spec = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server(server.url()),
        dir.path(),
    );
    let (mut session, _) = spec.build(None, None).expect("the session builds");
    session.handle(SessionRequest::StartRecording);
    let runner = SessionRunner::spawn(session, 1.0).expect("the session thread starts");
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let (stats, state) = {
        let view = runner.view();
        (view.stats.clone(), view.state.clone())
    };
    runner.request(SessionRequest::StopRecording);
    std::thread::sleep(Duration::from_millis(200));
    let part = match runner.view().state.clone() {
        SessionState::Review {
            part, suggested, ..
        } => {
            runner.request(SessionRequest::Keep {
                part: part.clone(),
                label: suggested,
            });
            part
        }
        other => panic!("not in review: {other:?} (was {state:?})"),
    };
    std::thread::sleep(Duration::from_millis(300));
    drop(runner);
    assert_eq!(
        stats.overruns, 0,
        "the control loop kept its rate: {stats:?}"
    );
    assert!(stats.steps >= 50, "{stats:?}");
    let path = part.with_extension("").with_extension("mcap");
    let steps = EpisodeFile::open(&path)
        .expect("reads")
        .steps()
        .expect("steps");
    let late: Vec<&Step> = steps.iter().filter(|s| s.policy_late).collect();
    assert!(
        late.len() * 2 > steps.len(),
        "a 300 ms policy at 20 Hz leaves most steps late: {} of {}",
        late.len(),
        steps.len()
    );
    for step in late {
        let proposed = step.policy_action.as_ref().expect("proposed");
        assert!(
            proposed[..6]
                .iter()
                .chain(&proposed[7..])
                .all(|v| *v == 0.0),
            "a late step holds still: {proposed:?}"
        );
        assert!(step.policy_latency_ms.is_some_and(|ms| ms > 0.0));
    }
}

#[test]
fn a_server_that_dies_is_policy_lost_the_episode_goes_on_and_the_file_reads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let answered = Arc::new(AtomicUsize::new(0));
    let counter = answered.clone();
    let server = server(move |n, _| {
        counter.store(n, Ordering::Relaxed);
        None
    });
    let url = server.url();
    let spec = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server(url),
        dir.path(),
    );
    let (mut engine, _) = spec.engine(None, None).expect("the engine builds");
    let (dataset, _) = spec.open_dataset().expect("the dataset opens");
    let mut server = Some(server);
    let recorded = record_episode(&mut engine, &dataset, &spec.write, |_, record| {
        // Killed after 30 answers: the listening socket closes with it.
        if record.step == 30 {
            server = None;
        }
    })
    .expect("the episode records to its end");
    assert!(server.is_none() && answered.load(Ordering::Relaxed) >= 25);
    let file = EpisodeFile::open(&recorded.file.path).expect("the file reads");
    let events = file.events().expect("events");
    let lost = events
        .iter()
        .find(|e| e.kind == EventKind::PolicyLost)
        .expect("a policy_lost event");
    assert!(lost.step >= 30, "{lost:?}");
    let steps = file.steps().expect("steps");
    assert!(
        steps.len() > 40,
        "the episode went on: {} steps",
        steps.len()
    );
    assert!(steps[35..].iter().all(|s| s.policy_late), "held while gone");
}

#[test]
fn nan_a_wrong_shape_and_a_server_error_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("tempdir");
    let server = server(|n, _| match n {
        10 => Some(Answer::Reply(reply_value(&[f32::NAN; 9], 1, 9, 0.1))),
        20 => Some(Answer::Reply(reply_value(&[0.0; 7], 1, 7, 0.1))),
        30 => Some(Answer::Error(
            "Traceback (most recent call last):\nValueError: the model broke".into(),
        )),
        _ => None,
    });
    let spec = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server(server.url()),
        dir.path(),
    );
    let (steps, events, _) = record(&spec);
    let errors: Vec<&str> = events
        .iter()
        .filter(|e| e.kind == EventKind::PolicyError)
        .map(|e| e.message.as_str())
        .collect();
    assert!(errors.iter().any(|m| m.contains("NaN")), "{errors:?}");
    assert!(errors.iter().any(|m| m.contains("7 entries")), "{errors:?}");
    assert!(
        errors
            .iter()
            .any(|m| m.contains("ValueError: the model broke")),
        "{errors:?}"
    );
    // The server's error closed the connection; the policy came back on a new one.
    assert!(steps.iter().rev().take(20).any(|s| !s.policy_late));
}

#[test]
fn a_policy_faster_than_the_controller_records_the_motion_that_ran_and_its_proposal_as_it_came() {
    let dir = tempfile::tempdir().expect("tempdir");
    let width = tests::lift_policy_width();
    // Straight down at 20 m/s, spinning at 40 rad/s: what a network far from its data says.
    let bias = [0.0, 0.0, -20.0, 0.0, 0.0, 40.0, 0.08, 0.0, 0.0];
    let policy = tests::write_onnx_policy(dir.path(), "fast", &vec![0.0; width * 9], &bias);
    let spec = spec(
        ProtocolKind::Demo,
        PolicyChoice::File(policy),
        &dir.path().join("data"),
    );
    let (env, _) = spec.env().expect("lift builds");
    let ik = env.config().ik;
    let fastest = ik.max_translation_per_step / env.control_period();
    let fastest_turn = ik.max_rotation_per_step / env.control_period();
    let (steps, _, _) = record(&spec);
    let driven: Vec<_> = steps.iter().filter(|s| !s.policy_late).collect();
    assert!(!driven.is_empty(), "the policy never answered in time");
    for step in driven {
        let proposed = step.policy_action.as_ref().expect("proposed");
        assert_eq!(&proposed[..6], &bias[..6], "step {}", step.step);
        let a = &step.action;
        let speed = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        assert!(
            (speed - fastest).abs() < 1e-4 && a[2] < 0.0,
            "step {}: executed {a:?}, the controller's fastest is {fastest} m/s",
            step.step
        );
        assert!(
            (a[5] - fastest_turn).abs() < 1e-4,
            "step {}: {a:?}",
            step.step
        );
    }
}

#[test]
fn an_onnx_policy_drives_and_one_that_does_not_fit_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let width = tests::lift_policy_width();
    // vx follows the cube's offset from the tool along x; the rest fixed.
    let mut weights = vec![0.0; width * 9];
    weights[(width - 3) * 9] = 0.5;
    let bias = [0.0, 0.01, -0.01, 0.0, 0.0, 0.0, 0.06, 0.0, 0.0];
    let policy = tests::write_onnx_policy(dir.path(), "affine", &weights, &bias);
    let spec = spec(
        ProtocolKind::Demo,
        PolicyChoice::File(policy.clone()),
        &dir.path().join("data"),
    );
    let (steps, _, file) = record(&spec);
    assert_eq!(
        file.info.policy.get("source").map(String::as_str),
        Some("onnx")
    );
    assert_eq!(
        file.info.policy.get("model_sha256").map(String::len),
        Some(64)
    );
    let driven = steps.iter().filter(|s| !s.policy_late).count();
    assert!(
        driven * 10 >= steps.len() * 9,
        "{driven} of {}",
        steps.len()
    );
    let step = steps
        .iter()
        .find(|s| !s.policy_late)
        .expect("a step in time");
    let action = step.policy_action.as_ref().expect("proposed");
    assert!(
        (action[1] - 0.01).abs() < 1e-6 && (action[6] - 0.06).abs() < 1e-6,
        "{action:?}"
    );

    // A model whose input is one feature wider than its manifest says.
    let wider = vec![0.0; (width + 1) * 9];
    let wrong = tests::write_onnx_policy(dir.path(), "wrong", &wider, &bias);
    let spec = SessionSpec {
        policy: PolicyChoice::File(wrong),
        ..spec
    };
    let error = spec.engine(None, None).err().expect("refused").to_string();
    assert!(
        error.contains("wrong.onnx") && error.contains("shape"),
        "{error}"
    );

    // A policy fitted for lift is refused for door.
    let door = SessionSpec {
        task: TaskKind::Door,
        policy: PolicyChoice::File(policy),
        ..spec
    };
    let error = door.engine(None, None).err().expect("refused").to_string();
    assert!(
        error.contains("affine.policy.json") && error.contains("lift") && error.contains("door"),
        "{error}"
    );
}

#[test]
fn a_server_that_cannot_be_reached_or_serves_another_task_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let nowhere = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server("ws://127.0.0.1:9".into()),
        dir.path(),
    );
    let error = nowhere.engine(None, None).err().expect("refused");
    assert!(error.to_string().contains("ws://127.0.0.1:9"), "{error}");
    let metadata = Value::Map(vec![(Value::from("task"), Value::from("door"))]);
    let server = PolicyServer::start(metadata, |_| Answer::Drop).expect("starts");
    let door_server = spec(
        ProtocolKind::HgDagger,
        PolicyChoice::Server(server.url()),
        dir.path(),
    );
    match door_server.engine(None, None) {
        Err(tandem_session::SpecError::Policy(PolicyError::Mismatch { problem, .. })) => {
            assert!(
                problem.contains("door") && problem.contains("lift"),
                "{problem}"
            );
        }
        other => panic!("not refused as a mismatch: {:?}", other.err()),
    }
    assert!(
        !dir.path().join("dataset.json").exists(),
        "nothing was written"
    );
}

#[test]
fn chunks_are_replanned_histories_stacked_and_displacements_executed() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Chunks of 5 displacements, asked for again every 5 steps, shown 4 steps at once: the
    // i-th row moves 2i mm along x.
    let metadata = Value::Map(vec![
        (Value::from("action_layout"), Value::from("displacement")),
        (Value::from("frame"), Value::from("world")),
        (Value::from("replan_steps"), Value::from(5u64)),
        (Value::from("history"), Value::from(4u64)),
    ]);
    let shapes = Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen = shapes.clone();
    let server = PolicyServer::start(metadata, move |observation| {
        let map = observation.as_map().expect("a map");
        let (_, state) = map
            .iter()
            .find(|(k, _)| k.as_str() == Some("observation/state"))
            .expect("observation/state");
        let shape = NdArray::from_value(state).expect("array").shape;
        seen.lock().expect("lock").push(shape);
        let rows: Vec<f32> = (0..5)
            .flat_map(|i| [0.002 * i as f32, 0.0, 0.0, 0.0, 0.0])
            .collect();
        Answer::Reply(reply_value(&rows, 5, 5, 0.1))
    })
    .expect("starts");
    let spec = spec(
        ProtocolKind::DaggerLabel,
        PolicyChoice::Server(server.url()),
        dir.path(),
    );
    let (steps, _, _) = record(&spec);
    let shapes = shapes.lock().expect("lock").clone();
    assert!(
        shapes.iter().all(|s| s.len() == 2 && s[0] == 4),
        "{shapes:?}"
    );
    assert!(
        shapes.len() * 5 <= steps.len() + 5 && shapes.len() * 5 + 10 >= steps.len(),
        "asked once every 5 steps: {} requests for {} steps",
        shapes.len(),
        steps.len()
    );
    let period = 1.0 / 20.0;
    let in_time: Vec<&Step> = steps.iter().filter(|s| !s.policy_late).collect();
    assert!(!in_time.is_empty());
    for step in in_time {
        let vx = step.policy_action.as_ref().expect("proposed")[0];
        let row = (vx * period / 0.002).round();
        assert!(
            (0.0..5.0).contains(&row) && (vx - row * 0.002 / period).abs() < 1e-4,
            "step {}: vx {vx} is no row of the chunk",
            step.step
        );
    }
}

#[test]
fn the_next_round_is_recorded_in_the_dataset_and_its_episodes_and_waits_for_an_open_take() {
    let dir = tempfile::tempdir().expect("tempdir");
    let spec = spec(ProtocolKind::HgDagger, PolicyChoice::default(), dir.path());
    let (mut session, _) = spec.build(None, None).expect("the session builds");
    assert_eq!(session.dataset().round, 0);
    session.handle(SessionRequest::NextRound);
    assert_eq!(session.dataset().round, 1);
    assert!(
        session
            .take_notices()
            .iter()
            .any(|n| !n.error && n.text.contains("round 1"))
    );
    session.handle(SessionRequest::StartRecording);
    for _ in 0..5 {
        session.step();
    }
    // Mid-take: refused, said, the take stays of round 1.
    session.handle(SessionRequest::NextRound);
    assert_eq!(session.dataset().round, 1);
    assert!(
        session
            .take_notices()
            .iter()
            .any(|n| n.error && n.text.contains("finish the current recording"))
    );
    session.handle(SessionRequest::StopRecording);
    let SessionState::Review {
        part, suggested, ..
    } = session.state()
    else {
        panic!("not in review: {:?}", session.state());
    };
    session.handle(SessionRequest::Keep {
        part,
        label: suggested,
    });
    let kept = EpisodeFile::open(&session.saved()[0].path).expect("the episode opens");
    assert_eq!(kept.info.round, 1);
    drop(session);
    // The round is the dataset's: a session opened on it later goes on recording round 1.
    let (dataset, _) = spec.open_dataset().expect("the dataset reopens");
    assert_eq!(dataset.round, 1);
}

/// Records the scripted expert's lift demos of seeds `0..count` into `dir/demos`, each a
/// success; the folder.
fn record_demos(dir: &Path, count: u64) -> std::path::PathBuf {
    let demos = dir.join("demos");
    let recording = spec(ProtocolKind::Demo, PolicyChoice::default(), &demos);
    let (mut engine, _) = recording.engine(None, None).expect("the engine builds");
    let (dataset, _) = recording.open_dataset().expect("the dataset opens");
    for seed in 0..count {
        engine.reset(seed).expect("reset");
        let recorded = record_episode(&mut engine, &dataset, &recording.write, |_, _| {})
            .expect("the demo records");
        assert_eq!(recorded.summary.ending, Ending::Success, "demo {seed}");
    }
    demos
}

/// Behaviour cloning on ten of the scripted expert's lift demos lifts the cube on most
/// held-out seeds: the fitted policy reads the cube's offset from the tool at a scale where
/// the last centimetre of the descent and the moment to close can be told apart, and which
/// way the cube faces from the tool, so it turns the fingers to its faces. (At the scale of
/// the whole reach the same fit lifted on 0 of these 10 seeds: it hovered open just above
/// the cube, or pushed it off the table.)
#[test]
fn behaviour_cloning_on_ten_lift_demos_lifts_on_most_held_out_seeds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let demos = record_demos(dir.path(), 10);
    let policy = dir.path().join("bc.policy.json");
    tandem_policy::fit::fit_folders(&[demos], &policy, &FitConfig::default(), |_| {})
        .expect("the policy fits");
    let file = FilePolicy::load(&policy).expect("the policy loads");
    let inputs = &file.manifest().inputs;
    assert!(
        inputs.ends_with(&["cube_yaw_sin".to_string(), "cube_yaw_cos".to_string()]),
        "it reads which way the cube faces: {inputs:?}"
    );
    assert_eq!(file.manifest().features.yaw_symmetry, [4]);

    let held_out = spec(ProtocolKind::Demo, PolicyChoice::File(policy), dir.path());
    let (mut engine, _) = held_out.engine(None, None).expect("the policy loads");
    let mut endings = Vec::new();
    for seed in 100_000..100_010 {
        engine.reset(seed).expect("reset");
        let summary = run_episode(&mut engine, None, |_, _| {}).expect("the policy drives");
        endings.push(summary.ending);
    }
    let lifted = endings.iter().filter(|e| **e == Ending::Success).count();
    // Measured with one network 8 of 10 (`tandem eval` on 50 seeds from 100000: 64–68 %);
    // with the default ensemble of five, `tandem eval` gives 7 of these 10 and 78 % of 50,
    // 9 of 10 and 84 % of 50 once it reads which way the cube faces, and 10 of 10 and 96 %
    // of 50 with the gripper network and the orientation's coarser scale.
    assert!(
        lifted >= 9,
        "lifted on {lifted} of 10 held-out seeds: {endings:?}"
    );
}

/// `policy fit --members N` writes one policy file of N networks and a gripper network that
/// loads and drives like any other: member k is the network a single fit from member k's
/// seed gives (member 0 the one a plain fit from the same seed gives), what the policy
/// proposes is neither member's alone, and its gripper command does not read the gripper's
/// opening while its motion does.
#[test]
fn an_ensemble_policy_is_one_file_of_its_members_and_a_gripper_network_blind_to_the_fingers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let demos = record_demos(dir.path(), 2);
    let fit = |members: usize, name: &str| {
        let config = FitConfig {
            steps: 60,
            members,
            ..FitConfig::default()
        };
        let path = dir.path().join(format!("{name}.policy.json"));
        let fitted =
            tandem_policy::fit::fit_folders(std::slice::from_ref(&demos), &path, &config, |_| {})
                .expect("the policy fits");
        (path, fitted)
    };
    let (single_path, single) = fit(1, "single");
    let (ensemble_path, ensemble) = fit(3, "ensemble");
    assert!(matches!(
        ensemble.manifest.model,
        tandem_policy::manifest::PolicyModel::Mlp {
            members: 3,
            gripper_network: true,
            ..
        }
    ));
    assert_eq!(ensemble.model.motion().members().len(), 3);
    let bytes = |fitted: &tandem_policy::fit::Fitted, k: usize| {
        fitted.model.motion().members()[k]
            .to_bytes()
            .expect("bytes")
    };
    let (first, second) = (bytes(&ensemble, 0), bytes(&ensemble, 1));
    assert_eq!(first, bytes(&single, 0));
    assert_ne!(first, second, "each member is fitted from its own seed");

    // The policy file proposes the mean of its members' actions (the motion; the gripper is
    // then snapped open or closed), not member 0's.
    let episodes = tandem_monitor::data::load_folder(&demos, |_, _| {}).expect("the demos read");
    let features = &ensemble.manifest.features;
    let states = (episodes[0].states_for(&features.objects, &features.yaw_symmetry))
        .expect("the demos hold the cube");
    let state = &states[0];
    let obs_width = state.len() - features.objects_width();
    let observation = tandem_policy::observation::Observation {
        step: 0,
        frames: vec![tandem_policy::observation::Frame {
            state: state[..obs_width].to_vec(),
            objects: state[obs_width..].to_vec(),
            images: Vec::new(),
        }],
        history: 1,
        cameras: Vec::new(),
        prompt: String::new(),
    };
    let mut file = FilePolicy::load(&ensemble_path).expect("the ensemble loads");
    let proposed = file.infer(&observation).expect("it proposes")[0].clone();
    let input = file.manifest().model_input(&observation.features());
    let motions: Vec<Vec<f32>> = (ensemble.model.motion().members().iter())
        .map(|member| {
            let mut row = member.forward_one(&input);
            file.manifest().actions.denormalise(&mut row);
            row[..6].to_vec()
        })
        .collect();
    for i in 0..6 {
        let mean = motions.iter().map(|m| m[i]).sum::<f32>() / 3.0;
        assert!(
            (proposed[i] - mean).abs() < 1e-5,
            "entry {i}: {} against the members' mean {mean}",
            proposed[i]
        );
    }
    assert_ne!(proposed[..6], motions[0][..], "not member 0's alone");

    // The motion reads whether the fingers are closed; the gripper's command, from the
    // gripper network, does not copy their state.
    let width_at = (features.names.iter())
        .position(|n| n == "gripper_width")
        .expect("the state holds the gripper's opening");
    assert!(
        file.manifest().inputs.iter().any(|n| n == "gripper_width"),
        "{:?}",
        file.manifest().inputs
    );
    let mut closed = observation.clone();
    closed.frames[0].state[width_at] = 0.3 * state[width_at];
    let proposed_closed = file.infer(&closed).expect("it proposes")[0].clone();
    assert_ne!(
        proposed_closed[..6],
        proposed[..6],
        "the motion reads the opening"
    );
    assert_eq!(
        proposed_closed[6], proposed[6],
        "the gripper's command does not"
    );

    // Served by the app (`tandem policy serve`), it says that it reads which way the cube
    // faces, and a client shown the same observation gets the same proposal.
    let server = tandem_policy::server::serve_file(
        "127.0.0.1:0",
        FilePolicy::load(&ensemble_path).expect("the ensemble loads"),
    )
    .expect("the server starts");
    let (env, _) = spec(ProtocolKind::Demo, PolicyChoice::default(), dir.path())
        .env()
        .expect("the env builds");
    let mut client = tandem_policy::source::ServerPolicy::connect(&server.url(), &env)
        .expect("the client connects");
    assert_eq!(client.plan().observation.yaw_symmetry, [4]);
    let served = client.infer(&observation).expect("the server answers")[0].clone();
    for (a, b) in served.iter().zip(&proposed) {
        assert!(
            (a - b).abs() < 1e-5,
            "served {served:?}, the file {proposed:?}"
        );
    }

    // It drives an episode, as the single network does.
    for path in [&single_path, &ensemble_path] {
        let held_out = spec(
            ProtocolKind::Demo,
            PolicyChoice::File(path.clone()),
            &dir.path().join("eval"),
        );
        let (mut engine, _) = held_out.engine(None, None).expect("the policy loads");
        engine.reset(100_000).expect("reset");
        let summary = run_episode(&mut engine, None, |_, _| {}).expect("the policy drives");
        assert!(summary.steps > 0, "{}", path.display());
    }
}

/// A policy file whose gripper network does not fit its manifest (no `gripper_width` input,
/// a chunk of actions, weights of too few networks) is refused, naming the file and why.
#[test]
fn a_gripper_network_that_does_not_fit_its_manifest_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let demos = record_demos(dir.path(), 1);
    let config = FitConfig {
        steps: 20,
        ..FitConfig::for_loop(TaskKind::Lift)
    };
    let path = dir.path().join("p.policy.json");
    tandem_policy::fit::fit_folders(&[demos], &path, &config, |_| {}).expect("the policy fits");
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    assert_eq!(original["model"]["mlp"]["gripper_network"], true);
    let refusal = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut manifest = original.clone();
        edit(&mut manifest);
        std::fs::write(&path, manifest.to_string()).expect("write");
        FilePolicy::load(&path).err().expect("refused").to_string()
    };
    let error = refusal(&|m| {
        let inputs = m["inputs"].as_array_mut().expect("inputs");
        inputs.retain(|n| n != "gripper_width");
    });
    assert!(
        error.contains("`gripper_width` is not among its inputs"),
        "{error}"
    );
    let error = refusal(&|m| m["actions"]["horizon"] = 2.into());
    assert!(error.contains("p.policy.json"), "{error}");
    assert!(error.contains("gripper network reads one step"), "{error}");
    let error = refusal(&|m| m["model"]["mlp"]["members"] = 2.into());
    assert!(error.contains("p.safetensors"), "{error}");
    assert!(error.contains("weights that do not fit"), "{error}");
}
