//! `tandem bench`: performance figures, printed with the machine and build they came from.

use std::time::Instant;

use clap::{Args, Subcommand};
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::rollout::run_expert;
use tandem_sim::task::TaskKind;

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
        /// Seconds of a run paced at 20 Hz like a live session (0 = skip; DESIGN asks 600).
        #[arg(long, default_value_t = 0)]
        live: u32,
        /// Where to write the scratch files (a real disk, not tmpfs, for honest figures).
        #[arg(long, default_value = ".")]
        dir: std::path::PathBuf,
    },
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchTarget::Sim { episodes } => bench_sim(episodes),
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
    }
}

fn bench_sim(episodes: u64) -> anyhow::Result<()> {
    println!(
        "machine: {} · {} cores · build: {}",
        cpu_model(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        build_profile()
    );
    println!(
        "{:<6} {:>9} {:>12} {:>14} {:>12}",
        "task", "episodes", "steps", "steps/s", "× real time"
    );
    for task in TaskKind::ALL {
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
            let summary = run_expert(&mut env, &mut expert, |_| {});
            elapsed += start.elapsed().as_secs_f64();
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
    }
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
