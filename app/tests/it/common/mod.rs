//! Helpers shared by the app's tests: the `tandem` binary, the episodes of a folder, a
//! monitor that always asks for help.

#![expect(
    clippy::expect_used,
    reason = "test helpers stop the test at the first thing that is not as it should be"
)]
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use tandem_monitor::data::{episode_files, load};
use tandem_monitor::file::{MonitorKind, save, stem};
use tandem_monitor::fit::{FitConfig, fit};
use tandem_monitor::rules::Rule;
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::task::TaskKind;

/// The binary under test.
pub fn tandem() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tandem"))
}

/// The finished episodes (`*.mcap`) in `dir`, sorted.
pub fn episodes_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("ls")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

/// A lift novelty monitor fitted on one scripted demo, saved as `dir/wary.monitor.json`,
/// with its threshold α at 0: every state counts as novel, so its rule fires as soon as its
/// window fills (the robot asks for help at once, every time).
pub fn wary_monitor(dir: &Path) -> PathBuf {
    let demos = dir.join("wary-demos");
    tests::record(&demos, TaskKind::Lift, ProtocolKind::Demo, 0);
    let episodes = load(&episode_files(&demos).expect("ls"), |_| {}).expect("load");
    let manifest = dir.join("wary.monitor.json");
    std::fs::create_dir_all(dir).expect("mkdir");
    let mut fitted = fit(
        &episodes,
        &FitConfig::new(MonitorKind::Novelty),
        &stem(&manifest),
        "demos",
        |_| {},
    )
    .expect("fit");
    fitted.manifest.rule = Rule::sirius_default(Some(0.0));
    fitted.manifest.calibration = None;
    save(&manifest, &fitted.manifest, &fitted.weights).expect("save");
    manifest
}

/// A lift value monitor fitted with its defaults on two demos and two failing policy
/// rollouts, saved as `dir/calibrated.monitor.json`: its rule calibrated at fit time.
pub fn calibrated_monitor(dir: &Path) -> PathBuf {
    let data = dir.join("calibration-data");
    for seed in 0..2 {
        tests::record(&data, TaskKind::Lift, ProtocolKind::Demo, seed);
        tests::record(&data, TaskKind::Lift, ProtocolKind::DaggerLabel, seed);
    }
    let episodes = load(&episode_files(&data).expect("ls"), |_| {}).expect("load");
    let manifest = dir.join("calibrated.monitor.json");
    let fitted = fit(
        &episodes,
        &FitConfig::new(MonitorKind::Value),
        &stem(&manifest),
        "calibration-data",
        |_| {},
    )
    .expect("fit");
    save(&manifest, &fitted.manifest, &fitted.weights).expect("save");
    manifest
}
