//! `tandem bench policy`: what a learned policy costs the loop. The WebSocket round trip on
//! localhost (to a Rust server answering at once, or to `--server URL`) with a state-only
//! observation and with two 224×224 images; in-process inference per step (the built-in
//! MLP, and an ONNX policy with `--onnx FILE`); the control loop's overruns in real time
//! with a server that takes 100 ms; and `eval`'s rate with two jobs against one.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use indicatif::ProgressBar;
use tandem_command::Action;
use tandem_monitor::features::{FeatureSpec, ObjectPose, task_state};
use tandem_monitor::mlp::{Ensemble, Mlp};
use tandem_policy::PolicyChoice;
use tandem_policy::action::{ActionLayout, ChunkSchedule};
use tandem_policy::client::PolicyClient;
use tandem_policy::manifest::{
    ActionSpec, FORMAT_VERSION, GRIPPER_WIDTH, Manifest, PolicyModel, Provenance,
};
use tandem_policy::networks::Networks;
use tandem_policy::observation::{Frame, Image, Observation};
use tandem_policy::server::{Answer, PolicyServer};
use tandem_policy::source::{FilePolicy, PolicySource};
use tandem_policy::wire::{self, Value};
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::ProtocolKind;
use tandem_protocols::stats::Rolling;
use tandem_session::SessionSpec;
use tandem_session::runner::SessionRunner;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::task::TaskKind;

/// Options of `tandem bench policy`.
#[derive(Args, Debug)]
pub struct BenchPolicyArgs {
    /// Measure the round trip to this server too (e.g. `examples/python/policy_server.py`).
    #[arg(long)]
    server: Option<String>,
    /// An ONNX policy file (`NAME.policy.json`) to time in-process.
    #[arg(long)]
    onnx: Option<std::path::PathBuf>,
    /// Requests per round-trip figure.
    #[arg(long, default_value_t = 500)]
    requests: usize,
    /// Seconds of real-time control with the 100 ms server.
    #[arg(long, default_value_t = 10)]
    seconds: u64,
    /// Episodes of the `eval` rate figure (per job count).
    #[arg(long, default_value_t = 8)]
    episodes: u64,
}

pub fn run(args: BenchPolicyArgs) -> anyhow::Result<()> {
    let env = Env::new(EnvConfig::new(TaskKind::Lift, 0))?;
    println!(
        "policy round trip (WebSocket on localhost, {} requests):",
        args.requests
    );
    let echo = PolicyServer::start(Value::Map(Vec::new()), |_| {
        Answer::Reply(wire::reply_value(&[0.0; 9], 1, 9, 0.0))
    })?;
    let mut servers = vec![("Rust server, answering at once".to_string(), echo.url())];
    if let Some(url) = &args.server {
        servers.push((url.clone(), url.clone()));
    }
    for (name, url) in &servers {
        for (what, cameras) in [("state only", 0), ("two 224×224 images", 2)] {
            let (p50, p99) = round_trip(url, &observation(&env, cameras), args.requests)
                .with_context(|| format!("measuring {url}"))?;
            let goal = if cameras == 0 { 2.0 } else { 10.0 };
            println!(
                "  {name:<32} {what:<20} p50 {p50:6.2} ms · p99 {p99:6.2} ms   (goal ≤ {goal} ms p50)"
            );
        }
    }
    drop(echo);

    println!("in-process inference per step (the policy's own call):");
    let scratch = tempfile::tempdir().context("creating a scratch folder")?;
    let mlp_policy = write_mlp_policy(&env, scratch.path())?;
    let mut files = vec![("built-in MLP 128×128", mlp_policy.clone())];
    if let Some(onnx) = &args.onnx {
        files.push(("ONNX", onnx.clone()));
    }
    for (name, path) in files {
        let mut policy = FilePolicy::load(&path)?;
        policy.check(&env)?;
        let shown = policy_observation(&env, &policy);
        let mut times = Rolling::new(4096);
        for _ in 0..2000 {
            let started = Instant::now();
            policy.infer(&shown)?;
            times.push(started.elapsed().as_secs_f64() * 1e6);
        }
        println!(
            "  {name:<22} p50 {:7.1} µs · p99 {:7.1} µs   (goal ≤ 1000 µs)   {}",
            times.percentile(0.5),
            times.percentile(0.99),
            path.display()
        );
    }

    println!(
        "the control loop in real time with a server that takes 100 ms ({} s):",
        args.seconds
    );
    let slow = PolicyServer::start(Value::Map(Vec::new()), |_| {
        std::thread::sleep(Duration::from_millis(100));
        Answer::Reply(wire::reply_value(&[0.0; 9], 1, 9, 100.0))
    })?;
    let spec = SessionSpec {
        protocol: ProtocolKind::HgDagger,
        operator: OperatorChoice::Expert,
        policy: PolicyChoice::Server(slow.url()),
        dataset: scratch.path().join("unused"),
        ..SessionSpec::default()
    };
    let (session, _) = spec.build(None, None)?;
    let runner = SessionRunner::spawn(session, 1.0)?;
    std::thread::sleep(Duration::from_secs(args.seconds));
    let stats = runner.view().stats.clone();
    drop(runner);
    println!(
        "  {} steps · overruns {} (goal 0) · step p50 {:.2} ms · p99 {:.2} ms · jitter p99 {:.2} ms",
        stats.steps, stats.overruns, stats.step_p50_ms, stats.step_p99_ms, stats.jitter_p99_ms
    );
    drop(slow);

    println!(
        "eval's rate, the built-in MLP driving lift alone ({} episodes each):",
        args.episodes
    );
    let spec = SessionSpec {
        protocol: ProtocolKind::Demo,
        operator: OperatorChoice::Expert,
        policy: PolicyChoice::File(mlp_policy),
        ..SessionSpec::default()
    };
    let mut rates = Vec::new();
    for jobs in [1, 2] {
        let bar = ProgressBar::hidden();
        let started = Instant::now();
        let rollouts = super::eval::rollouts(
            &spec,
            0..args.episodes,
            jobs,
            super::record::CameraChoice::None,
            None,
            &bar,
        )?;
        let seconds = started.elapsed().as_secs_f64();
        let steps: u64 = rollouts.iter().map(|r| u64::from(r.steps)).sum();
        let rate = steps as f64 / seconds;
        println!("  --jobs {jobs}: {rate:7.0} control steps/s ({seconds:.1} s)");
        rates.push(rate);
    }
    println!(
        "  ratio {:.2} (goal ≥ 1.8 on two cores)",
        rates[1] / rates[0]
    );
    Ok(())
}

/// The round trip's median and 99th percentile (ms) of `requests` requests of `shown`.
fn round_trip(url: &str, shown: &Observation, requests: usize) -> anyhow::Result<(f64, f64)> {
    let mut client = PolicyClient::connect(url, Duration::from_secs(5))?;
    let mut times = Rolling::new(requests.max(1));
    for i in 0..requests + 20 {
        let started = Instant::now();
        // Encoding is part of the round trip the control loop's policy thread pays.
        let message = wire::pack(&wire::observation_value(shown));
        let reply = client.infer(&message, Duration::from_secs(5))?;
        wire::reply(&reply)?;
        if i >= 20 {
            times.push(started.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok((times.percentile(0.5), times.percentile(0.99)))
}

/// An observation of `env` with `cameras` black 224×224 images.
fn observation(env: &Env, cameras: usize) -> Observation {
    let state = env.observation().to_vector();
    let image = Image {
        width: 224,
        height: 224,
        pixels: vec![0; 224 * 224 * 3],
    };
    Observation {
        step: 0,
        frames: vec![Frame {
            state,
            objects: vec![0.0; 3],
            images: vec![image; cameras],
        }],
        history: 1,
        cameras: (0..cameras).map(|i| format!("camera{i}")).collect(),
        prompt: env.task().instruction().to_string(),
    }
}

/// What `policy` is shown of `env` (its state and the objects it reads).
fn policy_observation(env: &Env, policy: &FilePolicy) -> Observation {
    let objects = policy.manifest().features.objects_width();
    Observation {
        frames: vec![Frame {
            state: env.observation().to_vector(),
            objects: vec![0.0; objects],
            images: Vec::new(),
        }],
        ..observation(env, 0)
    }
}

/// A built-in MLP policy for the built-in arm at lift, its weights random (what it costs,
/// not what it does), written into `dir`.
fn write_mlp_policy(env: &Env, dir: &std::path::Path) -> anyhow::Result<std::path::PathBuf> {
    let state = env.observation().to_vector();
    let symmetry = tandem_sim::task::TaskKind::Lift.object_yaw_symmetry();
    let cube = ObjectPose::new([0.5, 0.0, 0.025], [0.0, 0.0, 0.0, 1.0]);
    let with_objects = task_state(&state, &[cube], symmetry);
    let objects = vec!["cube".to_string()];
    let features = FeatureSpec::fit(
        std::iter::once(with_objects.as_slice()),
        &env.description().name,
        "lift",
        &objects,
        symmetry,
    )?;
    let hidden = vec![128, 128];
    // As `tandem policy fit` fits them: a motion network and a gripper network.
    let inputs = features.names.clone();
    let blind = inputs.iter().position(|n| n == GRIPPER_WIDTH);
    let networks = Networks::new(
        Ensemble::new(vec![Mlp::new(features.width(), &hidden, Action::LEN, 0)]),
        blind.map(|b| (Mlp::new(features.width(), &hidden, Action::LEN, 1), b)),
    );
    std::fs::write(dir.join("bench.safetensors"), networks.to_bytes()?)?;
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        features,
        inputs,
        history: 1,
        actions: ActionSpec {
            layout: ActionLayout::Twist,
            frame: tandem_command::CommandFrame::World,
            horizon: 1,
            schedule: ChunkSchedule::default(),
            mean: Vec::new(),
            std: Vec::new(),
            binary_gripper: None,
        },
        control_hz: env.config().control_hz,
        model: PolicyModel::Mlp {
            weights: "bench.safetensors".into(),
            hidden,
            members: 1,
            gripper_network: blind.is_some(),
        },
        provenance: Provenance::default(),
    };
    let path = dir.join("bench.policy.json");
    manifest.write(&path)?;
    Ok(path)
}
