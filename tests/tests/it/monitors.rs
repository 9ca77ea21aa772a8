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
use tandem_session::headless::{RecordedEpisode, record_episode};
use tandem_sim::task::TaskKind;

/// The lift episode of `seed` under robot-gated DAgger, watched by the monitor at
/// `manifest` and recorded into `dataset` (a monitor that stops is in its summary).
fn record_watched(manifest: &Path, dataset: &Dataset, seed: u64) -> RecordedEpisode {
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::RobotGated, seed);
    let monitor = RuntimeMonitor::new(
        MonitorFile::load(manifest).expect("the monitor loads"),
        engine.env(),
    )
    .expect("the monitor fits the lift arm");
    engine.set_monitor(Box::new(monitor));
    record_episode(&mut engine, dataset, &WriteConfig::default(), |_, _| {})
        .expect("the episode records")
}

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
    let states = episodes[0]
        .states_for(&features.objects, &features.yaw_symmetry)
        .expect("states");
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
        let recorded = record_watched(&manifest, &dataset, seed);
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
        let recorded = record_watched(&thrifty_path, &dataset, seed);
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
    let overflowing = tests::overflowing_onnx_monitor(dir);
    let data = tempfile::tempdir().expect("tempdir");
    let (dataset, _) = Dataset::open(data.path(), "lift", "robot_gated").expect("dataset");
    let recorded = record_watched(&overflowing, &dataset, 3);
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

/// One change to a manifest's text.
#[derive(Clone, Debug)]
enum ManifestMutation {
    /// The `index`-th number (modulo their count) becomes `value`.
    Number { index: usize, value: &'static str },
    /// The `index`-th string value (modulo their count) becomes `value`.
    Text { index: usize, value: &'static str },
    /// `len` bytes from `at` go.
    Delete { at: usize, len: usize },
    /// The value of the field `key` (its first occurrence) becomes `value`.
    Field {
        key: &'static str,
        value: &'static str,
    },
}

/// The fields that size allocations, pick the rule or set the rate.
const SIZING_FIELDS: [&str; 12] = [
    "history",
    "hidden",
    "k",
    "p",
    "nu_s",
    "epsilon",
    "beta",
    "alpha",
    "control_hz",
    "dims",
    "format_version",
    "inputs",
];

/// The numbers that aborted or broke the loaders and rules.
const ABSURD_NUMBERS: [&str; 12] = [
    "1000000000",
    "18446744073709551616",
    "-1",
    "0",
    "1e300",
    "-1e300",
    "1e-300",
    "0.5",
    "3",
    "null",
    "[]",
    "[1000000000]",
];

/// Strings a manifest's fields may be turned into.
const ODD_TEXTS: [&str; 8] = [
    "value",
    "failure",
    "novelty",
    "",
    "../../etc/passwd",
    "/dev/zero",
    "mobile_arm",
    "door",
];

/// Byte ranges `(start, end)` in a text.
type Spans = Vec<(usize, usize)>;

/// Spans of the numbers and of the strings after a `:` in JSON `text`.
fn json_spans(text: &str) -> (Spans, Spans) {
    let bytes = text.as_bytes();
    let (mut numbers, mut strings) = (Vec::new(), Vec::new());
    let mut i = 0;
    let mut after_colon = false;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                let start = i;
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += 1;
                }
                if after_colon {
                    strings.push((start + 1, i));
                }
            }
            b'-' | b'0'..=b'9' => {
                let start = i;
                while i + 1 < bytes.len()
                    && matches!(bytes[i + 1], b'0'..=b'9' | b'-' | b'.' | b'e' | b'E' | b'+')
                {
                    i += 1;
                }
                numbers.push((start, i + 1));
            }
            b':' => after_colon = true,
            b',' | b'{' | b'[' => after_colon = bytes[i] == b'[' && after_colon,
            _ => {}
        }
        i += 1;
    }
    (numbers, strings)
}

fn mutate_manifest(text: &str, mutations: &[ManifestMutation]) -> String {
    let mut text = text.to_string();
    for m in mutations {
        let (numbers, strings) = json_spans(&text);
        let pick =
            |spans: &[(usize, usize)], index: usize| spans.get(index % spans.len().max(1)).copied();
        match *m {
            ManifestMutation::Number { index, value } => {
                if let Some((s, e)) = pick(&numbers, index) {
                    text.replace_range(s..e, value);
                }
            }
            ManifestMutation::Text { index, value } => {
                if let Some((s, e)) = pick(&strings, index) {
                    text.replace_range(s..e, value);
                }
            }
            ManifestMutation::Field { key, value } => {
                let Some(at) = text.find(&format!("\"{key}\":")) else {
                    continue;
                };
                let start = at + key.len() + 3;
                let rest = &text[start..];
                let skip = rest.len() - rest.trim_start().len();
                let value_start = start + skip;
                // A number, `null`, or a flat array / object.
                let end = match text.as_bytes().get(value_start) {
                    Some(b'[') => text[value_start..].find(']').map(|e| value_start + e + 1),
                    Some(b'{') => text[value_start..].find('}').map(|e| value_start + e + 1),
                    _ => text[value_start..]
                        .find([',', '\n', '}', ']'])
                        .map(|e| value_start + e),
                };
                if let Some(end) = end {
                    text.replace_range(value_start..end, value);
                }
            }
            ManifestMutation::Delete { at, len } => {
                let start = at % text.len();
                let end = (start + len).min(text.len());
                if text.is_char_boundary(start) && text.is_char_boundary(end) {
                    text.replace_range(start..end, "");
                }
            }
        }
    }
    text
}

fn manifest_mutation() -> impl proptest::strategy::Strategy<Value = ManifestMutation> {
    use proptest::prelude::*;
    prop_oneof![
        5 => (any::<usize>(), prop::sample::select(&ABSURD_NUMBERS[..]))
            .prop_map(|(index, value)| ManifestMutation::Number { index, value }),
        2 => (any::<usize>(), prop::sample::select(&ODD_TEXTS[..]))
            .prop_map(|(index, value)| ManifestMutation::Text { index, value }),
        1 => (any::<usize>(), 1usize..40)
            .prop_map(|(at, len)| ManifestMutation::Delete { at, len }),
        5 => (prop::sample::select(&SIZING_FIELDS[..]), prop::sample::select(&ABSURD_NUMBERS[..]))
            .prop_map(|(key, value)| ManifestMutation::Field { key, value }),
    ]
}

/// The campaign's manifest mutations, kept running (proptest): a fitted MLP value monitor, a
/// nearest-neighbour novelty monitor and an ONNX monitor, with absurd dimensions, rules,
/// rates, kinds, names and cut spans, are refused naming the manifest, or load and run on
/// the arm's states. Never a panic or an allocation abort (which would end the process).
#[test]
fn a_mutated_manifest_is_refused_naming_it_or_loads_and_runs() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};

    let train = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    collect(train.path(), &[ProtocolKind::Demo], 40, 2);
    let episodes = load(&episode_files(train.path()).expect("ls"), |_| {}).expect("load");
    let mut manifests = Vec::new();
    for kind in [MonitorKind::Value, MonitorKind::Novelty] {
        let manifest = models
            .path()
            .join(format!("{}.monitor.json", <&str>::from(kind)));
        let config = FitConfig {
            hidden: vec![8],
            epochs: 1,
            ..FitConfig::new(kind)
        };
        let f = fit(&episodes, &config, &stem(&manifest), "train", |_| {}).expect("fit");
        save(&manifest, &f.manifest, &f.weights).expect("save");
        manifests.push(manifest);
    }
    let width = tests::lift_policy_width();
    manifests.push(tests::write_onnx_monitor(
        models.path(),
        "onnx",
        "value",
        &vec![0.01; width],
        &[0.0],
    ));
    let texts: Vec<String> = manifests
        .iter()
        .map(|m| std::fs::read_to_string(m).expect("read"))
        .collect();
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::Demo, 0);
    let mut states = Vec::new();
    for _ in 0..5 {
        let step = engine.step(None);
        states.push(step.record.expect("a step").obs_state);
    }

    let mut runner = TestRunner::new(Config {
        cases: 128,
        ..Config::default()
    });
    let strategy = (
        0..texts.len(),
        prop::collection::vec(manifest_mutation(), 1..4),
    );
    let mutated_path = models.path().join("mutated.monitor.json");
    let result = runner.run(&strategy, |(which, mutations)| {
        let text = mutate_manifest(&texts[which], &mutations);
        std::fs::write(&mutated_path, &text).expect("write");
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let file = MonitorFile::load(&mutated_path).map_err(|e| e.to_string())?;
            let mut monitor = RuntimeMonitor::new(file, engine.env()).map_err(|e| e.to_string())?;
            for state in &states {
                let mut state = state.clone();
                state.extend([0.0, 0.0, 0.1]); // the cube's offset, for monitors that read it
                if let Err(e) = monitor.assess(&state) {
                    return Err(e.to_string());
                }
            }
            Ok(())
        }));
        prop_assert!(
            outcome.is_ok(),
            "a panic on {mutations:?} of {}",
            manifests[which].display()
        );
        if let Ok(Err(message)) = outcome {
            prop_assert!(message.contains("mutated.monitor.json"), "{message}");
        }
        Ok(())
    });
    if let Err(failure) = result {
        panic!("{failure}");
    }
}

/// `monitor fit --members N`: a value monitor of N networks is one manifest and one weights
/// file, member k fitted as a single network from its own seed would be, and its value is
/// theirs averaged (before the squashing `tanh`); a manifest naming another number of
/// networks than its file holds, or none, or more than an ensemble may, is refused naming it.
#[test]
fn a_value_monitor_of_several_networks_averages_them_and_a_wrong_count_is_refused() {
    let train = tempfile::tempdir().expect("tempdir");
    let models = tempfile::tempdir().expect("tempdir");
    collect(train.path(), &[ProtocolKind::Demo], 710, 2);
    let episodes = load(&episode_files(train.path()).expect("ls"), |_| {}).expect("load");
    let fitted = |members: usize, seed: u64, name: &str| {
        let manifest = models.path().join(format!("{name}.monitor.json"));
        let config = FitConfig {
            members,
            seed,
            epochs: 5,
            ..FitConfig::new(MonitorKind::Value)
        };
        let f = fit(&episodes, &config, &stem(&manifest), "train", |_| {}).expect("fit");
        save(&manifest, &f.manifest, &f.weights).expect("save");
        manifest
    };
    let ensemble = fitted(3, 0, "ensemble");
    let text = std::fs::read_to_string(&ensemble).expect("read");
    assert!(text.contains("\"members\": 3"), "{text}");
    let singles: Vec<MonitorFile> = (0..3)
        .map(|k| {
            let path = fitted(
                1,
                tandem_monitor::mlp::member_seed(0, k),
                &format!("single{k}"),
            );
            let text = std::fs::read_to_string(&path).expect("read");
            assert!(
                !text.contains("\"members\""),
                "one network is the old file: {text}"
            );
            MonitorFile::load(&path).expect("a single network loads")
        })
        .collect();
    let ensemble = MonitorFile::load(&ensemble).expect("the ensemble loads");
    let width = ensemble.manifest.features.width();
    for state in [vec![0.0; width], vec![0.7; width], vec![-1.3; width]] {
        let value = |m: &MonitorFile| m.outputs(&state).expect("outputs").value.expect("V");
        let raw: Vec<f64> = singles.iter().map(|m| value(m).atanh()).collect();
        let mean = (raw.iter().sum::<f64>() / 3.0).tanh();
        assert!(
            (value(&ensemble) - mean).abs() < 1e-4,
            "V {} against the members' {raw:?} averaged: {mean}",
            value(&ensemble)
        );
        assert!(raw.iter().any(|r| (r - raw[0]).abs() > 1e-3), "{raw:?}");
    }

    for (name, members, problem) in [
        ("none", "0", "its mlp has 0 members (1 to 64)"),
        ("too-many", "65", "its mlp has 65 members (1 to 64)"),
        ("fewer-held", "4", "ensemble.safetensors"),
    ] {
        let path = models.path().join(format!("{name}.monitor.json"));
        let broken = text.replace("\"members\": 3", &format!("\"members\": {members}"));
        std::fs::write(&path, broken).expect("write");
        let error = MonitorFile::load(&path).err().expect("refused").to_string();
        assert!(
            error.contains(&format!("{name}.monitor.json")) && error.contains(problem),
            "{name}: {error}"
        );
    }
    // Nearest neighbours have no networks to average.
    let novelty = FitConfig {
        members: 2,
        ..FitConfig::new(MonitorKind::Novelty)
    };
    let error = fit(&episodes, &novelty, "novelty", "train", |_| {})
        .err()
        .expect("refused")
        .to_string();
    assert!(error.contains("nearest neighbours"), "{error}");
}
