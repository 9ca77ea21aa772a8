//! `tandem export lerobot`: episodes as a dataset policy trainers read.

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, Subcommand, ValueEnum};
use indicatif::{HumanBytes, ProgressBar, ProgressStyle};
use tandem_export::lerobot::{self, LerobotOptions};
use tandem_export::select::Selection;
use tandem_export::video::{DEFAULT_QP, VideoSettings};

/// Options of `tandem export`.
#[derive(Args, Debug)]
#[command(
    after_help = "robomimic / Sirius HDF5 is written by the Python example: \
    python3 examples/python/export_robomimic.py DATASET -o FILE.hdf5 (needs h5py)"
)]
pub struct ExportArgs {
    #[command(subcommand)]
    format: ExportFormat,
}

#[derive(Subcommand, Debug)]
enum ExportFormat {
    /// A LeRobot v3.0 dataset: parquet tables, each RGB camera as H.264 MP4, the statistics
    /// LeRobot normalises with. Tandem's extras (intervention, the policy's and the human's
    /// actions, Sirius's action modes and labels, the VBT phase, the step class, the
    /// episode's success) are features of their own.
    Lerobot(LerobotArgs),
}

/// Which episodes go into an export.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum OutcomeFilter {
    /// Only episodes labelled a success.
    Success,
    /// Every episode.
    Any,
}

/// Options of `tandem export lerobot`.
#[derive(Args, Debug)]
struct LerobotArgs {
    /// Dataset folders or episode files (of one robot, rate and camera set).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// The LeRobot dataset folder to create (it must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Which episodes by outcome.
    #[arg(long, value_enum, default_value_t = OutcomeFilter::Any)]
    outcome: OutcomeFilter,
    /// Only episodes of this protocol (demo, vbt, hg-dagger, dagger-label, robot-gated).
    #[arg(long)]
    protocol: Option<String>,
    /// Only episodes of this collection round.
    #[arg(long)]
    round: Option<u32>,
    /// H.264 quantiser of every frame, 0-51 (lower: closer to the recorded frames, larger).
    #[arg(long, default_value_t = DEFAULT_QP, value_parser = clap::value_parser!(u8).range(0..=51))]
    qp: u8,
    /// Frames between keyframes (a seek decodes from the previous one); default: the control
    /// rate (one a second).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    keyframe_interval: Option<u32>,
}

pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    match args.format {
        ExportFormat::Lerobot(args) => run_lerobot(args),
    }
}

fn run_lerobot(args: LerobotArgs) -> anyhow::Result<()> {
    let selection = Selection {
        successes_only: args.outcome == OutcomeFilter::Success,
        protocol: args.protocol,
        round: args.round,
    };
    let selected = selection.open(&args.inputs)?;
    let fps = selected.episodes[0].info.control_hz;
    let mut video = VideoSettings::at(fps);
    video.qp = args.qp;
    if let Some(k) = args.keyframe_interval {
        video.keyframe_interval = k;
    }
    let bar = ProgressBar::new(selected.episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("exporting {bar:30} {pos}/{len} episodes {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let options = LerobotOptions {
        out: args.out.clone(),
        video,
    };
    let summary = lerobot::export(&selected.episodes, &options, |p| {
        bar.set_position(p.done as u64)
    })?;
    bar.finish_and_clear();
    println!(
        "wrote {}: {} episodes, {} frames, {} task(s), cameras {:?}, {} in {:.1} s",
        args.out.display(),
        summary.episodes,
        summary.frames,
        summary.tasks,
        summary.cameras,
        HumanBytes(summary.bytes),
        started.elapsed().as_secs_f64()
    );
    if selected.filtered_out > 0 {
        println!(
            "{} episode(s) left out by the filters",
            selected.filtered_out
        );
    }
    if summary.repeated_frames > 0 {
        println!(
            "{} camera frame(s) repeat the previous image (the camera had none at that step)",
            summary.repeated_frames
        );
    }
    if summary.depth_streams_skipped > 0 {
        println!(
            "{} depth stream(s) not exported (LeRobot's videos hold RGB only)",
            summary.depth_streams_skipped
        );
    }
    Ok(())
}
