//! `tandem episodes DIR`: the dataset listing with totals (recovering unfinished recordings
//! first), and with `--verify` every file checked chunk by chunk.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use tandem_episode::{Listing, ListingProblem, recover_folder};
use tandem_session::spec::recovery_notices;

use super::args::say;

/// Options of `tandem episodes`.
#[derive(Args, Debug)]
pub struct EpisodesArgs {
    /// Dataset folder.
    dir: PathBuf,
    /// Do not repair unfinished recordings before listing.
    #[arg(long)]
    no_recover: bool,
    /// Also read every file whole, checking each chunk's CRC (the listing otherwise reads
    /// only summaries and metadata, which do not notice a corrupted chunk).
    #[arg(long)]
    verify: bool,
}

pub fn run(args: EpisodesArgs) -> anyhow::Result<()> {
    if !args.no_recover {
        say(&recovery_notices(&args.dir, recover_folder(&args.dir)?));
    }
    let started = Instant::now();
    let mut listing = Listing::read(&args.dir)?;
    let elapsed = started.elapsed();
    match &listing.description {
        Ok(Some(d)) => println!(
            "dataset {} · task {} · protocol {} · round {}",
            d.name, d.task, d.protocol, d.round
        ),
        Ok(None) => {}
        Err(e) => println!(
            "PROBLEM {e} (the episodes are listed anyway; fix the JSON or delete the file and `tandem record` writes a new one)"
        ),
    }
    if args.verify {
        let bar = ProgressBar::new(listing.rows.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("verifying {bar:30} {pos}/{len} files")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        listing.verify(|done, _| bar.set_position(done as u64));
        bar.finish_and_clear();
    }
    println!(
        "{:<34} {:<28} {:<5} {:<12} {:<11} {:<17} {:>6} {:>8} {:>5} {:>10} {:<8}",
        "file",
        "episode",
        "task",
        "protocol",
        "outcome",
        "failure",
        "steps",
        "seconds",
        "intv",
        "size",
        "verified"
    );
    for (i, (path, row)) in listing.rows.iter().enumerate() {
        let mut name = file_name(path);
        if let Some(target) = &listing.files[i].link_target {
            name = format!("{name} -> {}", target.display());
        }
        match row {
            Ok(r) => {
                let verified = match &listing.verified[i] {
                    None => "-".to_string(),
                    Some(Ok(())) => "ok".to_string(),
                    Some(Err(e)) => format!("DAMAGED: {e}"),
                };
                let duplicate = if listing.duplicate_ids.contains(&r.episode_id) {
                    "  DUPLICATE id (another file carries it too)"
                } else {
                    ""
                };
                println!(
                    "{:<34} {:<28} {:<5} {:<12} {:<11} {:<17} {:>6} {:>8.1} {:>5} {:>10} {:<8}{duplicate}",
                    name,
                    r.episode_id,
                    r.task,
                    r.protocol,
                    r.termination.name(),
                    r.failure_reason,
                    r.steps,
                    r.duration_s,
                    r.interventions,
                    HumanBytes(r.size_bytes).to_string(),
                    verified
                );
            }
            Err(ListingProblem::Unreadable(e)) => println!("{name:<34} PROBLEM {e}"),
            Err(ListingProblem::Unfinished(_)) => println!(
                "{name:<34} UNFINISHED: interrupted and not recovered yet (`tandem episode recover` repairs it)"
            ),
            Err(ListingProblem::Recording { pid }) => println!(
                "{name:<34} BEING RECORDED{}",
                pid.map(|p| format!(" (locked by process {p})"))
                    .unwrap_or_default()
            ),
            Err(ListingProblem::NotAFile(why)) => println!("{name:<34} SKIPPED: {why}"),
        }
    }
    let t = listing.totals();
    println!(
        "{} episodes ({} succeeded), {} steps, {:.1} s of robot time, {} interventions, {}; {} problem rows · listed in {:.0} ms",
        t.episodes,
        t.successes,
        t.steps,
        t.duration_s,
        t.interventions,
        HumanBytes(t.size_bytes),
        t.problems,
        elapsed.as_secs_f64() * 1e3
    );
    if args.verify {
        let damaged = listing
            .verified
            .iter()
            .filter(|v| matches!(v, Some(Err(_))))
            .count();
        println!(
            "verified every chunk of {} files: {damaged} damaged",
            t.episodes
        );
        anyhow::ensure!(
            damaged == 0,
            "{damaged} damaged episodes (`tandem episode recover FILE` repairs one beside it)"
        );
    }
    Ok(())
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
