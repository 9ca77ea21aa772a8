//! `tandem run`: one headless episode, printed at a readable pace.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::rollout::{Ending, run_expert};
use tandem_sim::task::{FailureReason, Task, TaskKind};

/// Options of `tandem run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    task: TaskKind,
    /// Who drives: only `expert` (the scripted expert) headless.
    #[arg(long, default_value = "expert", value_parser = ["expert"])]
    operator: String,
    /// Seed of the randomised reset.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Failure for the expert to produce first (e.g. missed_grasp).
    #[arg(long, value_parser = parse_failure)]
    inject: Option<FailureReason>,
    /// After an injected failure, stop instead of recovering.
    #[arg(long)]
    no_recover: bool,
    /// Noise on the expert's linear command (m/s, standard deviation).
    #[arg(long, default_value_t = 0.0, value_parser = parse_noise)]
    noise: f32,
    /// Print every Nth control step (1 = every step).
    #[arg(long, default_value_t = 4)]
    every: u32,
    /// Pace the printout at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
}

pub(crate) fn parse_task(name: &str) -> Result<TaskKind, String> {
    TaskKind::from_name(name).ok_or_else(|| format!("unknown task `{name}` (known: lift, door)"))
}

pub(super) fn parse_failure(name: &str) -> Result<FailureReason, String> {
    FailureReason::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = FailureReason::ALL.iter().map(|f| f.name()).collect();
        format!("unknown failure `{name}` (known: {})", known.join(", "))
    })
}

fn parse_noise(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!(
            "noise must be a non-negative number of m/s, got `{text}`"
        )),
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut env =
        Env::new(EnvConfig::new(args.task, args.seed)).context("building the environment")?;
    let config = ExpertConfig {
        noise: args.noise,
        inject: args.inject,
        recover: !args.no_recover,
        seed: args.seed,
    };
    let mut expert = Expert::new(&env, config)?;
    println!(
        "task {} · robot {} · seed {} · \"{}\" · {} Hz control, {} ms physics",
        args.task.name(),
        env.description().name,
        args.seed,
        env.task().instruction(),
        env.config().control_hz,
        env.config().physics_dt * 1000.0
    );
    let start = Instant::now();
    let every = args.every.max(1);
    let summary = run_expert(&mut env, &mut expert, |report| {
        let failure = report
            .status
            .failure
            .map(|f| format!("  FAILURE {}", f.name()))
            .unwrap_or_default();
        if report.step % every == 0 || report.status.failure.is_some() || report.status.success {
            let env = report.env;
            let t = env.time();
            let scene = match env.task() {
                Task::Lift(task) => format!("cube height {:6.3} m", task.cube_height(env.world())),
                Task::Door(task) => format!(
                    "handle {:5.2} rad · door {:5.1}° · base x {:6.2} m{}",
                    task.handle_angle(env.world()),
                    task.door_angle(env.world()).to_degrees(),
                    env.robot()
                        .base_pose_2d(env.world())
                        .map(|p| p[0])
                        .unwrap_or(0.0),
                    if task.is_latched() { " · latched" } else { "" }
                ),
            };
            println!(
                "t {t:6.2} s  step {:4}  {:<10} gripper {:5.3} m  {scene}{failure}",
                report.step,
                report.action.phase,
                env.gripper_width(),
            );
            if args.speed > 0.0 {
                let due = Duration::from_secs_f64(t / args.speed);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
    });
    let outcome = match summary.ending {
        Ending::Success => "success".to_string(),
        Ending::Failure(f) => format!("failure ({})", f.name()),
        Ending::Timeout => "timeout".to_string(),
    };
    let detected: Vec<String> = summary
        .failures
        .iter()
        .map(|(s, f)| format!("{} at step {s}", f.name()))
        .collect();
    println!(
        "outcome: {outcome} after {} steps ({:.1} s simulated){}",
        summary.steps,
        env.time(),
        if detected.is_empty() {
            String::new()
        } else {
            format!("; detected: {}", detected.join(", "))
        }
    );
    Ok(())
}
