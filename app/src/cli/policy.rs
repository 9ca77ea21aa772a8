//! `tandem policy fit|show|serve`: behaviour cloning from episodes, a policy file's manifest, and the policy served over openpi's
//! WebSocket protocol (for another machine's Tandem, or any openpi client).

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tandem_policy::fit::{FitConfig, FitStage, fit_folders};
use tandem_policy::server::serve_file;
use tandem_policy::source::{FilePolicy, PolicySource};

use super::args::parse_members;

/// Options of `tandem policy`.
#[derive(Args, Debug)]
pub struct PolicyArgs {
    #[command(subcommand)]
    action: PolicyAction,
}

#[derive(Subcommand, Debug)]
enum PolicyAction {
    /// Fits the built-in MLP by behaviour cloning on the steps an expert drove or labelled
    /// in the datasets (demos, VBT's recovery and success, the human's corrections and
    /// labels); writes `NAME.policy.json` and `NAME.safetensors`.
    Fit {
        /// Dataset folders (of one robot and task).
        #[arg(required = true)]
        datasets: Vec<PathBuf>,
        /// The policy file to write (`NAME.policy.json`).
        #[arg(short, long)]
        out: PathBuf,
        /// Gradient steps (batches of 256 rows), however large the dataset.
        #[arg(long, default_value_t = FitConfig::default().steps)]
        steps: usize,
        /// Hidden layer widths, comma-separated.
        #[arg(long, default_value = "128,128", value_delimiter = ',', value_parser = parse_width)]
        hidden: Vec<usize>,
        /// How much more a human's intervention step counts than a demonstration step
        /// (HG-DAgger and IWR weigh corrections up).
        #[arg(long, default_value_t = 1.0)]
        weight_interventions: f32,
        /// Learn only from episodes that succeeded.
        #[arg(long)]
        successes_only: bool,
        /// Networks fitted from as many seeds, whose actions the policy averages (an ensemble:
        /// steadier than any one of them).
        #[arg(long, default_value_t = FitConfig::default().members, value_parser = parse_members)]
        members: usize,
        /// Seed of the initialisation and the batches (the fit is deterministic for it).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// What a policy file reads, how its actions are executed and where it came from.
    Show {
        /// The policy file (`NAME.policy.json`, or `NAME.onnx` with its manifest beside it).
        policy: PathBuf,
    },
    /// Serves a policy file over openpi's WebSocket protocol until interrupted.
    Serve {
        /// The policy file.
        policy: PathBuf,
        /// Where to listen (`HOST:PORT`).
        #[arg(long, default_value = "127.0.0.1:8000")]
        address: String,
    },
}

pub fn run(args: PolicyArgs) -> anyhow::Result<()> {
    match args.action {
        PolicyAction::Fit {
            datasets,
            out,
            steps,
            hidden,
            weight_interventions,
            successes_only,
            members,
            seed,
        } => {
            let config = FitConfig {
                hidden,
                steps,
                seed,
                weight_interventions,
                successes_only,
                members,
                ..FitConfig::default()
            };
            fit_policy(&datasets, &out, &config)
        }
        PolicyAction::Show { policy } => {
            let file = FilePolicy::load(&policy)?;
            let m = file.manifest();
            let a = &m.actions;
            println!("{}", policy.display());
            println!(
                "  reads {} features ({}) of {} at {} · history {} · {} Hz",
                m.input_width(),
                m.features.describe(),
                m.features.robot,
                m.features.task,
                m.history,
                m.control_hz
            );
            println!(
                "  actions: {} in the {} frame · chunks of {} · asked again every {} step(s){}",
                a.layout.name(),
                <&str>::from(a.frame),
                a.horizon,
                a.schedule.replan_steps,
                a.schedule
                    .ensemble_decay
                    .map(|d| format!(" · temporal ensembling {d}"))
                    .unwrap_or_default()
            );
            if !m.inputs.is_empty() {
                println!("  inputs: {}", m.inputs.join(", "));
            }
            if let Some(open) = a.binary_gripper {
                println!("  gripper: open ({open} m) or closed");
            }
            for (key, value) in file.describe() {
                println!("  {key}: {value}");
            }
            let p = &m.provenance;
            println!(
                "  fitted by {} on {} ({} episodes)",
                p.trainer,
                p.datasets.join(", "),
                p.episodes
            );
            for (name, value) in &p.figures {
                println!("  {name}: {value:.4}");
            }
            Ok(())
        }
        PolicyAction::Serve { policy, address } => {
            let file = FilePolicy::load(&policy)?;
            let server = serve_file(&address, file)
                .map_err(|e| anyhow::anyhow!("cannot listen on {address}: {e}"))?;
            eprintln!("serving {} on {}", policy.display(), server.url());
            server.wait();
            Ok(())
        }
    }
}

/// `tandem policy fit`: reads the datasets, fits with a progress bar, writes the policy.
pub fn fit_policy(datasets: &[PathBuf], out: &Path, config: &FitConfig) -> anyhow::Result<()> {
    let bar = ProgressBar::new(0);
    let style = |template| {
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
    };
    let started = std::time::Instant::now();
    let fitted = fit_folders(datasets, out, config, |stage| match stage {
        FitStage::Reading { done, of } => {
            bar.set_style(style("reading {bar:30} {pos}/{len} episodes"));
            bar.set_length(of as u64);
            bar.set_position(done as u64);
        }
        FitStage::Fitting(p) => {
            bar.set_style(style("fitting {bar:30} {pos}/{len} steps · loss {msg}"));
            bar.set_length(p.of as u64);
            bar.set_position(p.done as u64);
            bar.set_message(format!("{:.4}", p.loss));
        }
    })?;
    bar.finish_and_clear();
    let provenance = &fitted.manifest.provenance;
    let figure = |name: &str| provenance.figures.get(name).copied().unwrap_or(f64::NAN);
    println!(
        "fitted a policy on {} expert steps ({} of them interventions) of {} episodes in {:.1} s, training MSE {:.4} -> {}",
        figure("training_steps"),
        figure("intervention_steps"),
        provenance.episodes,
        started.elapsed().as_secs_f64(),
        figure("training_mse"),
        out.display()
    );
    Ok(())
}

/// One hidden layer's width (of `--hidden 128,128`).
fn parse_width(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=4096).contains(&n) => Ok(n),
        _ => Err(format!("`{text}` is not a layer width from 1 to 4096")),
    }
}
