//! `tandem run`: one headless episode through the step engine, printed at a readable pace.

use std::time::{Duration, Instant};

use clap::Args;
use tandem_protocols::operator::{ExpertOperator, Operators};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::headless::run_episode;
use tandem_sim::rollout::Ending;
use tandem_sim::task::Task;

use super::args::{Headless, parse_speed, say};

/// Options of `tandem run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The task, the protocol and its policy.
    #[command(flatten)]
    scenario: Headless,
    /// Seed of the randomised reset.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// After an injected failure, stop instead of recovering (plain demos, the scripted
    /// expert).
    #[arg(long, conflicts_with = "policy")]
    no_recover: bool,
    /// Print every Nth control step (1 = every step).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    every: u32,
    /// Pace the printout at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 1.0, value_parser = parse_speed)]
    speed: f64,
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let spec = args.scenario.spec(args.seed);
    let (mut engine, notices) = spec.engine(None, None)?;
    say(&notices);
    let env = engine.env();
    println!(
        "task {} · robot {} · protocol {} · seed {} · \"{}\" · {} Hz control, {} ms physics",
        args.scenario.task.name(),
        env.description().name,
        args.scenario.protocol.name(),
        args.seed,
        env.task().instruction(),
        env.config().control_hz,
        env.config().physics_dt * 1000.0
    );
    if args.no_recover && args.scenario.protocol == ProtocolKind::Demo {
        let mut config = args.scenario.policy.choice().scripted().expert(
            args.scenario.protocol,
            args.scenario.task,
            args.seed,
        );
        config.recover = false;
        let expert = ExpertOperator::new(engine.env(), config)?;
        engine.set_operators(Operators {
            policy: Some(Box::new(expert)),
            human: None,
        });
    }
    let start = Instant::now();
    let every = args.every;
    let summary = run_episode(&mut engine, None, |engine, record| {
        let status = record.status;
        let failure = status
            .failure
            .map(|f| format!("  FAILURE {}", f.name()))
            .unwrap_or_default();
        let events: String = record
            .events
            .iter()
            .map(|(kind, message)| format!("  {kind:?}: {message}"))
            .collect();
        let step = record.step + 1;
        if step % every == 0 || status.failure.is_some() || status.success || !events.is_empty() {
            let env = engine.env();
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
                "t {:6.2} s  step {step:4}  {:<6} {:<10} gripper {:5.3} m  {scene}{failure}{events}",
                record.t,
                format!("{:?}", record.action_source).to_lowercase(),
                record.phase,
                env.gripper_width(),
            );
            if args.speed > 0.0 {
                let due = Duration::from_secs_f64(record.t / args.speed);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
    })?;
    let outcome = match summary.ending {
        Ending::Success => "success".to_string(),
        Ending::Failure(f) => format!("failure ({})", f.name()),
        Ending::Timeout => match &summary.stalled {
            Some(stalled) => format!("timeout ({stalled})"),
            None => "timeout".to_string(),
        },
    };
    let detected: Vec<String> = summary
        .failures
        .iter()
        .map(|(s, f)| format!("{} at step {s}", f.name()))
        .collect();
    let checks: Vec<String> = engine
        .checks()
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    println!(
        "outcome: {outcome} after {} steps ({:.1} s simulated){}{}",
        summary.steps,
        engine.env().time(),
        if detected.is_empty() {
            String::new()
        } else {
            format!("; detected: {}", detected.join(", "))
        },
        if checks.is_empty() {
            String::new()
        } else {
            format!("; checks: {}", checks.join(" "))
        }
    );
    if let Some(why) = engine.env().divergence() {
        eprintln!("warning: {why}");
    }
    if let Some(stopped) = summary.monitor_stopped {
        anyhow::bail!("{stopped}; the episode ran on without it");
    }
    Ok(())
}
