//! `tandem episode show | recover | relabel | labels`: one episode file (or a folder's).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use tandem_episode::{
    EpisodeFile, LabelEdit, LabelRule, StepClass, Termination, derive_labels, episode_files,
    recover, recover_folder, relabel,
};
use tandem_session::verify::{check_and_record, replay_check};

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
    /// Derive the steps' classes (normal / intervention / failure) again with another
    /// pre-intervention window, as a new revision of the labels (or for every episode of a
    /// folder).
    Labels {
        /// An episode file or a dataset folder.
        path: PathBuf,
        /// Policy steps before each takeover (and at the end of a failed episode) labelled
        /// failure.
        #[arg(long)]
        pre_intervention: u32,
    },
    /// The determinism check: replay each episode's commands from its seed (headless, no
    /// cameras) and compare the tool and the task's objects with the recorded ones at every
    /// step; the result is written into the file as its `replay_check` record.
    Verify {
        /// An episode file or a dataset folder.
        path: PathBuf,
        /// Only print the result; leave the files as they are.
        #[arg(long)]
        no_write: bool,
    },
}

pub fn run(args: EpisodeArgs) -> anyhow::Result<()> {
    match args.action {
        EpisodeAction::Show { file, steps } => show(&file, steps),
        EpisodeAction::Recover { path } => {
            if path.is_dir() {
                super::args::say(&tandem_session::spec::recovery_notices(
                    &path,
                    recover_folder(&path)?,
                ));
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
        EpisodeAction::Labels {
            path,
            pre_intervention,
        } => labels(&path, pre_intervention),
        EpisodeAction::Verify { path, no_write } => verify(&path, no_write),
    }
}

/// The episode files of `path`: the file itself, or every episode directly in a folder.
fn episode_files_of(path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if path.is_dir() {
        episode_files(path).with_context(|| format!("listing {}", path.display()))
    } else {
        Ok(vec![path.to_path_buf()])
    }
}

/// Replays every episode of `path` and says how close each came (non-zero exit if any
/// did not replay or did not match).
fn verify(path: &Path, no_write: bool) -> anyhow::Result<()> {
    let files = episode_files_of(path)?;
    let mut bad = 0;
    for file in &files {
        let checked = if no_write {
            replay_check(file)
        } else {
            check_and_record(file)
        };
        match checked {
            Ok(c) => {
                if !c.passed {
                    bad += 1;
                }
                println!(
                    "{} {}: {} steps · max error {:.3} mm, {:.3} mrad{}",
                    if c.passed { "✓" } else { "✗" },
                    file.display(),
                    c.steps,
                    c.max_position_error_m * 1000.0,
                    c.max_angle_error_rad * 1000.0,
                    if c.passed {
                        String::new()
                    } else {
                        format!(
                            " (peak at step {}; tolerance {:.3} mm)",
                            c.worst_step,
                            c.tolerance_m * 1000.0
                        )
                    }
                );
            }
            Err(e) => {
                bad += 1;
                eprintln!("error: {e}");
            }
        }
    }
    anyhow::ensure!(bad == 0, "{bad} of {} episodes do not replay", files.len());
    Ok(())
}

/// Derives the labels of `path` (a file, or every episode in a folder) again.
fn labels(path: &Path, pre_intervention: u32) -> anyhow::Result<()> {
    let files = episode_files_of(path)?;
    let rule = LabelRule {
        pre_intervention_steps: pre_intervention,
    };
    let mut failed = 0;
    for file in &files {
        let counted = derive_labels(file, rule)
            .map_err(anyhow::Error::from)
            .and_then(|_| Ok(EpisodeFile::open(file)?.labels()?));
        match counted {
            Ok(labels) => {
                let count = |c: StepClass| labels.iter().filter(|l| l.class == c).count();
                println!(
                    "{}: {} normal · {} intervention · {} failure (window {pre_intervention})",
                    file.display(),
                    count(StepClass::Normal),
                    count(StepClass::Intervention),
                    count(StepClass::Failure)
                );
            }
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} episodes kept their labels",
        files.len()
    );
    Ok(())
}

fn show(path: &Path, steps: bool) -> anyhow::Result<()> {
    let episode = EpisodeFile::open(path)?;
    let i = &episode.info;
    println!("{}", path.display());
    println!("  episode    {} (dataset {})", i.episode_id, i.dataset);
    println!(
        "  task       {} · robot {} · seed {}",
        i.task, i.robot, i.seed
    );
    println!(
        "  protocol   {} {:?} · round {}",
        i.protocol, i.protocol_params, i.round
    );
    if !i.policy.is_empty() {
        println!("  policy     {:?}", i.policy);
    }
    println!(
        "  operator   {} · {} Hz · cameras {:?}",
        i.operator, i.control_hz, i.cameras
    );
    println!("  instruction \"{}\"", i.instruction);
    if let Some(branch) = &i.branch {
        println!(
            "  branch     of {} at step {} (its steps before are the parent's)",
            branch.of, branch.step
        );
    }
    if let Some(source) = &i.robot_source {
        println!("  robot from {source}");
    }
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
    if !o.checks.is_empty() {
        println!("  checks     {:?}", o.checks);
    }
    if let Some((rule, revision)) = episode.labels_rule {
        println!(
            "  labels     pre-intervention window {} steps (revision {revision})",
            rule.pre_intervention_steps
        );
    }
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
