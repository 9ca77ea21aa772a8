//! Monitors end to end: fitted on episodes the scripted operators record, they tell the
//! failing rollouts from the clean ones on held-out seeds; run in the step engine they write
//! `/monitor` and, under robot-gated DAgger, make the robot ask for help; a bad or
//! mismatched monitor file is refused with an error naming it.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::Path;

use tandem_episode::{EpisodeFile, EventKind, WriteConfig};
use tandem_monitor::calibrate::Calibration;
use tandem_monitor::data::{episode_files, load};
use tandem_monitor::eval::{evaluate, thrifty_for_budget, trace};
use tandem_monitor::file::{MonitorFile, MonitorKind, save, stem};
use tandem_monitor::fit::{FitConfig, fit};
use tandem_monitor::rules::Rule;
use tandem_monitor::runtime::RuntimeMonitor;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::dataset::Dataset;
use tandem_session::headless::record_episode;
use tandem_sim::task::TaskKind;

/// Records `n` episodes of each protocol, from `seed` on, into `dir`.
fn collect(dir: &Path, protocols: &[ProtocolKind], seed: u64, n: u64) {
    for &protocol in protocols {
        for s in seed..seed + n {
            tests::record(dir, TaskKind::Lift, protocol, s);
        }
    }
}

/// Fits a monitor of `kind` on the episodes in `data` and saves it in `out`.
fn fitted(data: &Path, kind: MonitorKind, out: &Path) -> std::path::PathBuf {
    let episodes = load(&episode_files(data).expect("ls"), |_| {}).expect("load");
    let manifest = out.join(format!("{}.monitor.json", <&str>::from(kind)));
    let f = fit(
        &episodes,
        &FitConfig::new(kind),
        &stem(&manifest),
        "train",
        |_| {},
    )
    .expect("fit");
    save(&manifest, &f.manifest, &f.weights).expect("save");
    manifest
}

#[test]
fn fitted_monitors_tell_failing_rollouts_from_clean_ones_on_new_seeds() {
    let train = tempfile::tempdir().expect("tempdir");
    let test = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    // Training: corrected and labelled policy rollouts (failures and their pre-intervention
    // windows) and clean demos.
    collect(
        train.path(),
        &[
            ProtocolKind::HgDagger,
            ProtocolKind::DaggerLabel,
            ProtocolKind::Demo,
        ],
        100,
        10,
    );
    // Held out: the failing policy (labelling never corrects it) and the clean expert.
    collect(
        test.path(),
        &[ProtocolKind::DaggerLabel, ProtocolKind::Demo],
        500,
        6,
    );
    let test_episodes = load(&episode_files(test.path()).expect("ls"), |_| {}).expect("load");

    let failure = MonitorFile::load(&fitted(train.path(), MonitorKind::Failure, models.path()))
        .expect("the failure monitor loads");
    let e = evaluate(&failure, &test_episodes).expect("evaluate");
    assert_eq!((e.episodes, e.failures), (12, 6));
    assert!(e.at_rule.recall >= 0.8, "recall {:?}", e.at_rule);
    assert!(
        e.at_rule.precision > 0.5,
        "better than chance: {:?}",
        e.at_rule
    );
    assert!(
        e.at_rule.median_lead_s.is_some_and(|s| s > 0.0),
        "{:?}",
        e.at_rule
    );

    // ThriftyDAgger's rule for a 10 % budget asks on about a tenth of the training steps.
    let train_episodes = load(&episode_files(train.path()).expect("ls"), |_| {}).expect("load");
    let rule = thrifty_for_budget(&failure, &train_episodes, 0.1, 0.01).expect("a rule");
    let Rule::Thrifty { beta_h, beta_r, .. } = rule else {
        panic!("not ThriftyDAgger's rule: {rule:?}")
    };
    assert!(beta_r < beta_h, "returns below where it asks: {rule:?}");
    let risks: Vec<f64> = train_episodes
        .iter()
        .flat_map(|e| trace(&failure, e).expect("trace").outputs)
        .filter_map(|o| o.risk())
        .collect();
    let share = risks.iter().filter(|&&r| r > beta_h).count() as f64 / risks.len() as f64;
    assert!(
        (0.05..=0.11).contains(&share),
        "asks on {share:.3} of the steps"
    );

    let value = MonitorFile::load(&fitted(train.path(), MonitorKind::Value, models.path()))
        .expect("the value monitor loads");
    let e = evaluate(&value, &test_episodes).expect("evaluate");
    let best = e.grid.best().expect("a grid");
    assert!(best.f1 >= 0.6, "best of the ε × ν grid: {best:?}");

    let novelty = MonitorFile::load(&fitted(train.path(), MonitorKind::Novelty, models.path()))
        .expect("the novelty monitor loads");
    let e = evaluate(&novelty, &test_episodes).expect("evaluate");
    assert!(
        e.grid.best().is_some_and(|b| b.recall > 0.5),
        "{:?}",
        e.grid.best()
    );
}

/// The stored rule is the one calibrated on cross-fitted validation stretches, within the
/// false-alarm budget, and it is what evaluation uses; the value monitor reads a robot held
/// still (robot-gated DAgger waiting for help) as the same pose in motion, not as safety.
#[test]
fn a_fitted_rule_is_calibrated_within_its_budget_and_a_held_robot_reads_as_its_pose() {
    let train = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    collect(
        train.path(),
        &[ProtocolKind::Vbt, ProtocolKind::HgDagger],
        300,
        6,
    );
    let episodes = load(&episode_files(train.path()).expect("ls"), |_| {}).expect("load");
    let value = MonitorFile::load(&fitted(train.path(), MonitorKind::Value, models.path()))
        .expect("the value monitor loads");
    let Some(Calibration::Calibrated {
        false_alarm_budget,
        false_alarm_rate,
        recall_1s_ahead,
        failures,
        successes,
        folds,
        ..
    }) = value.manifest.calibration.clone()
    else {
        panic!("not calibrated: {:?}", value.manifest.calibration)
    };
    assert_eq!((false_alarm_budget, folds), (0.1, 4));
    assert!(false_alarm_rate <= false_alarm_budget, "{false_alarm_rate}");
    assert!(recall_1s_ahead > 0.5, "{recall_1s_ahead}");
    // Every VBT episode fails then succeeds; every HG-DAgger one is taken over, then succeeds.
    assert!(failures >= 12 && successes >= 12, "{failures} {successes}");
    let e = evaluate(&value, &episodes).expect("evaluate");
    assert_eq!(e.at_rule.rule, value.manifest.rule);

    // The fastest step of the training set, and the same pose held still.
    let features = &value.manifest.features;
    let speeds: Vec<usize> = (0..features.width())
        .filter(|&i| features.names[i].starts_with("qd"))
        .collect();
    let states = episodes[0].states_for(&features.objects).expect("states");
    let speed = |s: &[f32]| speeds.iter().map(|&i| s[i].abs()).sum::<f32>();
    let moving = states
        .iter()
        .max_by(|a, b| speed(a).total_cmp(&speed(b)))
        .expect("a step");
    assert!(speed(moving) > 0.1, "the robot moves: {}", speed(moving));
    let mut held = moving.to_vec();
    for &i in &speeds {
        held[i] = 0.0;
    }
    let v = |s: &[f32]| {
        value
            .outputs(&features.normalise(s))
            .expect("outputs")
            .value
    };
    assert_eq!(v(moving), v(&held));
}

#[test]
fn a_monitor_in_the_engine_writes_its_samples_and_makes_the_robot_ask_for_help() {
    let train = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    collect(
        train.path(),
        &[
            ProtocolKind::HgDagger,
            ProtocolKind::DaggerLabel,
            ProtocolKind::Demo,
        ],
        200,
        10,
    );
    let manifest = fitted(train.path(), MonitorKind::Failure, models.path());
    // The rule calibrated at fit time: K of the last 10 steps (20 Hz, as recorded).
    let Rule::Sirius { k, .. } = MonitorFile::load(&manifest).expect("load").manifest.rule else {
        panic!("a failure classifier's rule is Sirius's")
    };

    let data = tempfile::tempdir().expect("tempdir");
    let (dataset, _) = Dataset::open(data.path(), "lift", "robot_gated").expect("dataset");
    let mut asked = 0;
    for seed in 600..604 {
        let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::RobotGated, seed);
        let monitor =
            RuntimeMonitor::new(MonitorFile::load(&manifest).expect("load"), engine.env())
                .expect("the monitor fits the lift arm");
        engine.set_monitor(Box::new(monitor));
        let recorded = record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {})
            .expect("record");
        let file = EpisodeFile::open(&recorded.file.path).expect("open");
        let steps = file.steps().expect("steps");
        let samples = file.monitor().expect("monitor");
        assert_eq!(
            samples.len(),
            steps.len(),
            "a sample on every step the monitor ran"
        );
        assert!(
            samples
                .iter()
                .all(|s| s.failure_probability.is_some() && s.needed == Some(k))
        );
        assert_eq!(file.info.protocol_params["monitor"], "failure");
        let events = file.events().expect("events");
        let helps = events
            .iter()
            .filter(|e| e.kind == EventKind::HelpRequest)
            .count();
        if helps > 0 {
            asked += 1;
            // The scripted human answers the request: a takeover follows it.
            let help = events
                .iter()
                .find(|e| e.kind == EventKind::HelpRequest)
                .expect("help");
            assert!(
                events
                    .iter()
                    .any(|e| e.kind == EventKind::Takeover && e.step >= help.step),
                "{events:?}"
            );
            let at = samples.iter().position(|s| s.alarm).expect("an alarm");
            assert!(at as u32 <= help.step);
        }
    }
    assert!(
        asked >= 1,
        "the failing policy never asked for help in 4 episodes"
    );

    // Under ThriftyDAgger's rule (thresholds from a 10 % budget; any agreement will do) the
    // monitor also judges the return, on every step both actions are known.
    let failure = MonitorFile::load(&manifest).expect("load");
    let episodes = load(&episode_files(train.path()).expect("ls"), |_| {}).expect("load");
    let mut thrifty = failure.manifest.clone();
    thrifty.rule = thrifty_for_budget(&failure, &episodes, 0.1, 1e9).expect("a rule");
    let thrifty_path = models.path().join("thrifty.monitor.json");
    thrifty.write(&thrifty_path).expect("write");
    let mut judged = 0;
    for seed in 600..604 {
        let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::RobotGated, seed);
        let monitor = RuntimeMonitor::new(
            MonitorFile::load(&thrifty_path).expect("load"),
            engine.env(),
        )
        .expect("fits");
        engine.set_monitor(Box::new(monitor));
        let recorded = record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {})
            .expect("record");
        let file = EpisodeFile::open(&recorded.file.path).expect("open");
        for (step, sample) in file
            .steps()
            .expect("steps")
            .iter()
            .zip(file.monitor().expect("monitor"))
        {
            let both = step.policy_action.is_some() && step.human_action.is_some();
            assert_eq!(sample.may_return.is_some(), both, "step {}", step.step);
            judged += usize::from(both);
        }
    }
    assert!(judged > 0, "the human never drove beside the policy");
}

#[test]
fn a_monitor_for_another_robot_or_a_broken_file_is_refused_with_its_name() {
    let train = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    collect(train.path(), &[ProtocolKind::Demo], 700, 2);
    let manifest = fitted(train.path(), MonitorKind::Novelty, models.path());
    // Fitted on lift's arm; the door's mobile manipulator has another state.
    let door = tests::engine(TaskKind::Door, ProtocolKind::Demo, 0);
    let error = RuntimeMonitor::new(MonitorFile::load(&manifest).expect("load"), door.env())
        .err()
        .expect("refused")
        .to_string();
    assert!(
        error.contains("novelty.monitor.json")
            && error.contains("arm7")
            && error.contains("mobile_arm"),
        "{error}"
    );

    let text = std::fs::read_to_string(&manifest).expect("read");
    for (name, broken, problem) in [
        (
            "garbage",
            "{ not json".to_string(),
            "not a monitor manifest",
        ),
        (
            "version",
            text.replace("\"format_version\": 1", "\"format_version\": 9"),
            "format_version 9",
        ),
        (
            "weights",
            text.replace("novelty.knn.safetensors", "missing.safetensors"),
            "missing.safetensors",
        ),
        (
            "unknown",
            text.replacen('{', "{\"colour\": \"blue\",", 1),
            "colour",
        ),
        (
            // It aborted the process, asking for terabytes.
            "history",
            text.replace("\"history\": 1", "\"history\": 1000000000"),
            "history 1000000000 (1 to 1000 steps)",
        ),
        (
            "window",
            text.replace("\"k\": 5", "\"k\": 11"),
            "k = 11 of the last p = 10 steps",
        ),
        (
            "rate",
            text.replace("\"control_hz\": 20", "\"control_hz\": 0"),
            "control_hz 0",
        ),
        (
            "kind",
            text.replace("\"kind\": \"novelty\"", "\"kind\": \"value\""),
            "a value monitor whose model is nearest neighbours",
        ),
    ] {
        let path = models.path().join(format!("{name}.monitor.json"));
        std::fs::write(&path, broken).expect("write");
        let error = MonitorFile::load(&path).err().expect("refused").to_string();
        assert!(
            error.contains(&format!("{name}.monitor.json")) && error.contains(problem),
            "{name}: {error}"
        );
    }

    // The manifest and its weights are one unit: weights other than those it was saved with
    // (a save cut short between the two files, a copy from another fit) are refused.
    assert!(text.contains("weights_sha256"), "{text}");
    let points = models.path().join("novelty.knn.safetensors");
    let mut bytes = std::fs::read(&points).expect("read");
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&points, bytes).expect("write");
    let error = MonitorFile::load(&manifest)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        error.contains("novelty.knn.safetensors")
            && error.contains("not the weights this manifest was saved with"),
        "{error}"
    );
}

#[test]
fn an_onnx_monitor_that_cannot_run_is_refused_and_one_that_fails_midway_is_an_event() {
    let models = tempfile::tempdir().expect("tempdir");
    let dir = models.path();
    let width = tests::lift_policy_width();
    let zeros = vec![0.0; width];

    // Refused when loaded, naming the file, never a panic: an output no node produces (one
    // flipped bit in the node's output name), a `value` five wide, NaN at the mean.
    let dangling = tests::write_onnx_monitor(dir, "dangling", "value", &zeros, &[0.0]);
    let model = dir.join("dangling.onnx");
    let mut bytes = std::fs::read(&model).expect("read");
    let at = bytes
        .windows(5)
        .position(|w| w == b"value")
        .expect("the node's output");
    bytes[at + 4] ^= 0x03; // "value" → "valuf"
    std::fs::write(&model, bytes).expect("write");
    let wide = tests::write_onnx_monitor(dir, "wide", "value", &vec![0.0; width * 5], &[0.0; 5]);
    let nan = tests::write_onnx_monitor(dir, "nan", "value", &zeros, &[f32::NAN]);
    for (manifest, problem) in [
        (&dangling, "dangling.onnx: not an ONNX model rten can read"),
        (&wide, "`value` has 5 entries, not 1"),
        (&nan, "gives NaN for `value`"),
    ] {
        let error = MonitorFile::load(manifest)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            error.contains(&manifest.display().to_string()) && error.contains(problem),
            "{error}"
        );
    }

    // Runs at the mean, overflows once the robot's state sums large enough: it stops at
    // that step, which the file says in an event; the episode is recorded whole without it.
    let overflowing =
        tests::write_onnx_monitor(dir, "overflow", "value", &vec![1e38; width], &[0.0]);
    let data = tempfile::tempdir().expect("tempdir");
    let (dataset, _) = Dataset::open(data.path(), "lift", "robot_gated").expect("dataset");
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::RobotGated, 3);
    let monitor = RuntimeMonitor::new(
        MonitorFile::load(&overflowing).expect("it runs at the mean"),
        engine.env(),
    )
    .expect("fits the lift arm");
    engine.set_monitor(Box::new(monitor));
    let recorded = record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {})
        .expect("the episode records without its monitor");
    let stopped = recorded
        .summary
        .monitor_stopped
        .expect("the monitor stopped");
    assert!(stopped.reason.contains("inf"), "{stopped}");
    let file = EpisodeFile::open(&recorded.file.path).expect("open");
    let steps = file.steps().expect("steps");
    assert_eq!(steps.len() as u32, recorded.summary.steps);
    assert!(stopped.step + 1 < recorded.summary.steps, "{stopped}");
    let samples = file.monitor().expect("monitor");
    assert_eq!(
        samples.len() as u32,
        stopped.step,
        "a sample on every step before, none after"
    );
    let events = file.events().expect("events");
    let event = events
        .iter()
        .find(|e| e.kind == EventKind::MonitorStopped)
        .expect("a monitor_stopped event");
    assert_eq!(event.step, stopped.step);
    assert!(
        event.message.contains("overflow.monitor.json"),
        "{}",
        event.message
    );
}
