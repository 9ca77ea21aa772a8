//! The command line as a sceptical user meets it: a closed pipe, absurd numbers, a broken
//! dataset description, a recording in progress, damaged files, duplicate copies. Nothing
//! panics, every refusal says why, and what is recorded is kept.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::{episodes_in, tandem};

/// Records `episodes` state-only expert episodes into `dir`.
fn record(dir: &Path, episodes: u32) {
    let status = tandem()
        .args([
            "record",
            "--cameras",
            "none",
            "--episodes",
            &episodes.to_string(),
        ])
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .status()
        .expect("run tandem record");
    assert!(status.success());
}

/// Runs tandem with `args` and returns (success, stdout, stderr).
fn run(args: &[&str]) -> (bool, String, String) {
    let output = tandem().args(args).output().expect("run tandem");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[cfg(unix)]
#[test]
fn a_reader_that_goes_away_ends_the_listing_quietly() {
    use std::io::{BufRead, BufReader};
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().expect("tempdir");
    record(dir.path(), 1);
    let episode = episodes_in(dir.path()).remove(0);
    // Enough rows that the listing outlives a pipe buffer.
    for i in 0..1500 {
        std::fs::hard_link(&episode, dir.path().join(format!("copy-{i:04}.mcap"))).expect("link");
    }
    for args in [
        vec!["episodes".to_string(), dir.path().display().to_string()],
        vec![
            "episode".into(),
            "show".into(),
            "--steps".into(),
            episode.display().to_string(),
        ],
    ] {
        let mut child = tandem()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        let stdout = child.stdout.take().expect("stdout");
        let mut first = String::new();
        BufReader::new(stdout)
            .read_line(&mut first)
            .expect("a line");
        // `| head -1`: the reader closes its end after one line.
        let output = child.wait_with_output().expect("wait");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            output.status.success() || output.status.signal() == Some(libc::SIGPIPE),
            "{args:?}: {:?} {stderr}",
            output.status
        );
    }
}

#[test]
fn absurd_numbers_are_refused_when_parsed() {
    for args in [
        &["record", "--speed", "1e-25", "--cameras", "none"][..],
        &["run", "--speed", "1e-300"],
        &["record", "--noise", "nan", "--cameras", "none"],
        &["run", "--noise", "inf"],
        &["record", "--episodes", "0"],
        &["run", "--every", "0"],
    ] {
        let (ok, _, stderr) = run(args);
        assert!(!ok, "{args:?} was accepted");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            stderr.contains("error: invalid value"),
            "{args:?}: {stderr}"
        );
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().display().to_string();
    let (ok, _, stderr) = run(&[
        "record",
        "--seed",
        "18446744073709551615",
        "--episodes",
        "2",
        "--cameras",
        "none",
        "--out",
        &out,
    ]);
    assert!(!ok);
    assert!(stderr.contains("largest seed"), "{stderr}");
    assert!(
        episodes_in(dir.path()).is_empty(),
        "nothing recorded for a refused run"
    );
}

#[test]
fn a_broken_dataset_description_is_reported_and_the_episodes_still_listed_and_recorded() {
    let dir = tempfile::tempdir().expect("tempdir");
    record(dir.path(), 1);
    std::fs::write(dir.path().join("dataset.json"), "{ broken").expect("write");
    let folder = dir.path().display().to_string();
    let (ok, stdout, _) = run(&["episodes", &folder]);
    assert!(ok);
    assert!(
        stdout.contains("PROBLEM") && stdout.contains("dataset.json"),
        "{stdout}"
    );
    assert!(stdout.contains("1 episodes"), "{stdout}");
    let (ok, _, stderr) = run(&[
        "record",
        "--cameras",
        "none",
        "--seed",
        "5",
        "--out",
        &folder,
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("dataset.json"),
        "{stderr}"
    );
    assert_eq!(episodes_in(dir.path()).len(), 2);
}

#[test]
fn a_recording_in_progress_is_listed_as_such_with_its_process() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut child = tandem()
        .args([
            "record",
            "--cameras",
            "none",
            "--speed",
            "1",
            "--episodes",
            "1",
        ])
        .arg("--out")
        .arg(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let started = Instant::now();
    let part_exists = || {
        std::fs::read_dir(dir.path())
            .map(|d| {
                d.flatten()
                    .any(|e| e.path().to_string_lossy().ends_with(".mcap.part"))
            })
            .unwrap_or(false)
    };
    while !part_exists() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no part appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let (ok, stdout, stderr) = run(&["episodes", &dir.path().display().to_string()]);
    let _ = child.kill();
    let _ = child.wait();
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains(&format!(
            "BEING RECORDED (locked by process {})",
            child.id()
        )),
        "{stdout}"
    );
    assert!(!stdout.contains("UNFINISHED"), "{stdout}");
}

#[test]
fn damaged_and_duplicate_files_are_shown_for_what_they_are() {
    let dir = tempfile::tempdir().expect("tempdir");
    record(dir.path(), 1);
    let episode = episodes_in(dir.path()).remove(0);
    std::fs::copy(&episode, dir.path().join("a-copy.mcap")).expect("copy");
    let folder = dir.path().display().to_string();
    let (ok, stdout, _) = run(&["episodes", &folder, "--verify"]);
    assert!(ok);
    assert!(stdout.contains("DUPLICATE id"), "{stdout}");
    assert!(
        stdout.contains("a-copy.mcap"),
        "the file name is shown: {stdout}"
    );
    assert!(
        stdout.contains("verified every chunk of 2 files: 0 damaged"),
        "{stdout}"
    );

    // Corrupt the copy's data: the summary still reads, verification does not.
    let copy = dir.path().join("a-copy.mcap");
    let mut bytes = std::fs::read(&copy).expect("read");
    let at = bytes.len() / 3;
    for b in &mut bytes[at..at + 256] {
        *b ^= 0xa5;
    }
    std::fs::write(&copy, &bytes).expect("write");
    let (ok, stdout, stderr) = run(&["episodes", &folder, "--verify"]);
    assert!(!ok, "a damaged episode fails the verification");
    assert!(stdout.contains("DAMAGED"), "{stdout}");
    assert!(stderr.contains("1 damaged"), "{stderr}");

    // A file cut short: each cause said once, and recovered beside itself. Recorded at twice
    // real time, its steps span several chunks (each second's sync closes one).
    let slow = tempfile::tempdir().expect("tempdir");
    let status = tandem()
        .args(["record", "--cameras", "none", "--speed", "2"])
        .arg("--out")
        .arg(slow.path())
        .stdout(Stdio::null())
        .status()
        .expect("run tandem record");
    assert!(status.success());
    let whole = std::fs::read(episodes_in(slow.path()).remove(0)).expect("read");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() * 2 / 3]).expect("write");
    let (ok, _, stderr) = run(&["episode", "show", &cut.display().to_string()]);
    assert!(!ok);
    let line = stderr
        .lines()
        .find(|l| l.starts_with("error:"))
        .expect("an error line");
    let parts: Vec<&str> = line.split(": ").collect();
    let unique: std::collections::BTreeSet<&str> = parts.iter().copied().collect();
    assert_eq!(unique.len(), parts.len(), "a cause repeats: {line}");
    let (ok, stdout, stderr) = run(&["episode", "recover", &cut.display().to_string()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("cut.recovered.mcap"), "{stdout}");
    assert!(cut.exists(), "the damaged original is kept");
}

#[test]
fn a_headless_camera_run_prints_no_runtime_dir_complaint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let output = tandem()
        .env_remove("XDG_RUNTIME_DIR")
        .args(["record", "--cameras", "rendered", "--episodes", "1"])
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run tandem");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
}

#[test]
fn an_own_robot_records_headless_and_a_broken_one_stops_before_the_dataset() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The built-in arm's URDF alone, renamed: its profile is inferred and said on stderr.
    let urdf = std::fs::read_to_string(tandem_sim::assets::assets_dir().join("robots/arm7.urdf"))
        .expect("arm7")
        .replace("<robot name=\"arm7\">", "<robot name=\"my_arm\">");
    let path = dir.path().join("my_arm.urdf");
    std::fs::write(&path, urdf).expect("write");
    let data = dir.path().join("data");
    let p = path.display().to_string();
    let out = data.display().to_string();
    let (ok, _, stderr) = run(&[
        "record",
        "--urdf",
        &p,
        "--cameras",
        "none",
        "--episodes",
        "1",
        "--out",
        &out,
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("note: inferred gripper: prismatic joint `finger_joint1`"),
        "{stderr}"
    );
    let episode = episodes_in(&data).remove(0);
    let (ok, shown, _) = run(&["episode", "show", &episode.display().to_string()]);
    assert!(ok && shown.contains("my_arm"), "{shown}");

    // `robot inspect --write` writes the profile it inferred; the next run reads it.
    let (ok, shown, stderr) = run(&["robot", "inspect", &p, "--write"]);
    assert!(
        ok && shown.contains("tcp_link = \"tcp\""),
        "{shown}{stderr}"
    );
    let profile = dir.path().join("my_arm.tandem.toml");
    assert!(profile.is_file());
    let (ok, _, stderr) = run(&["run", "--urdf", &p, "--speed", "0", "--every", "1000"]);
    assert!(ok && !stderr.contains("note: inferred"), "{stderr}");
    let (ok, shown, _) = run(&["robot", "check", &p]);
    assert!(
        ok && shown.contains("+x") && shown.contains("opens and closes"),
        "{shown}"
    );

    // A broken URDF: a non-zero exit naming the file and the line, and no dataset written.
    let broken = dir.path().join("broken.urdf");
    std::fs::write(
        &broken,
        "<robot name='x'>\n<link name='a'/>\n<joint name=j/>\n</robot>",
    )
    .expect("write");
    let elsewhere = dir.path().join("never");
    let (ok, _, stderr) = run(&[
        "record",
        "--urdf",
        &broken.display().to_string(),
        "--out",
        &elsewhere.display().to_string(),
    ]);
    assert!(!ok && stderr.contains("broken.urdf: line 3"), "{stderr}");
    assert!(
        !elsewhere.exists(),
        "nothing recorded for a robot that did not load"
    );
    // A robot that cannot do the task says why.
    let (ok, _, stderr) = run(&["run", "--task", "door", "--urdf", &p]);
    assert!(!ok && stderr.contains("needs a mobile base"), "{stderr}");
}

#[test]
fn episode_verify_replays_a_folder_and_says_what_it_cannot_replay() {
    let dir = tempfile::tempdir().expect("tempdir");
    record(dir.path(), 2);
    let d = dir.path().display().to_string();
    let (ok, shown, stderr) = run(&["episode", "verify", &d]);
    assert!(ok, "{shown}{stderr}");
    assert_eq!(shown.matches("✓").count(), 2, "{shown}");
    assert!(shown.contains("max error 0.000 mm"), "{shown}");
    // The verdict went into the files: the listing still reads them.
    let (ok, listed, _) = run(&["episodes", &d]);
    assert!(ok && listed.contains("2 episodes"), "{listed}");
    // A file that is not an episode: an error naming it, and a non-zero exit.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an episode").expect("write");
    let (ok, _, stderr) = run(&["episode", "verify", "--no-write", &d]);
    assert!(!ok && stderr.contains("junk.mcap"), "{stderr}");
}

/// A monitor's rule is calibrated at fit time when the episodes hold both outcomes; on
/// successes alone the seed's thresholds stay, with a warning in `fit` and in `show`.
#[test]
fn a_monitor_fitted_for_a_budget_loads_and_evaluates() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path().display().to_string();
    let manifest = dir.path().join("t.monitor.json").display().to_string();
    for protocol in ["demo", "dagger-label"] {
        if protocol == "dagger-label" {
            let (ok, shown, stderr) =
                run(&["monitor", "fit", &d, "--kind", "value", "-o", &manifest]);
            assert!(
                ok && stderr.contains("warning: the rule is not calibrated")
                    && shown.contains("Bcva { epsilon: -0.15, nu_s: 2.0 }"),
                "{shown}{stderr}"
            );
            let (ok, shown, stderr) = run(&["monitor", "show", &manifest]);
            assert!(
                ok && shown.contains("uncalibrated: 0 episodes hold a failed stretch")
                    && stderr.contains("warning"),
                "{shown}{stderr}"
            );
        }
        let (ok, _, stderr) = run(&[
            "record",
            "--protocol",
            protocol,
            "--episodes",
            "2",
            "--cameras",
            "none",
            "--out",
            &d,
        ]);
        assert!(ok, "{stderr}");
    }
    let (ok, shown, stderr) = run(&["monitor", "fit", &d, "--kind", "value", "-o", &manifest]);
    assert!(
        ok && shown.contains(
            "calibrated for ≤ 10 % false alarms on 2 failed + 2 successful stretches (2-fold)"
        ) && !stderr.contains("warning"),
        "{shown}{stderr}"
    );
    // A failure monitor has no novelty: its rule asks on risk alone (δ_h is null).
    let (ok, shown, stderr) = run(&[
        "monitor", "fit", &d, "--kind", "failure", "--budget", "0.1", "-o", &manifest,
    ]);
    assert!(ok && shown.contains("Thrifty"), "{shown}{stderr}");
    let (ok, shown, stderr) = run(&["monitor", "eval", &d, "--monitor", &manifest]);
    assert!(ok && shown.contains("4 episodes"), "{shown}{stderr}");
    let (ok, _, stderr) = run(&["monitor", "fit", &d, "--budget", "1.5", "-o", &manifest]);
    assert!(
        !ok && stderr.contains("share of steps in (0, 1)"),
        "{stderr}"
    );
    // A copied episode is refused, naming both files, rather than learnt from twice.
    let first = episodes_in(dir.path()).remove(0);
    let copy = dir.path().join("copy.mcap");
    std::fs::copy(&first, &copy).expect("copy");
    let (ok, _, stderr) = run(&["monitor", "fit", &d, "--kind", "value", "-o", &manifest]);
    assert!(
        !ok && stderr.contains("copy.mcap")
            && stderr.contains(&first.display().to_string())
            && stderr.contains("are the same episode"),
        "{stderr}"
    );
}

/// `monitor fit --calibrate-on DIR` chooses the rule on DIR's rollouts (the policy as it will
/// be monitored), within the budget there, and says so; a folder of one outcome keeps the
/// rule, with the warning and the reason.
#[cfg(unix)]
#[test]
fn a_monitor_calibrated_on_rollouts_meets_its_budget_there_and_one_outcome_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (train, rollouts, clean) = (
        dir.path().join("train"),
        dir.path().join("rollouts"),
        dir.path().join("clean"),
    );
    for (folder, seed, protocols) in [
        (&train, "0", &["demo", "dagger-label"][..]),
        (&rollouts, "300", &["demo", "dagger-label"][..]),
        (&clean, "600", &["demo"][..]),
    ] {
        for protocol in protocols {
            let (ok, _, stderr) = run(&[
                "record",
                "--protocol",
                protocol,
                "--episodes",
                "3",
                "--seed",
                seed,
                "--cameras",
                "none",
                "--out",
                &folder.display().to_string(),
            ]);
            assert!(ok, "{stderr}");
        }
    }
    let manifest = dir.path().join("v.monitor.json");
    let fit_on = |calibration: &Path| {
        run(&[
            "monitor",
            "fit",
            &train.display().to_string(),
            "--kind",
            "value",
            "--calibrate-on",
            &calibration.display().to_string(),
            "-o",
            &manifest.display().to_string(),
        ])
    };
    let (ok, shown, stderr) = fit_on(&rollouts);
    assert!(
        ok && shown.contains(&format!("(rollouts in {})", rollouts.display()))
            && shown.contains(
                "calibrated for ≤ 10 % false alarms on 3 failed + 3 successful stretches"
            ),
        "{shown}{stderr}"
    );
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).expect("read")).expect("json");
    let calibration = &stored["calibration"];
    assert_eq!(calibration["folds"], 0, "{calibration}");
    let rate = calibration["false_alarm_rate"].as_f64().expect("a rate");
    assert!(
        rate <= 0.1 && !stderr.contains("warning"),
        "{calibration} {stderr}"
    );
    let (ok, shown, stderr) = fit_on(&clean);
    assert!(
        ok && stderr.contains("warning: the rule is not calibrated")
            && stderr.contains("hold 0 failed and 3 successful stretches"),
        "{shown}{stderr}"
    );
    // The training episodes themselves are no held-aside rollouts.
    let (ok, _, stderr) = fit_on(&train);
    assert!(
        !ok && stderr.contains("is also a training episode"),
        "{stderr}"
    );
}

/// The DAgger loop headless, and the behaviour cloning trainer a user points at its rounds:
/// every round's folder holds its episodes and a policy that `eval` drives; a fit is the
/// same from the same seed; rollouts nobody corrected teach nothing; a lift policy is
/// refused for the door, naming its file.
#[test]
fn the_dagger_loop_writes_rounds_whose_policies_load_and_fit_refuses_what_teaches_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("loop");
    let json = dir.path().join("rounds.json");
    let (o, j) = (out.display().to_string(), json.display().to_string());
    let (ok, shown, stderr) = run(&[
        "dagger",
        "--rounds",
        "1",
        "--demos",
        "2",
        "--episodes-per-round",
        "2",
        "--eval-episodes",
        "1",
        "--steps",
        "100",
        "--out",
        &o,
        "--json",
        &j,
    ]);
    assert!(ok, "{stderr}");
    assert!(shown.contains("held-out"), "the table: {shown}");
    let text = std::fs::read_to_string(&json).expect("the summary");
    let rounds: Vec<serde_json::Value> = serde_json::from_str(&text).expect("JSON");
    assert_eq!(rounds.len(), 2, "round 0 (demos) and round 1");
    let labelled = |r: &serde_json::Value| r["labelled_steps_so_far"].as_u64().expect("steps");
    assert_eq!(rounds[0]["human_steps"], 0, "demos are not corrections");
    assert!(labelled(&rounds[0]) > 0);
    assert!(
        labelled(&rounds[1]) >= labelled(&rounds[0]),
        "round 1 aggregates round 0's data: {text}"
    );
    for round in ["round-0", "round-1"] {
        let folder = out.join(round);
        assert!(folder.join("round.json").is_file(), "{round}");
        assert!(folder.join("policy.policy.json").is_file(), "{round}");
        assert!(!episodes_in(&folder.join("episodes")).is_empty(), "{round}");
        // A lift loop fits one network a round (`loop_members`).
        let text = std::fs::read_to_string(folder.join("policy.policy.json")).expect("policy");
        let manifest: serde_json::Value = serde_json::from_str(&text).expect("JSON");
        assert!(manifest["model"]["mlp"]["weights"].is_string(), "{text}");
        assert!(
            manifest["model"]["mlp"]["members"].is_null(),
            "one network: {text}"
        );
    }

    // A round folder is not a dataset folder: the refusal points at its episodes.
    let bc = dir.path().join("bc.policy.json");
    let b = bc.display().to_string();
    let round0 = out.join("round-0").display().to_string();
    let (ok, _, stderr) = run(&["policy", "fit", &round0, "-o", &b]);
    assert!(!ok && stderr.contains("round-0/episodes"), "{stderr}");

    // Fitted twice from one seed: the same weights.
    let episodes0 = format!("{round0}/episodes");
    let episodes1 = out.join("round-1").join("episodes").display().to_string();
    let fit = |path: &str| {
        run(&[
            "policy", "fit", &episodes0, &episodes1, "--hidden", "32,32", "--steps", "50",
            "--seed", "3", "-o", path,
        ])
    };
    let (ok, shown, stderr) = fit(&b);
    assert!(ok, "{stderr}");
    assert!(shown.contains("fitted a policy on"), "{shown}");
    let again = dir.path().join("again.policy.json");
    let (ok, _, stderr) = fit(&again.display().to_string());
    assert!(ok, "{stderr}");
    let weights = |name: &str| std::fs::read(dir.path().join(name)).expect("weights");
    assert_eq!(weights("bc.safetensors"), weights("again.safetensors"));
    let (ok, shown, stderr) = run(&["policy", "show", &b]);
    assert!(ok, "{stderr}");
    assert!(shown.contains("inputs: tcp_x"), "{shown}");
    assert!(shown.contains("gripper: open"), "{shown}");

    // The fitted policy drives alone; its own rollouts teach nothing.
    let rollouts = dir.path().join("rollouts").display().to_string();
    let (ok, shown, stderr) = run(&[
        "eval",
        "--policy",
        &b,
        "--episodes",
        "1",
        "--out",
        &rollouts,
    ]);
    assert!(ok, "{stderr}");
    assert!(shown.contains("success"), "{shown}");
    let (ok, _, stderr) = run(&["policy", "fit", &rollouts, "-o", &b]);
    assert!(!ok && stderr.contains("nothing to learn from"), "{stderr}");
    assert!(bc.is_file(), "a refused fit leaves the policy there was");
    let (ok, _, stderr) = run(&["eval", "--policy", &b, "--task", "door", "--episodes", "1"]);
    assert!(
        !ok && stderr.contains("bc.policy.json") && stderr.contains("door"),
        "{stderr}"
    );
}

#[test]
fn a_robot_gated_loop_calibrates_the_next_rounds_monitor_on_the_rounds_policy_alone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("loop");
    let o = out.display().to_string();
    let args = |calibration_seed: &str| {
        vec![
            "dagger",
            "--protocol",
            "robot-gated",
            "--rounds",
            "1",
            "--demos",
            "3",
            "--episodes-per-round",
            "1",
            "--eval-episodes",
            "1",
            "--steps",
            "100",
            "--calibration-episodes",
            "6",
            "--calibration-seed",
            calibration_seed,
            "--out",
            &o,
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>()
    };
    let (ok, _, stderr) = run(&args("60000").iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{stderr}");
    // The last round's monitor watches no round: no rollouts for it.
    assert!(!out.join("round-1").join("calibration").exists());
    assert!(out.join("round-1").join("monitor.monitor.json").is_file());
    let round = "round-0";
    // The round's policy alone on six seeds of their own, none of them trained or held
    // out on.
    let folder = out.join(round).join("calibration");
    let rollouts = episodes_in(&folder);
    let mut seeds: Vec<u64> = rollouts
        .iter()
        .map(|p| {
            let file = tandem_episode::EpisodeFile::open(p).expect("a rollout reads");
            assert_eq!(file.info.protocol, "demo", "{}", p.display());
            file.info.seed
        })
        .collect();
    seeds.sort_unstable();
    assert_eq!(seeds, (60000..60006).collect::<Vec<_>>(), "{round}");
    // The monitor says how its rule was chosen: on those rollouts, or, when they hold
    // too few failures or successes, cross-fitted with the reason on the terminal.
    let text = std::fs::read_to_string(out.join(round).join("monitor.monitor.json"))
        .expect("the round's monitor");
    let manifest: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let calibration = &manifest["calibration"];
    let on_rollouts = calibration["rollouts"]
        .as_str()
        .is_some_and(|r| r.ends_with(&format!("{round}/calibration")));
    assert!(
        on_rollouts || stderr.contains(&format!("{round}/calibration hold")),
        "{round}: {calibration} / {stderr}"
    );

    // Calibration seeds among the held-out or the training ones would flatter the rule:
    // refused before anything runs.
    for seed in ["100000", "2"] {
        let (ok, _, stderr) = run(&args(seed).iter().map(String::as_str).collect::<Vec<_>>());
        assert!(
            !ok && stderr.contains("meet the training seeds")
                && stderr.contains("--calibration-seed"),
            "{seed}: {stderr}"
        );
    }
}

#[test]
fn bench_dagger_sets_the_rounds_against_behaviour_cloning_on_as_many_labelled_steps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let json = dir.path().join("bench.json");
    let (ok, shown, stderr) = run(&[
        "bench",
        "dagger",
        "--tasks",
        "lift",
        "--rounds",
        "1",
        "--demos",
        "2",
        "--episodes-per-round",
        "1",
        "--eval-episodes",
        "1",
        "--steps",
        "50",
        "--jobs",
        "1",
        "--json",
        &json.display().to_string(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        shown.contains("dagger  round 0:") && shown.contains("bc "),
        "{shown}"
    );
    let text = std::fs::read_to_string(&json).expect("the figures");
    let figures: Vec<serde_json::Value> = serde_json::from_str(&text).expect("JSON");
    let lift = &figures[0];
    // Lift's fits are one network each, the loop's and behaviour cloning's alike.
    assert_eq!(lift["members"], 1, "{text}");
    assert!(shown.contains("lift (1 network a fit)"), "{shown}");
    let rounds = lift["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2);
    let last = rounds[1]["labelled_steps_so_far"]
        .as_u64()
        .expect("labelled");
    let bc = lift["bc_labelled_steps"].as_u64().expect("bc labelled");
    // Whole demos: at least as many labelled steps, less than one demo more.
    assert!(
        bc >= last && bc < last + 200,
        "bc {bc} against the loop's {last}"
    );
}

/// A FIFO named as a URDF, a monitor, a policy or a dataset description is refused at once,
/// naming the file and saying what it is (each blocked for ever), and `/dev/zero` as a URDF
/// is not read until memory runs out.
#[cfg(unix)]
#[test]
fn special_files_given_as_inputs_are_refused_at_once_not_blocked_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    std::fs::create_dir(&data).expect("mkdir");
    let fifo = |path: &Path| {
        let made = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .expect("mkfifo");
        assert!(made.success());
        path.display().to_string()
    };
    let urdf = fifo(&dir.path().join("robot.urdf"));
    let monitor = fifo(&dir.path().join("m.monitor.json"));
    let policy = fifo(&dir.path().join("p.policy.json"));
    fifo(&data.join("dataset.json"));
    // Manifests that name a FIFO as their model.
    let width = tests::lift_policy_width();
    let onnx_policy = tests::write_onnx_policy(dir.path(), "fp", &vec![0.0; width * 9], &[0.0; 9])
        .display()
        .to_string();
    let onnx_monitor =
        tests::write_onnx_monitor(dir.path(), "fm", "value", &vec![0.0; width], &[0.0])
            .display()
            .to_string();
    for model in ["fp.onnx", "fm.onnx"] {
        std::fs::remove_file(dir.path().join(model)).expect("rm");
        fifo(&dir.path().join(model));
    }
    let profile = fifo(&dir.path().join("arm.profile.toml"));
    let arm = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../assets/robots/arm7.urdf")
        .display()
        .to_string();
    let d = data.display().to_string();
    for (args, named, what) in [
        (vec!["robot", "inspect", &urdf], urdf.as_str(), "a FIFO"),
        (
            vec!["monitor", "show", &monitor],
            monitor.as_str(),
            "a FIFO",
        ),
        (vec!["policy", "show", &policy], policy.as_str(), "a FIFO"),
        (vec!["policy", "show", &onnx_policy], "fp.onnx", "a FIFO"),
        (
            vec!["run", "--urdf", &arm, "--robot-profile", &profile],
            profile.as_str(),
            "a FIFO",
        ),
        (
            vec!["monitor", "show", &onnx_monitor],
            "fm.onnx",
            "not a regular file",
        ),
        (
            vec!["robot", "inspect", "/dev/zero"],
            "/dev/zero",
            "a device",
        ),
        (
            vec![
                "record",
                "--cameras",
                "none",
                "--episodes",
                "1",
                "--out",
                &d,
            ],
            "dataset.json",
            "a FIFO",
        ),
    ] {
        // A bound, in case it blocks again: `timeout` ends it with status 124.
        let output = std::process::Command::new("timeout")
            .arg("60")
            .arg(env!("CARGO_BIN_EXE_tandem"))
            .args(&args)
            .output()
            .expect("run tandem");
        assert_ne!(output.status.code(), Some(124), "{args:?} blocked");
        let said = String::from_utf8_lossy(&output.stderr);
        assert!(
            said.contains(named) && said.contains(what),
            "{args:?}: {said}"
        );
    }
}

#[test]
fn a_monitor_that_stops_while_recording_keeps_the_episode_and_exits_non_zero() {
    let dir = tempfile::tempdir().expect("tempdir");
    let manifest = tests::overflowing_onnx_monitor(dir.path());
    let data = dir.path().join("data");
    let (ok, shown, stderr) = run(&[
        "record",
        "--protocol",
        "robot-gated",
        "--episodes",
        "3",
        "--cameras",
        "none",
        "--monitor",
        &manifest.display().to_string(),
        "--out",
        &data.display().to_string(),
    ]);
    assert!(!ok, "exit 0 with a monitor that stopped: {shown}{stderr}");
    assert!(
        stderr.contains("the monitor overflow stopped at step")
            && stderr.contains("is kept")
            && stderr.contains("inf"),
        "{stderr}"
    );
    let kept = episodes_in(&data);
    assert_eq!(
        kept.len(),
        1,
        "the episode is kept, no more recorded: {kept:?}"
    );
}

#[test]
fn monitors_are_not_fitted_or_evaluated_on_an_episode_whose_crc_fails() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path().display().to_string();
    let (ok, _, stderr) = run(&[
        "record",
        "--episodes",
        "2",
        "--cameras",
        "none",
        "--compression",
        "none",
        "--out",
        &d,
    ]);
    assert!(ok, "{stderr}");
    // One digit of one step's `t`: the JSON still decodes, only the CRC tells.
    let damaged = episodes_in(dir.path()).remove(0);
    let mut bytes = std::fs::read(&damaged).expect("read");
    let at = bytes
        .windows(6)
        .position(|w| w == b"\"t\":0.")
        .expect("a step's time")
        + 6;
    bytes[at] = if bytes[at] == b'9' { b'8' } else { b'9' };
    std::fs::write(&damaged, bytes).expect("write");
    let name = damaged.display().to_string();
    let manifest = dir.path().join("v.monitor.json").display().to_string();
    let (ok, _, stderr) = run(&["monitor", "fit", &d, "--kind", "novelty", "-o", &manifest]);
    assert!(
        !ok && stderr.contains(&name) && stderr.contains("CRC"),
        "{stderr}"
    );
    assert!(!Path::new(&manifest).exists(), "nothing fitted");
    let (ok, _, stderr) = run(&["episode", "verify", &name, "--no-write"]);
    assert!(!ok && stderr.contains("CRC"), "{stderr}");
    // Not called whole: repaired up to the damaged chunk, or (its first chunk) said so.
    let (ok, shown, stderr) = run(&["episode", "recover", &name]);
    assert!(
        !stderr.contains("a whole episode")
            && (ok || stderr.contains("not one step can be read from it")),
        "{shown}{stderr}"
    );
}

#[test]
fn a_signal_while_recording_keeps_the_episode_as_abort_and_records_no_more() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let dir = tempfile::tempdir().expect("tempdir");
        let data = dir.path().join("data");
        // Paced at real time, so the signal comes in the first of five episodes.
        let child = tandem()
            .args([
                "record",
                "--episodes",
                "5",
                "--speed",
                "1",
                "--cameras",
                "none",
            ])
            .arg("--out")
            .arg(&data)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run tandem");
        let started = Instant::now();
        let recording = || {
            std::fs::read_dir(&data)
                .into_iter()
                .flatten()
                .flatten()
                .any(|e| e.file_name().to_string_lossy().ends_with(".mcap.part"))
        };
        while !recording() {
            assert!(started.elapsed().as_secs() < 60, "record never started");
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_secs(1));
        let pid = libc::pid_t::try_from(child.id()).expect("a pid");
        // SAFETY: sending a signal to the child this test started and has not reaped.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
        let output = child.wait_with_output().expect("tandem exits");
        let stderr = String::from_utf8_lossy(&output.stderr);
        // Ended by its own error (exit 1), not by the signal.
        assert_eq!(output.status.code(), Some(1), "signal {signal}: {stderr}");
        assert!(
            stderr.contains("interrupted:") && stderr.contains("labelled abort (closed)"),
            "signal {signal}: {stderr}"
        );
        let left: Vec<String> = std::fs::read_dir(&data)
            .expect("ls")
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|name| name.contains(".mcap"))
            .collect();
        let kept = episodes_in(&data);
        assert_eq!(
            kept.len(),
            1,
            "signal {signal}: one episode, no part: {left:?}"
        );
        assert_eq!(left.len(), 1, "signal {signal}: nothing else: {left:?}");
        let file = tandem_episode::EpisodeFile::open(&kept[0]).expect("the kept episode reads");
        let outcome = &file.outcome;
        assert_eq!(
            (outcome.termination.name(), outcome.failure_reason.as_str()),
            ("abort", "closed"),
            "signal {signal}"
        );
        assert!(outcome.num_steps >= 10, "signal {signal}: {outcome:?}");
        let events = file.events().expect("events");
        assert!(
            events
                .iter()
                .any(|e| e.kind == tandem_episode::EventKind::OperatorStop),
            "signal {signal}: no operator_stop event in {events:?}"
        );
    }
}

#[test]
fn an_episode_the_expert_times_out_says_where_it_stalled_in_the_file_and_on_the_terminal() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    let (ok, shown, stderr) = run(&[
        "record",
        "--inject",
        "timeout",
        "--episodes",
        "1",
        "--cameras",
        "none",
        "--out",
        &data.display().to_string(),
    ]);
    assert!(ok, "{shown}{stderr}");
    assert!(
        shown.contains("timeout")
            && shown.contains("\n  stalled: the scripted expert was told to time out"),
        "{shown}"
    );
    let kept = episodes_in(&data);
    let file = tandem_episode::EpisodeFile::open(&kept[0]).expect("the episode reads");
    let events = file.events().expect("events");
    let stalled: Vec<_> = events
        .iter()
        .filter(|e| e.kind == tandem_episode::EventKind::Stalled)
        .collect();
    assert_eq!(stalled.len(), 1, "{events:?}");
    assert_eq!(
        stalled[0].step + 1,
        file.outcome.num_steps,
        "at the last step"
    );
    assert!(stalled[0].message.contains("`hover`"), "{:?}", stalled[0]);
}
