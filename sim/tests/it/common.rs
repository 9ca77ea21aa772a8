//! Helpers shared by the simulation tests.

#![expect(
    clippy::expect_used,
    reason = "test helpers stop the test at the first thing that is not as it should be"
)]
#![allow(dead_code)]

use tandem_command::{CommandFrame, TeleopCommand};
use tandem_sim::env::{Env, EnvConfig, RobotChoice};
use tandem_sim::expert::{Expert, ExpertConfig};
use tandem_sim::rollout::Ending;
use tandem_sim::rollout::{EpisodeSummary, run_expert};
use tandem_sim::task::{FailureReason, TaskKind};

/// The built-in task from `seed`.
pub fn env(task: TaskKind, seed: u64) -> Env {
    Env::new(EnvConfig::new(task, seed)).expect("built-in task builds")
}

/// Runs the expert on the task from `seed`, with `inject` and `recover`, to its end.
pub fn run(
    task: TaskKind,
    seed: u64,
    inject: Option<FailureReason>,
    recover: bool,
) -> EpisodeSummary {
    let mut env = env(task, seed);
    let mut expert = Expert::new(
        &env,
        ExpertConfig {
            inject,
            recover,
            seed,
            ..ExpertConfig::default()
        },
    )
    .expect("expert");
    run_expert(&mut env, &mut expert, |_| {})
}

/// Of `seeds`, those on which the scripted expert lifts the cube with the robot at `urdf`
/// (its profile inferred, as `tandem record --urdf` drives it).
pub fn seeds_lifted(urdf: &std::path::Path, seeds: std::ops::Range<u64>) -> Vec<u64> {
    seeds
        .filter(|&seed| {
            let mut env = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(urdf), seed)
                .expect("the lift accepts the robot");
            let mut expert = Expert::new(&env, ExpertConfig::default()).expect("expert");
            run_expert(&mut env, &mut expert, |_| {}).ending == Ending::Success
        })
        .collect()
}

/// A folder a Python package installs (robot makers' URDFs in a PyPI wheel): `var` if it is
/// set, else what `python3 -c code` prints, if that is a folder; `None` after saying the
/// test skips, which fails instead under CI (it sets `TANDEM_REQUIRE_PYTHON`). `package` is
/// what `pip install` takes.
pub fn python_folder_or_skip(var: &str, code: &str, package: &str) -> Option<std::path::PathBuf> {
    let found = std::env::var_os(var)
        .map(std::path::PathBuf::from)
        .or_else(|| {
            let output = std::process::Command::new("python3")
                .args(["-c", code])
                .output()
                .ok()?;
            let dir = std::path::PathBuf::from(String::from_utf8(output.stdout).ok()?.trim());
            (output.status.success() && dir.is_dir()).then_some(dir)
        });
    if found.is_none() {
        assert!(
            std::env::var_os("TANDEM_REQUIRE_PYTHON").is_none(),
            "{package} not found: pip install {package}"
        );
        eprintln!("skipping: {package} not found (pip install {package})");
    }
    found
}

/// A twist command in `frame`.
pub fn twist(linear: [f32; 3], angular: [f32; 3], frame: CommandFrame) -> TeleopCommand {
    TeleopCommand {
        linear,
        angular,
        frame,
        ..TeleopCommand::default()
    }
}
