//! `tandem robot inspect | check`: what the simulator makes of an operator's URDF (the
//! profile it reads or infers, with every inference and stability warning said, written out
//! for editing with `--write`), and how well the robot drives the teleop pattern.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use tandem_sim::env::{Env, EnvConfig, LoadedRobot};
use tandem_sim::profile::{BaseKind, ProfileSource, profile_path_for};
use tandem_sim::robot_check::{PUSH_S, check};
use tandem_sim::task::TaskKind;

/// Options of `tandem robot`.
#[derive(Args, Debug)]
pub struct RobotArgs {
    #[command(subcommand)]
    action: RobotAction,
}

#[derive(Subcommand, Debug)]
enum RobotAction {
    /// Print the robot's profile (read from `NAME.tandem.toml` / `--profile`, or inferred,
    /// with the home posture from `NAME.srdf` when there is one) and what was inferred.
    Inspect {
        /// The URDF file.
        urdf: PathBuf,
        /// A profile file, when it is not `NAME.tandem.toml` beside the URDF (also
        /// `--robot-profile`, as `record` and `run` name it).
        #[arg(long, visible_alias = "robot-profile")]
        profile: Option<PathBuf>,
        /// Write the profile to `NAME.tandem.toml` beside the URDF, to edit (an existing
        /// one is left alone).
        #[arg(long)]
        write: bool,
    },
    /// Drive the teleop pattern headless (±x, ±y, ±z and roll of the tool for 3 s each at
    /// the keyboard's speed, the gripper, the base) and print what each push achieved.
    Check {
        /// The URDF file.
        urdf: PathBuf,
        /// A profile file, when it is not `NAME.tandem.toml` beside the URDF (also
        /// `--robot-profile`, as `record` and `run` name it).
        #[arg(long, visible_alias = "robot-profile")]
        profile: Option<PathBuf>,
    },
}

/// Runs `tandem robot`.
pub fn run(args: RobotArgs) -> anyhow::Result<()> {
    match args.action {
        RobotAction::Inspect {
            urdf,
            profile,
            write,
        } => inspect(urdf, profile, write),
        RobotAction::Check { urdf, profile } => check_robot(urdf, profile),
    }
}

fn inspect(urdf: PathBuf, profile: Option<PathBuf>, write: bool) -> anyhow::Result<()> {
    let loaded = LoadedRobot::load(&urdf, profile.as_deref())?;
    let d = &loaded.description;
    let movable = d.joints.iter().filter(|j| j.is_movable()).count();
    println!(
        "{}: robot `{}`, {} links, {} movable joints",
        urdf.display(),
        d.name,
        d.links.len(),
        movable
    );
    match &loaded.profile.source {
        ProfileSource::File(file) => println!("profile: {}", file.display()),
        ProfileSource::Inferred { srdf } => println!(
            "profile: inferred from the URDF{}",
            srdf.as_ref()
                .map(|s| format!(" and {}", s.display()))
                .unwrap_or_default()
        ),
    }
    for note in &loaded.profile.notes {
        println!("  inferred {note}");
    }
    for warning in &loaded.profile.warnings {
        println!("  warning: {warning}");
    }
    for task in [TaskKind::Lift, TaskKind::Door] {
        match loaded.check_task(task) {
            Ok(()) => println!("  {}: can drive it", task.name()),
            Err(e) => println!("  {}: no: {e}", task.name()),
        }
    }
    let text = loaded.profile.profile.to_toml();
    println!("\n{text}");
    if write {
        let path = profile_path_for(&urdf);
        if path.exists() {
            anyhow::bail!(
                "{} exists; not overwritten (delete it to write the inferred one)",
                path.display()
            );
        }
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn check_robot(urdf: PathBuf, profile: Option<PathBuf>) -> anyhow::Result<()> {
    let loaded = LoadedRobot::load(&urdf, profile.as_deref())?;
    for warning in &loaded.profile.warnings {
        eprintln!("warning: {warning}");
    }
    // The scene the robot fits: a mobile base on the door scene's floor, an arm on the lift
    // table. The task's own needs (a gripper) are not required to check how it drives.
    let task = match loaded.profile.profile.base {
        BaseKind::Mobile => TaskKind::Door,
        BaseKind::Fixed => TaskKind::Lift,
    };
    let setup = loaded.profile.profile.setup();
    let mut env = Env::with_robot(
        EnvConfig::new(task, 0),
        std::sync::Arc::new(loaded.description),
        setup,
    )?;
    let report = check(&mut env)?;
    println!(
        "{} in the {} scene, each push held {PUSH_S} s from the reset pose:",
        urdf.display(),
        task.name()
    );
    println!("  push          commanded   achieved   ratio   straightness");
    for axis in &report.axes {
        let unit = if axis.axis == "roll" || axis.axis == "base yaw" {
            "rad"
        } else {
            "m"
        };
        println!(
            "  {:<12} {:>7.3} {unit:<3} {:>7.3} {unit:<3} {:>6.2}   {:>6.2}{}",
            axis.axis,
            axis.commanded,
            axis.achieved,
            axis.ratio(),
            axis.straightness,
            axis.limited_by
                .as_ref()
                .map(|why| format!("   stopped by {why}"))
                .unwrap_or_default()
        );
    }
    match report.gripper {
        Some([open, closed]) => println!(
            "  gripper: {:.1} mm open, {:.1} mm closed ({})",
            open * 1000.0,
            closed * 1000.0,
            if open > closed + 0.005 {
                "opens and closes"
            } else {
                "DOES NOT MOVE"
            }
        ),
        None => println!("  gripper: none"),
    }
    if let Some(why) = &report.divergence {
        anyhow::bail!("{}: {why}", urdf.display());
    }
    Ok(())
}
