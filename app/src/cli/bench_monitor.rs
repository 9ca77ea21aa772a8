//! `tandem bench monitor`: does the data this app collects do its job? For each task, three
//! training sets are collected by the scripted operators under the same step budget (VBT
//! episodes, success-only demos, HG-DAgger rounds); each built-in monitor is fitted on each
//! and evaluated on held-out policy rollouts (new seeds: the noisy policy with an injected
//! failure it does not recover from, and the same noise without one). Printed per training
//! set and monitor (and on the VBT and HG-DAgger sets together): the failures flagged at
//! least 1 s ahead, the false alarms on successful rollouts and the median lead, at the
//! monitor's stored rule (calibrated at fit time for 10 % false alarms: the figure a user
//! gets) and, as a ceiling only, at the best threshold of its held-out grid that keeps false
//! alarms at or below 10 % (chosen on the held-out set: optimistic).
//! Then the monitors on a learned policy's own failures (no injected failure): fitted on the
//! episodes of two rounds of the DAgger loop, evaluated on its policy's rollouts alone. The
//! `·roll` rows fit the VBT + HG-DAgger set and the loop's set again with the rule calibrated
//! on rollouts like the held-out ones, on seeds of their own (`monitor fit --calibrate-on`).
//! Then the speed figures: loading and deriving returns, fitting, loading a monitor file and
//! inference per step.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde_json::json;
use tandem_episode::WriteConfig;
use tandem_monitor::calibrate::{Calibration, DEFAULT_FALSE_ALARMS};
use tandem_monitor::data::{EpisodeData, episode_files, load};
use tandem_monitor::eval::{Evaluation, RuleFigures, evaluate};
use tandem_monitor::file::{MonitorFile, MonitorKind, save, stem};
use tandem_monitor::fit::{FitConfig, calibrate_on, fit};
use tandem_monitor::returns::{ReturnSpec, returns};
use tandem_monitor::runtime::RuntimeMonitor;
use tandem_policy::{PolicyChoice, PolicyPace};
use tandem_protocols::operator::{DAGGER_POLICY_NOISE, OperatorChoice, PolicyConfig};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::headless::record_episode;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

use super::dagger::{DaggerArgs, run_loop};

/// The most false alarms the target allows (DESIGN §7).
const FALSE_ALARM_TARGET: f64 = 0.1;
/// First seed of the training sets and of the held-out rollouts.
const TRAIN_SEED: u64 = 10_000;
const HELD_OUT_SEED: u64 = 50_000;

/// `count` seeds for the rollouts `bench monitor` calibrates rules on: from 60000, or after
/// every held-out seed (at most twice `held_out` from [`HELD_OUT_SEED`]) if those reach it,
/// so none is both.
fn calibration_seeds(bench: &MonitorBench, count: u64) -> std::ops::Range<u64> {
    let first = (HELD_OUT_SEED + 2 * bench.held_out).max(60_000);
    first..first + count
}

/// What `tandem bench monitor` runs.
pub struct MonitorBench<'a> {
    /// The tasks.
    pub tasks: Vec<TaskKind>,
    /// Control steps each training set may hold.
    pub budget: u64,
    /// Held-out rollouts of each kind (failing and clean).
    pub held_out: u64,
    /// BCVA's discount per step for the value monitors.
    pub gamma: f64,
    /// Scratch folder (the episodes and monitors are left there).
    pub dir: &'a Path,
    /// Also write every figure as JSON here.
    pub json: Option<&'a Path>,
}

impl MonitorBench<'_> {
    /// How each monitor is fitted: the defaults, with the bench's γ.
    fn config(&self, kind: MonitorKind) -> FitConfig {
        let mut config = FitConfig::new(kind);
        config.returns.gamma = self.gamma;
        config
    }
}

/// A training set: its name, protocol and policy, and whether only successes are kept.
struct TrainingSet {
    name: &'static str,
    protocol: ProtocolKind,
    successes_only: bool,
}

const TRAINING_SETS: [TrainingSet; 3] = [
    TrainingSet {
        name: "vbt",
        protocol: ProtocolKind::Vbt,
        successes_only: false,
    },
    TrainingSet {
        name: "success-only",
        protocol: ProtocolKind::Demo,
        successes_only: true,
    },
    TrainingSet {
        name: "hg-dagger",
        protocol: ProtocolKind::HgDagger,
        successes_only: false,
    },
];

/// The training sets also fitted together, as the goal asks.
const COMBINED: [&str; 2] = ["vbt", "hg-dagger"];

const KINDS: [MonitorKind; 3] = [
    MonitorKind::Value,
    MonitorKind::Failure,
    MonitorKind::Novelty,
];

pub fn run(bench: MonitorBench) -> anyhow::Result<()> {
    println!(
        "machine: {} · build: {} · budget {} steps per training set · {} failing + {} clean held-out rollouts per task · γ {}",
        super::bench::cpu_model(),
        super::bench::build_profile(),
        bench.budget,
        bench.held_out,
        bench.held_out,
        bench.gamma
    );
    let mut report = Vec::new();
    for &task in &bench.tasks {
        report.push(bench_task(&bench, task)?);
    }
    if let Some(path) = bench.json {
        let text = serde_json::to_string_pretty(&report)? + "\n";
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn bench_task(bench: &MonitorBench, task: TaskKind) -> anyhow::Result<serde_json::Value> {
    let root = bench.dir.join(task.name());
    println!("\n{}", task.name());
    let held_out = root.join("held-out");
    collect_injected(
        &held_out,
        task,
        HELD_OUT_SEED..HELD_OUT_SEED + bench.held_out,
    )?;
    let (test, failures) = held_out_rollouts(&held_out)?;
    println!(
        "  held out: {} rollouts, {failures} failing, {} successful",
        test.len(),
        test.len() - failures
    );
    println!(
        "  {:<13} {:<8} {:>10} {:>7} {:>7} │ {:>10} {:>7} {:>7}  stored (calibrated) rule │ ceiling: best held-out grid cell (false alarms ≤ 10 %)",
        "training set", "monitor", "≥1 s ahead", "false", "lead", "≥1 s ahead", "false", "lead"
    );
    let mut sets = Vec::new();
    let mut all_files = Vec::new();
    let mut combined = Vec::new();
    for set in &TRAINING_SETS {
        let dir = root.join(set.name);
        let expert = PolicyConfig {
            noise: None,
            inject: None,
        };
        let steps = collect(
            &dir,
            task,
            set.protocol,
            PolicyChoice::Scripted(expert),
            TRAIN_SEED..u64::MAX,
            Some((bench.budget, set.successes_only)),
        )?;
        let train = read(&dir, |e| !set.successes_only || e.outcome.success)?;
        all_files.extend(train.iter().map(|e| e.path.clone()));
        sets.push(bench_set(bench, set.name, &train, steps, &dir, &test, None));
        if COMBINED.contains(&set.name) {
            combined.extend(train);
        }
    }
    // The goal: a monitor fitted on the app's VBT and HG-DAgger data together.
    let name = "vbt+hg-dagger";
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let steps = combined.iter().map(|e| e.steps.len() as u64).sum();
    sets.push(bench_set(bench, name, &combined, steps, &dir, &test, None));
    // The same, its rule calibrated on rollouts like the held-out ones (other seeds).
    let calibration = root.join("calibration");
    collect_injected(&calibration, task, calibration_seeds(bench, bench.held_out))?;
    let rollouts = read(&calibration, |_| true)?;
    let dir = root.join("vbt+hg-dagger-calibrated");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    sets.push(bench_set(
        bench,
        "vbt+hg ·roll",
        &combined,
        steps,
        &dir,
        &test,
        Some(&rollouts),
    ));
    let learned = bench_learned(bench, task, &root)?;
    let speed = speed(bench, task, &root, &all_files, &test)?;
    Ok(json!({
        "task": task.name(),
        "held_out": { "rollouts": test.len(), "failing": failures },
        "training_sets": sets,
        "learned_policy": learned,
        "speed": speed,
    }))
}

/// Rounds of the DAgger loop whose policy's own rollouts [`bench_learned`] judges the
/// monitors on.
const LEARNED_ROUNDS: u32 = 2;

/// The monitors on a learned policy's own failures, with no injected failure at all: the
/// loop of `tandem dagger` (10 demos, [`LEARNED_ROUNDS`] HG-DAgger rounds of 10 episodes)
/// gives the training set, and its last policy driving alone on twice the held-out seeds
/// (its successes and its own failures) the test.
fn bench_learned(
    bench: &MonitorBench,
    task: TaskKind,
    root: &Path,
) -> anyhow::Result<serde_json::Value> {
    let out = root.join("learned");
    let loop_args = DaggerArgs {
        task,
        rounds: LEARNED_ROUNDS,
        demos: 10,
        episodes_per_round: 10,
        protocol: ProtocolKind::HgDagger,
        out: out.join("loop"),
        eval_episodes: 1,
        eval_seed: DaggerArgs::HELD_OUT_SEED,
        seed: TRAIN_SEED,
        jobs: 2,
        steps: tandem_policy::fit::FitConfig::default().steps,
        weight_interventions: 1.0,
        members: None,
        json: None,
        calibration_episodes: DaggerArgs::CALIBRATION_EPISODES,
        calibration_seed: DaggerArgs::CALIBRATION_SEED,
    };
    let started = Instant::now();
    let rounds = run_loop(&loop_args, false)?;
    let policy = rounds
        .last()
        .context("the loop ran no round")?
        .policy
        .clone();
    let mut train = Vec::new();
    for round in 0..=LEARNED_ROUNDS {
        let episodes = out
            .join("loop")
            .join(format!("round-{round}"))
            .join("episodes");
        train.extend(read(&episodes, |_| true)?);
    }
    eprintln!(
        "  ran the DAgger loop ({LEARNED_ROUNDS} hg_dagger rounds, {} episodes) in {:.1} s",
        train.len(),
        started.elapsed().as_secs_f64()
    );
    let held_out = out.join("held-out");
    let seeds = HELD_OUT_SEED..HELD_OUT_SEED + 2 * bench.held_out;
    collect(
        &held_out,
        task,
        ProtocolKind::Demo,
        PolicyChoice::File(policy.clone()),
        seeds,
        None,
    )?;
    let (test, failures) = held_out_rollouts(&held_out)?;
    println!(
        "  the loop's policy alone on {} held-out seeds: {failures} of its own failures, {} successes (no injected failure)",
        test.len(),
        test.len() - failures
    );
    let steps = train.iter().map(|e| e.steps.len() as u64).sum();
    let set = bench_set(bench, "learned loop", &train, steps, &out, &test, None);
    // The same monitors, their rules calibrated on the policy's own rollouts (other seeds).
    let calibration = out.join("calibration");
    let seeds = calibration_seeds(bench, 2 * bench.held_out);
    collect(
        &calibration,
        task,
        ProtocolKind::Demo,
        PolicyChoice::File(policy),
        seeds,
        None,
    )?;
    let rollouts = read(&calibration, |_| true)?;
    let calibrated_dir = out.join("calibrated");
    std::fs::create_dir_all(&calibrated_dir)
        .with_context(|| format!("creating {}", calibrated_dir.display()))?;
    let calibrated = bench_set(
        bench,
        "loop ·roll",
        &train,
        steps,
        &calibrated_dir,
        &test,
        Some(&rollouts),
    );
    Ok(json!({
        "rounds": LEARNED_ROUNDS,
        "held_out": { "rollouts": test.len(), "failing": failures },
        "training_set": set,
        "calibrated_on_rollouts": calibrated,
    }))
}

/// Fits every kind on one training set, evaluates each at its stored (calibrated) rule and at
/// the held-out grid's best cell, prints a row per kind and returns the figures.
fn bench_set(
    bench: &MonitorBench,
    name: &str,
    train: &[EpisodeData],
    steps: u64,
    dir: &Path,
    test: &[EpisodeData],
    calibration: Option<&[EpisodeData]>,
) -> serde_json::Value {
    let mut monitors = Vec::new();
    for kind in KINDS {
        let label = format!("  {name:<13} {:<8}", <&str>::from(kind));
        let figures = match fit_and_evaluate(train, &bench.config(kind), dir, test, calibration) {
            Ok((e, calibration)) => {
                let best = best_within_target(&e);
                println!("{label} {} │ {}", row(Some(&e.at_rule)), row(best));
                json!({
                    "monitor": <&str>::from(kind),
                    "calibration": calibration,
                    "at_rule": e.at_rule,
                    "best_within_false_alarm_target": best,
                })
            }
            Err(e) => {
                println!("{label} cannot fit: {e}");
                json!({ "monitor": <&str>::from(kind), "error": e.to_string() })
            }
        };
        monitors.push(figures);
    }
    json!({
        "training_set": name,
        "episodes": train.len(),
        "steps": steps,
        "monitors": monitors,
    })
}

/// Records the rollouts the injected rows are judged (and calibrated) on into `dir`, one of
/// each per seed: the failing policy under labelling (which never corrects it), and the same
/// noise in a plain rollout without the injected failure.
fn collect_injected(dir: &Path, task: TaskKind, seeds: std::ops::Range<u64>) -> anyhow::Result<()> {
    let failing = PolicyConfig {
        noise: None,
        inject: None,
    };
    let clean = PolicyConfig {
        noise: Some(DAGGER_POLICY_NOISE),
        inject: None,
    };
    for (protocol, policy) in [
        (ProtocolKind::DaggerLabel, failing),
        (ProtocolKind::Demo, clean),
    ] {
        let policy = PolicyChoice::Scripted(policy);
        collect(dir, task, protocol, policy, seeds.clone(), None)?;
    }
    Ok(())
}

/// Records episodes of `protocol` from the seeds in order into `dir`: all of them, or, with
/// a `(budget, successes_only)`, until the steps kept reach the budget (the episode that
/// crosses it is kept whole). Returns the steps kept.
fn collect(
    dir: &Path,
    task: TaskKind,
    protocol: ProtocolKind,
    policy: PolicyChoice,
    seeds: std::ops::Range<u64>,
    budget: Option<(u64, bool)>,
) -> anyhow::Result<u64> {
    let spec = |seed| SessionSpec {
        task,
        seed,
        protocol,
        operator: OperatorChoice::Expert,
        policy: policy.clone(),
        dataset: dir.to_path_buf(),
        policy_pace: PolicyPace::Unpaced,
        ..SessionSpec::default()
    };
    let (dataset, _) = spec(seeds.start).open_dataset()?;
    let started = Instant::now();
    let (mut kept, mut episodes) = (0u64, 0u32);
    for seed in seeds {
        if budget.is_some_and(|(steps, _)| kept >= steps) {
            break;
        }
        let (mut engine, _) = spec(seed).engine(None, None)?;
        let recorded = record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {})?;
        let success = matches!(recorded.summary.ending, Ending::Success);
        if budget.is_some_and(|(_, successes_only)| successes_only && !success) {
            continue;
        }
        kept += u64::from(recorded.summary.steps);
        episodes += 1;
    }
    eprintln!(
        "  collected {episodes} {} episodes ({kept} steps) in {:.1} s",
        protocol.name(),
        started.elapsed().as_secs_f64()
    );
    Ok(kept)
}

/// The held-out rollouts in `dir`, and how many of them failed.
fn held_out_rollouts(dir: &Path) -> anyhow::Result<(Vec<EpisodeData>, usize)> {
    let test = read(dir, |_| true)?;
    let failures = test.iter().filter(|e| !e.outcome.success).count();
    Ok((test, failures))
}

/// The episodes of `dir` that `keep` keeps.
fn read(dir: &Path, keep: impl Fn(&EpisodeData) -> bool) -> anyhow::Result<Vec<EpisodeData>> {
    let files = episode_files(dir).with_context(|| format!("listing {}", dir.display()))?;
    let mut episodes = load(&files, |_| {})?;
    episodes.retain(keep);
    Ok(episodes)
}

/// Fits, saves and loads a monitor as `monitor fit` does (`--calibrate-on` with
/// `calibration`'s rollouts), and evaluates it on `test`; with how its rule was calibrated.
fn fit_and_evaluate(
    train: &[EpisodeData],
    config: &FitConfig,
    dir: &Path,
    test: &[EpisodeData],
    calibration: Option<&[EpisodeData]>,
) -> anyhow::Result<(Evaluation, Option<Calibration>)> {
    let manifest = manifest_path(dir, config.kind);
    let fitted = match calibration {
        Some(rollouts) => {
            let budget = config.false_alarms.unwrap_or(DEFAULT_FALSE_ALARMS);
            let config = FitConfig {
                false_alarms: None,
                ..config.clone()
            };
            let mut fitted = fit(train, &config, &stem(&manifest), "bench", |_| {})?;
            let source = rollouts
                .first()
                .and_then(|e| e.path.parent())
                .map_or_else(|| "calibration".into(), |d| d.display().to_string());
            calibrate_on(&mut fitted, rollouts, budget, &source)?;
            fitted
        }
        None => fit(train, config, &stem(&manifest), "bench", |_| {})?,
    };
    save(&manifest, &fitted.manifest, &fitted.weights)?;
    let monitor = MonitorFile::load(&manifest)?;
    Ok((evaluate(&monitor, test)?, monitor.manifest.calibration))
}

fn manifest_path(dir: &Path, kind: MonitorKind) -> PathBuf {
    dir.join(format!("{}.monitor.json", <&str>::from(kind)))
}

/// The grid cell with the most failures flagged a second ahead among those with at most
/// 10 % false alarms.
fn best_within_target(e: &Evaluation) -> Option<&RuleFigures> {
    e.grid
        .cells
        .iter()
        .flatten()
        .filter(|c| c.false_alarm_rate <= FALSE_ALARM_TARGET)
        .fold(None, |best: Option<&RuleFigures>, c| match best {
            Some(b) if b.recall_1s_ahead >= c.recall_1s_ahead => Some(b),
            _ => Some(c),
        })
}

/// `≥1 s ahead · false alarms · median lead` of one rule.
fn row(figures: Option<&RuleFigures>) -> String {
    match figures {
        None => format!("{:>10} {:>7} {:>7}", "-", "-", "-"),
        Some(f) => format!(
            "{:>9.0} % {:>5.0} % {:>7}",
            100.0 * f.recall_1s_ahead,
            100.0 * f.false_alarm_rate,
            f.median_lead_s
                .map_or("-".to_string(), |s| format!("{s:.2} s"))
        ),
    }
}

/// Loading and deriving returns for the training episodes, fitting each kind on them,
/// loading a monitor file and running it per step, scaled to 100 episodes where a target
/// is per 100.
fn speed(
    bench: &MonitorBench,
    task: TaskKind,
    root: &Path,
    files: &[PathBuf],
    test: &[EpisodeData],
) -> anyhow::Result<serde_json::Value> {
    let started = Instant::now();
    let episodes = load(files, |_| {})?;
    let _ = returns(&episodes, &ReturnSpec::default(), None);
    let load_s = started.elapsed().as_secs_f64();
    let per_100 = |s: f64| s * 100.0 / episodes.len().max(1) as f64;
    println!(
        "  speed: {} episodes loaded and their returns derived in {:.2} s ({:.2} s per 100)",
        episodes.len(),
        load_s,
        per_100(load_s)
    );
    let env = Env::new(EnvConfig::new(task, 0))?;
    let mut kinds = Vec::new();
    for kind in KINDS {
        let manifest = manifest_path(&root.join("all"), kind);
        std::fs::create_dir_all(root.join("all"))?;
        let started = Instant::now();
        let fitted = match fit(
            &episodes,
            &bench.config(kind),
            &stem(&manifest),
            "all",
            |_| {},
        ) {
            Ok(f) => f,
            Err(e) => {
                println!("  {:<8} cannot fit on all of them: {e}", <&str>::from(kind));
                continue;
            }
        };
        let fit_s = started.elapsed().as_secs_f64();
        save(&manifest, &fitted.manifest, &fitted.weights)?;
        let started = Instant::now();
        let file = MonitorFile::load(&manifest)?;
        let features = file.manifest.features.clone();
        let mut monitor = RuntimeMonitor::new(file, &env)?;
        let load_ms = started.elapsed().as_secs_f64() * 1e3;
        let mut steps = Vec::new();
        for e in test {
            steps.extend(e.states_for(&features.objects, &features.yaw_symmetry)?);
        }
        let started = Instant::now();
        for state in &steps {
            monitor.assess(state)?;
        }
        let step_us = started.elapsed().as_secs_f64() * 1e6 / steps.len().max(1) as f64;
        println!(
            "  {:<8} fit {:.2} s ({:.2} s per 100 episodes) · file loaded in {:.1} ms · {:.0} µs per step over {} steps",
            <&str>::from(kind),
            fit_s,
            per_100(fit_s),
            load_ms,
            step_us,
            steps.len()
        );
        kinds.push(json!({
            "monitor": <&str>::from(kind),
            "fit_s": fit_s,
            "fit_s_per_100_episodes": per_100(fit_s),
            "load_ms": load_ms,
            "inference_us_per_step": step_us,
        }));
    }
    Ok(json!({
        "episodes": episodes.len(),
        "load_and_returns_s": load_s,
        "load_and_returns_s_per_100_episodes": per_100(load_s),
        "monitors": kinds,
    }))
}
