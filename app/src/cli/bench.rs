//! `tandem bench`: performance figures, printed with the machine and build they came from.

use std::time::Instant;
use strum::IntoEnumIterator;

use anyhow::Context;
use clap::{Args, Subcommand};
use indicatif::HumanBytes;
use tandem_protocols::camera_feed::CameraFeed;
use tandem_protocols::engine::Engine;
use tandem_protocols::operator::{OperatorChoice, Operators};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::SessionSpec;
use tandem_session::dataset::Dataset;
use tandem_session::headless::run_episode;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::rollout::run_expert;
use tandem_sim::task::TaskKind;

use super::args::parse_protocol;
use crate::render_feed::{CameraPacing, RenderedFeed};

/// Options of `tandem bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchTarget,
}

#[derive(Subcommand, Debug)]
enum BenchTarget {
    /// Control steps per second of lift and door driven by the expert through the IK
    /// controller (500 Hz physics, 20 Hz control, no cameras, one thread).
    Sim {
        /// Episodes per task.
        #[arg(long, default_value_t = 5)]
        episodes: u64,
        /// Also render every task camera at each control step (headless, 640×360 colour,
        /// read back to the CPU), as a recording with images does.
        #[arg(long)]
        cameras: bool,
        /// With `--cameras`, also render and read back metric depth images.
        #[arg(long, requires = "cameras")]
        depth: bool,
        /// Also run every episode through the step engine under this protocol (scripted
        /// operators, no recording) and print its figure beside the bare loop's.
        #[arg(long, value_parser = parse_protocol, conflicts_with = "cameras")]
        protocol: Option<ProtocolKind>,
    },
    /// Episode writer throughput (two 640×360 rgb8 cameras at 20 Hz plus state) for lz4,
    /// zstd-1 and no compression; finish time; size against payload; dataset listing time.
    Record {
        /// Control steps per episode (20 Hz).
        #[arg(long, default_value_t = 400)]
        steps: u32,
        /// Episodes in the listing benchmark's folder.
        #[arg(long, default_value_t = 10_000)]
        listing: usize,
        /// Seconds of a run paced at 20 Hz like a live session (0 = skip; the ten-minute figure is 600).
        #[arg(long, default_value_t = 0)]
        live: u32,
        /// Where to write the scratch files (a real disk, not tmpfs, for honest figures).
        #[arg(long, default_value = ".")]
        dir: std::path::PathBuf,
    },
    /// The replay's seek: an episode of at least `--gb` GB (two 640×360 cameras, lz4)
    /// opened as the browser opens it, then every camera's image and the scene at steps
    /// spread over it.
    Seek {
        /// Size of the episode (GB).
        #[arg(long, default_value_t = 1.0)]
        gb: f64,
        /// Steps to seek to.
        #[arg(long, default_value_t = 200)]
        seeks: usize,
        /// Where to write the episode (a real disk, not tmpfs, for honest figures).
        #[arg(long, default_value = ".")]
        dir: std::path::PathBuf,
    },
    /// The rewind history's cost: a snapshot of the world per control step (its time) and
    /// the memory the window's 10 s of them take, on lift and door driven by the expert.
    Rewind,
    /// The learning outcome: the built-in monitors fitted on VBT, success-only and HG-DAgger
    /// data of equal step budgets, evaluated on held-out failing and clean policy rollouts;
    /// then loading, fitting and inference speed.
    Monitor {
        /// Task: lift or door (default: both).
        #[arg(long, value_parser = super::args::parse_task)]
        task: Option<TaskKind>,
        /// Control steps each training set may hold.
        #[arg(long, default_value_t = 8000)]
        budget: u64,
        /// Held-out rollouts of each kind (failing and clean).
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
        held_out: u64,
        /// BCVA's discount per step for the value monitors.
        #[arg(long, default_value_t = tandem_monitor::returns::ReturnSpec::default().gamma, value_parser = super::monitor::parse_gamma)]
        gamma: f64,
        /// Scratch folder for the episodes and monitors (default: a temporary one, removed).
        #[arg(long)]
        dir: Option<std::path::PathBuf>,
        /// Also write every figure as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// What a learned policy costs the loop: the WebSocket round trip (state only, two
    /// 224×224 images), in-process inference per step, the control loop's overruns with a
    /// 100 ms server, and `eval --jobs 2` against `--jobs 1`.
    Policy(super::bench_policy::BenchPolicyArgs),
    /// What the DAgger rounds buy: the loop of `tandem dagger` on each task against
    /// behaviour cloning on as many human-labelled steps of demos, on held-out seeds.
    Dagger(super::bench_dagger::BenchDaggerArgs),
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchTarget::Sim {
            episodes,
            cameras: _,
            depth: _,
            protocol: Some(protocol),
        } => bench_engine(episodes, protocol),
        BenchTarget::Sim {
            episodes,
            cameras,
            depth,
            protocol: None,
        } => bench_sim(episodes, cameras.then_some(depth)),
        BenchTarget::Rewind => bench_rewind(),
        BenchTarget::Policy(args) => super::bench_policy::run(args),
        BenchTarget::Dagger(args) => super::bench_dagger::run(args),
        BenchTarget::Seek { gb, seeks, dir } => super::bench_record::seek(gb, seeks, &dir),
        BenchTarget::Record {
            steps,
            listing,
            live,
            dir,
        } => super::bench_record::run(super::bench_record::RecordBench {
            steps,
            listing,
            live_seconds: live,
            dir: &dir,
        }),
        BenchTarget::Monitor {
            task,
            budget,
            held_out,
            gamma,
            dir,
            json,
        } => {
            let scratch = tempfile::tempdir().context("creating a scratch folder")?;
            super::bench_monitor::run(super::bench_monitor::MonitorBench {
                tasks: task.map_or_else(|| TaskKind::iter().collect(), |t| vec![t]),
                budget,
                held_out,
                gamma,
                dir: dir.as_deref().unwrap_or(scratch.path()),
                json: json.as_deref(),
            })
        }
    }
}

/// Snapshot time per control step and the resident memory of a full rewind history.
fn bench_rewind() -> anyhow::Result<()> {
    let hz = EnvConfig::new(TaskKind::Lift, 0).control_hz;
    let keep = (tandem_session::REWIND_HISTORY_S * hz as f32) as usize;
    println!(
        "rewind history: {keep} snapshots ({} s at {hz} Hz), the expert driving",
        tandem_session::REWIND_HISTORY_S
    );
    println!("task    snapshot µs (median / max)   memory of the history");
    for task in TaskKind::iter() {
        let mut env = Env::new(EnvConfig::new(task, 0)).context("building the task")?;
        let mut expert = Expert::new(&env, ExpertConfig::default())?;
        let before = resident_bytes();
        let mut history = std::collections::VecDeque::with_capacity(keep);
        let mut times = Vec::with_capacity(keep);
        while history.len() < keep {
            let action = expert.act(&env);
            let status = env.step(&action.command);
            let started = Instant::now();
            history.push_back(env.snapshot());
            times.push(started.elapsed().as_secs_f64() * 1e6);
            if status.success || status.failure.is_some_and(|f| f.is_terminal()) {
                env.reset(env.config().seed + 1)?;
                expert = Expert::new(&env, ExpertConfig::default())?;
            }
        }
        let after = resident_bytes();
        times.sort_by(f64::total_cmp);
        println!(
            "{:<6}  {:>8.1} / {:<8.1}            {}",
            task.name(),
            times[times.len() / 2],
            times.last().copied().unwrap_or(0.0),
            match (before, after) {
                (Some(b), Some(a)) => format!(
                    "{} ({} per snapshot)",
                    HumanBytes(a.saturating_sub(b)),
                    HumanBytes(a.saturating_sub(b) / keep as u64)
                ),
                _ => "not measured (no /proc/self/statm)".into(),
            }
        );
        drop(history);
    }
    bench_branch()
}

/// The stall of R while recording: the take closed, its steps before the rewind point
/// copied into the branch's file (two 640×360 test-pattern cameras, lz4), after takes of
/// growing length.
fn bench_branch() -> anyhow::Result<()> {
    use tandem_protocols::camera_feed::TestPatternFeed;
    use tandem_session::{Session, SessionRequest};
    println!("rewind while recording (2 s back; lift, two 640×360 test-pattern cameras, lz4):");
    println!("take     branch started in   prefix copied in (stepping on)   parent file");
    for seconds in [5u32, 10, 15] {
        let scratch = tempfile::tempdir().context("creating a scratch folder")?;
        let env = Env::new(EnvConfig::new(TaskKind::Lift, 0))?;
        // No one drives, so the task never ends the take: the robot holds still.
        let operators = Operators {
            policy: None,
            human: None,
        };
        let engine = Engine::new(env, ProtocolKind::Demo.build(), operators)
            .with_cameras(Some(Box::new(TestPatternFeed)));
        let (dataset, _) = Dataset::open(scratch.path(), "lift", "demo")?;
        let mut session = Session::new(engine, dataset, tandem_episode::WriteConfig::default());
        session.handle(SessionRequest::StartRecording);
        let hz = session.env().config().control_hz;
        while session.env().step_index() < seconds * hz {
            session.step();
            anyhow::ensure!(
                session.saved().is_empty() && session.is_running(),
                "the take ended before {seconds} s"
            );
        }
        let started = Instant::now();
        session.handle(SessionRequest::Rewind(2.0));
        let ms = started.elapsed().as_secs_f64() * 1e3;
        let mut stepped = 0;
        while session.copying_prefix() {
            if session.is_running() {
                session.step();
                stepped += 1;
            } else {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
        let copied = started.elapsed().as_secs_f64() * 1e3;
        // The parent goes to the trash at the step after its branch holds its steps.
        session.step();
        let parent = tandem_episode::trash::trashed(scratch.path())
            .first()
            .and_then(|p| std::fs::metadata(p).ok())
            .map_or(0, |m| m.len());
        println!(
            "{seconds:>3} s    {ms:>10.0} ms       {copied:>7.0} ms ({stepped} steps)       {}",
            HumanBytes(parent)
        );
    }
    Ok(())
}

/// This process's resident memory (bytes), from Linux's `/proc/self/statm`.
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// `cameras`: `None` for none, `Some(depth)` to render every task camera.
fn bench_sim(episodes: u64, cameras: Option<bool>) -> anyhow::Result<()> {
    println!(
        "machine: {} · {} cores · build: {}",
        cpu_model(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        build_profile()
    );
    let mut feed = match cameras {
        Some(depth) => {
            let feed = RenderedFeed::headless(depth, CameraPacing::Burst)
                .context("starting the headless renderer")?;
            println!(
                "cameras: every task camera, 640×360 rgb8{}, on {}",
                if depth { " + depth" } else { "" },
                feed.adapter()
            );
            Some(feed)
        }
        None => {
            println!("cameras: none");
            None
        }
    };
    println!(
        "{:<6} {:>9} {:>12} {:>14} {:>12}",
        "task", "episodes", "steps", "steps/s", "× real time"
    );
    for task in TaskKind::iter() {
        let stalls_before = feed.as_ref().map(|f| f.stalls()).unwrap_or(0);
        let mut steps = 0u64;
        let mut simulated = 0.0;
        let mut elapsed = 0.0;
        for seed in 0..episodes {
            let mut env = Env::new(EnvConfig::new(task, seed))?;
            let mut expert = Expert::new(
                &env,
                ExpertConfig {
                    seed,
                    ..ExpertConfig::default()
                },
            )?;
            let start = Instant::now();
            let mut images = 0usize;
            let mut failed = None;
            let summary = run_expert(&mut env, &mut expert, |report| {
                if let Some(feed) = feed.as_mut() {
                    let step = report.step.saturating_sub(1);
                    match feed.capture(report.env, step, report.env.time()) {
                        Ok(frames) => images += frames.len(),
                        Err(e) => failed = Some(e),
                    }
                }
            });
            if let Some(feed) = feed.as_mut() {
                images += feed.flush()?.len();
            }
            if let Some(e) = failed {
                return Err(e.into());
            }
            elapsed += start.elapsed().as_secs_f64();
            if let Some(feed) = &feed {
                let per_camera = if cameras == Some(true) { 2 } else { 1 };
                let expected = summary.steps as usize * per_camera * feed.cameras(&env).len();
                anyhow::ensure!(
                    images == expected,
                    "{images} images rendered for {expected} expected"
                );
            }
            steps += summary.steps as u64;
            simulated += env.time();
        }
        println!(
            "{:<6} {:>9} {:>12} {:>14.0} {:>12.1}",
            task.name(),
            episodes,
            steps,
            steps as f64 / elapsed,
            simulated / elapsed
        );
        if let Some(feed) = &feed {
            println!(
                "       renders that waited for a staging buffer: {}",
                feed.stalls() - stalls_before
            );
        }
    }
    Ok(())
}

/// The step engine's cost: control steps per second of each episode through the engine
/// under `protocol` (scripted operators, no recording), against the bare loop stepping the
/// same environment with the same executed commands (the same trajectory: physics and the
/// controller alone), episode by episode so both see the same machine.
fn bench_engine(episodes: u64, protocol: ProtocolKind) -> anyhow::Result<()> {
    println!(
        "machine: {} · {} cores · build: {} · protocol {}",
        cpu_model(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        build_profile(),
        protocol.name()
    );
    println!(
        "{:<6} {:>9} {:>8} {:>14} {:>16} {:>10}",
        "task", "episodes", "steps", "bare steps/s", "engine steps/s", "overhead"
    );
    for task in TaskKind::iter() {
        let (mut steps, mut bare_s, mut engine_s) = (0u64, 0.0, 0.0);
        for seed in 0..episodes {
            let spec = SessionSpec {
                task,
                seed,
                protocol,
                operator: OperatorChoice::Expert,
                ..SessionSpec::default()
            };
            let (mut engine, _) = spec.engine(None, None)?;
            let mut commands = Vec::new();
            let start = Instant::now();
            run_episode(&mut engine, None, |_, record| commands.push(record.command))?;
            engine_s += start.elapsed().as_secs_f64();

            let mut env = Env::new(EnvConfig::new(task, seed))?;
            env.set_step_limit(engine.env().config().max_steps);
            env.set_max_translation_per_step(engine.env().config().ik.max_translation_per_step);
            let start = Instant::now();
            for command in &commands {
                std::hint::black_box(env.step(command));
            }
            bare_s += start.elapsed().as_secs_f64();
            steps += commands.len() as u64;
        }
        let bare = steps as f64 / bare_s;
        let through = steps as f64 / engine_s;
        println!(
            "{:<6} {:>9} {:>8} {:>14.0} {:>16.0} {:>9.1}%",
            task.name(),
            episodes,
            steps,
            bare,
            through,
            (1.0 - through / bare) * 100.0
        );
    }
    println!(
        "(the engine's figure includes the operators' own work: the scripted expert, and in the DAgger protocols a second, correcting one)"
    );
    Ok(())
}

/// The processor's model name, from /proc/cpuinfo where there is one.
pub(super) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// "release" or "debug" (with opt-level), as this binary was built.
pub(super) fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "dev profile (deps opt-level 2, ours 1)"
    } else {
        "release"
    }
}
