//! `tandem episodes DIR`: the dataset listing with totals (recovering unfinished recordings
//! first).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use indicatif::HumanBytes;
use tandem_episode::{
    DatasetDescription, Listing, ListingProblem, RecoverError, Recovery, recover_folder,
};

/// Options of `tandem episodes`.
#[derive(Args, Debug)]
pub struct EpisodesArgs {
    /// Dataset folder.
    dir: PathBuf,
    /// Do not repair unfinished recordings before listing.
    #[arg(long)]
    no_recover: bool,
}

pub fn run(args: EpisodesArgs) -> anyhow::Result<()> {
    if !args.no_recover {
        recover_with_report(&args.dir, recover_folder(&args.dir)?);
    }
    if let Some(d) = DatasetDescription::read(&args.dir)? {
        println!(
            "dataset {} · task {} · protocol {} · round {}",
            d.name, d.task, d.protocol, d.round
        );
    }
    let started = Instant::now();
    let listing = Listing::read(&args.dir)?;
    let elapsed = started.elapsed();
    println!(
        "{:<28} {:<5} {:<8} {:<11} {:<17} {:>6} {:>8} {:>5} {:>9}",
        "episode", "task", "protocol", "outcome", "failure", "steps", "seconds", "intv", "size"
    );
    for (path, row) in &listing.rows {
        match row {
            Ok(r) => println!(
                "{:<28} {:<5} {:<8} {:<11} {:<17} {:>6} {:>8.1} {:>5} {:>9}",
                r.episode_id,
                r.task,
                r.protocol,
                r.termination.name(),
                r.failure_reason,
                r.steps,
                r.duration_s,
                r.interventions,
                HumanBytes(r.size_bytes).to_string()
            ),
            Err(ListingProblem::Unreadable(e)) => println!("ERROR {e}"),
            Err(ListingProblem::Unfinished(_)) => println!(
                "UNFINISHED {} (run `tandem episode recover` on it)",
                path.display()
            ),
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
    Ok(())
}

/// Prints what an automatic recovery of a folder did.
pub fn recover_with_report(dir: &Path, results: Vec<Result<Recovery, RecoverError>>) {
    for result in results {
        match result {
            Ok(r) => eprintln!(
                "recovered {} ({} steps kept{})",
                r.path.display(),
                r.steps,
                r.damage
                    .map(|d| format!("; the tail was cut off: {d}"))
                    .unwrap_or_default()
            ),
            Err(e) => eprintln!("could not recover a recording in {}: {e}", dir.display()),
        }
    }
}
