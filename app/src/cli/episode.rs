//! `tandem episode show | recover | relabel`: one episode file.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use tandem_episode::{EpisodeFile, LabelEdit, Termination, recover, recover_folder, relabel};

/// Options of `tandem episode`.
#[derive(Args, Debug)]
pub struct EpisodeArgs {
    #[command(subcommand)]
    action: EpisodeAction,
}

#[derive(Subcommand, Debug)]
enum EpisodeAction {
    /// Metadata, label and its revisions, topics with counts, time range.
    Show {
        file: PathBuf,
        /// Also print every step (step, t, phase, reward, intervention, done).
        #[arg(long)]
        steps: bool,
    },
    /// Repair a `.mcap.part` left by a crash (or every one in a folder).
    Recover { path: PathBuf },
    /// Change the label; the previous one is kept as a revision.
    Relabel {
        file: PathBuf,
        /// success or failure.
        #[arg(long, value_parser = ["success", "failure"])]
        outcome: Option<String>,
        /// success, failure, timeout, abort or interrupted.
        #[arg(long)]
        termination: Option<Termination>,
        /// Failure reason (empty to clear).
        #[arg(long)]
        reason: Option<String>,
        /// Who relabels.
        #[arg(long)]
        labeler: String,
    },
}

pub fn run(args: EpisodeArgs) -> anyhow::Result<()> {
    match args.action {
        EpisodeAction::Show { file, steps } => show(&file, steps),
        EpisodeAction::Recover { path } => {
            if path.is_dir() {
                super::episodes::recover_with_report(&path, recover_folder(&path)?);
            } else {
                let r = recover(&path)?;
                println!(
                    "recovered {}: {} steps, {} messages kept{}",
                    r.path.display(),
                    r.steps,
                    r.messages,
                    r.damage
                        .map(|d| format!(" (the tail was cut off: {d})"))
                        .unwrap_or_default()
                );
            }
            Ok(())
        }
        EpisodeAction::Relabel {
            file,
            outcome,
            termination,
            reason,
            labeler,
        } => {
            let success = outcome.as_deref().map(|o| o == "success");
            let termination = termination.or(match success {
                Some(true) => Some(Termination::Success),
                Some(false) => Some(Termination::Failure),
                None => None,
            });
            let edit = LabelEdit {
                success,
                termination,
                failure_reason: reason.or(if success == Some(true) {
                    Some(String::new())
                } else {
                    None
                }),
                labeler,
            };
            let new = relabel(&file, &edit)?;
            println!(
                "{}: revision {} · {} {} (by {})",
                file.display(),
                new.revision,
                new.termination,
                new.failure_reason,
                new.labeler
            );
            Ok(())
        }
    }
}

fn show(path: &std::path::Path, steps: bool) -> anyhow::Result<()> {
    let episode = EpisodeFile::open(path)?;
    let i = &episode.info;
    println!("{}", path.display());
    println!("  episode    {} (dataset {})", i.episode_id, i.dataset);
    println!(
        "  task       {} · robot {} · seed {}",
        i.task, i.robot, i.seed
    );
    println!("  protocol   {} {:?}", i.protocol, i.protocol_params);
    println!(
        "  operator   {} · {} Hz · cameras {:?}",
        i.operator, i.control_hz, i.cameras
    );
    println!("  instruction \"{}\"", i.instruction);
    let o = &episode.outcome;
    println!(
        "  outcome    {} {} · {} steps · {} interventions · reward {} · by {} (revision {})",
        o.termination,
        o.failure_reason,
        o.num_steps,
        o.num_interventions,
        o.total_reward,
        o.labeler,
        o.revision
    );
    for r in &episode.revisions {
        println!(
            "  earlier    revision {}: {} {} (by {})",
            r.revision, r.termination, r.failure_reason, r.labeler
        );
    }
    if let Some((start, end)) = episode.time_range() {
        println!(
            "  time       {:.3} s of messages",
            end.saturating_sub(start) as f64 * 1e-9
        );
    }
    if let Some(robot) = episode.robot_file()? {
        println!("  attachment {} ({} bytes)", robot.name, robot.text.len());
    }
    println!("  size       {}", indicatif::HumanBytes(episode.size));
    println!("  {:<32} {:<28} {:>8}", "topic", "schema", "messages");
    for t in episode.topics() {
        println!("  {:<32} {:<28} {:>8}", t.topic, t.schema, t.messages);
    }
    if steps {
        for s in episode.steps().context("reading the steps")? {
            println!(
                "  step {:>4} t {:>6.2} {:<14} reward {:>5} intervention {} done {}",
                s.step, s.t, s.phase, s.reward, s.intervention as u8, s.done as u8
            );
        }
    }
    Ok(())
}
