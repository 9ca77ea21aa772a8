//! The recorder as a user meets it: `tandem record` killed at random moments, stopped by a
//! file-size limit, and `tandem episode relabel` killed mid-way. Nothing older than 1.5 s
//! before a kill is lost, and every file comes back whole.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::common;

use common::{episodes_in, tandem};
use rand::{Rng, SeedableRng};
use tandem_episode::{EpisodeFile, RecoverError, Step, Termination, recover, recover_folder};

const SEED: u64 = 3;

/// Records one expert episode into `dir` with `extra` options (state only unless they name
/// cameras) and returns its file.
fn record_one(dir: &Path, extra: &[&str]) -> PathBuf {
    let cameras: &[&str] = if extra.contains(&"--cameras") {
        &[]
    } else {
        &["--cameras", "none"]
    };
    let status = tandem()
        .args(["record", "--episodes", "1"])
        .args(cameras)
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .status()
        .expect("run tandem record");
    assert!(status.success());
    episodes_in(dir).remove(0)
}

/// The steps of an uninterrupted recording of `seed`.
fn reference(seed: u64) -> Vec<Step> {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = record_one(dir.path(), &["--seed", &seed.to_string()]);
    EpisodeFile::open(&path)
        .expect("open")
        .steps()
        .expect("steps")
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[test]
fn a_recording_killed_at_random_moments_loses_at_most_the_last_second() {
    let references = [reference(SEED), reference(SEED + 1)];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let trials = 20;
    let mut interrupted = 0;
    for trial in 0..trials {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut child = tandem()
            .args([
                "record",
                "--cameras",
                "none",
                "--episodes",
                "2",
                "--speed",
                "1",
                "--seed",
                &SEED.to_string(),
            ])
            .arg("--out")
            .arg(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn tandem record");
        let delay = Duration::from_millis(rng.random_range(200..4500));
        std::thread::sleep(delay);
        let killed_at = now_ns();
        // SIGKILL: no chance to flush anything.
        child.kill().expect("kill");
        child.wait().expect("wait");

        for result in recover_folder(dir.path()).expect("recover") {
            match result {
                Ok(recovery) => {
                    interrupted += 1;
                    assert_eq!(recovery.outcome.termination, Termination::Interrupted);
                }
                // Killed before its first step reached the disk: nothing to keep, and the
                // part is in the trash rather than counted as a 0-step episode.
                Err(RecoverError::Empty { path, trashed, .. }) => {
                    interrupted += 1;
                    assert!(
                        !path.exists(),
                        "trial {trial}: the empty part left the dataset"
                    );
                    assert!(
                        trashed.is_file(),
                        "trial {trial}: the empty part is in the trash"
                    );
                }
                Err(e) => panic!("trial {trial}: {e}"),
            }
        }
        for path in episodes_in(dir.path()) {
            let file = EpisodeFile::open(&path).unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            let reference = &references[(file.info.seed - SEED) as usize];
            let steps = file.steps().expect("steps");
            assert_eq!(
                steps[..],
                reference[..steps.len()],
                "trial {trial}: identical steps"
            );
            assert_eq!(file.outcome.num_steps as usize, steps.len());
            if file.outcome.termination == Termination::Interrupted {
                // Every step whose time came 1.5 s or more before the kill is there.
                let deadline = killed_at.saturating_sub(1_500_000_000);
                let due = reference
                    .iter()
                    .filter(|s| file.info.start_time_ns + (s.t * 1e9) as u64 <= deadline)
                    .count();
                assert!(
                    steps.len() >= due,
                    "trial {trial} (kill after {delay:?}): {} steps recovered, {due} were due",
                    steps.len()
                );
            } else {
                assert_eq!(
                    steps.len(),
                    reference.len(),
                    "a finished episode is complete"
                );
            }
        }
    }
    assert!(
        interrupted >= trials / 2,
        "most kills hit a recording ({interrupted})"
    );
}

#[test]
fn a_file_size_limit_stops_the_recording_with_an_error_and_the_part_recovers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let output = Command::new("prlimit")
        .arg("--fsize=3000000")
        .arg(env!("CARGO_BIN_EXE_tandem"))
        .args([
            "record",
            "--episodes",
            "2",
            "--cameras",
            "test-pattern",
            // Raw images fill the limit within an episode (H.264 would take far longer).
            "--video",
            "raw",
            "--seed",
        ])
        .arg(SEED.to_string())
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run prlimit (util-linux)");
    assert!(!output.status.success(), "the recording must fail");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(".mcap.part"),
        "the error names the file: {stderr}"
    );
    assert!(stderr.contains("File too large"), "and the cause: {stderr}");
    let results = recover_folder(dir.path()).expect("recover");
    assert_eq!(results.len(), 1, "one part left");
    let recovery = results.into_iter().next().expect("one").expect("recovers");
    let file = EpisodeFile::open(&recovery.path).expect("open");
    let steps = file.steps().expect("steps");
    assert!(
        !steps.is_empty(),
        "what was written before the limit is kept"
    );
    let reference = reference(SEED);
    assert_eq!(steps[..], reference[..steps.len()]);
    assert!(file.image_count("overhead") > 0);
}

/// A small tmpfs mounted for a test, unmounted on drop.
struct SmallDisk {
    dir: tempfile::TempDir,
}

impl SmallDisk {
    /// Mounts `size` (e.g. `4m`) of tmpfs, or says why it cannot (not root, no mount
    /// permission in the sandbox).
    fn mount(size: &str) -> Result<Self, String> {
        let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
        let output = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !output.status.success() {
            return Err(String::from_utf8_lossy(&output.stderr).trim().to_string());
        }
        Ok(Self { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

#[test]
fn a_full_disk_stops_the_recording_with_its_cause_and_earlier_episodes_are_untouched() {
    let disk = match SmallDisk::mount("6m") {
        Ok(disk) => disk,
        Err(why) => {
            eprintln!("skipped: a full-disk test needs to mount a small tmpfs (as root): {why}");
            return;
        }
    };
    let earlier = record_one(disk.path(), &["--seed", &SEED.to_string()]);
    let before = std::fs::read(&earlier).expect("read");
    let output = tandem()
        .args([
            "record",
            "--episodes",
            "3",
            "--cameras",
            "test-pattern",
            // Raw images fill the limit within an episode (H.264 would take far longer).
            "--video",
            "raw",
            "--seed",
        ])
        .arg((SEED + 1).to_string())
        .arg("--out")
        .arg(disk.path())
        .output()
        .expect("run tandem record");
    assert!(
        !output.status.success(),
        "the recording must fail on a full disk"
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("No space left on device"),
        "the cause: {stderr}"
    );
    assert!(stderr.contains(".mcap.part"), "the file: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        std::fs::read(&earlier).expect("read"),
        before,
        "the earlier episode is untouched"
    );
    // What was written is still there, for a recovery once there is room again.
    let parts: Vec<PathBuf> = std::fs::read_dir(disk.path())
        .expect("ls")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(".mcap.part"))
        .collect();
    assert_eq!(parts.len(), 1, "the interrupted part is kept");
    let kept = std::fs::read(&parts[0]).expect("read the part");
    let roomy = tempfile::tempdir().expect("tempdir");
    let moved = roomy.path().join(parts[0].file_name().expect("name"));
    std::fs::write(&moved, kept).expect("copy the part out");
    let recovered = recover(&moved).expect("it recovers once there is room");
    assert!(
        recovered.steps > 0,
        "steps written before the disk filled are kept"
    );
}

#[test]
fn a_relabel_killed_at_any_moment_leaves_a_whole_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = record_one(dir.path(), &["--cameras", "test-pattern"]);
    let original = EpisodeFile::open(&path).expect("open");
    let steps = original.steps().expect("steps");
    // How long an uninterrupted relabel takes, to spread the kills over it.
    let copy = dir.path().join("timing.mcap");
    std::fs::copy(&path, &copy).expect("copy");
    let relabel = |file: &Path, labeler: &str| {
        tandem()
            .args(["episode", "relabel"])
            .arg(file)
            .args([
                "--outcome",
                "failure",
                "--reason",
                "dropped",
                "--labeler",
                labeler,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn relabel")
    };
    let started = Instant::now();
    assert!(relabel(&copy, "timing").wait().expect("wait").success());
    let full = started.elapsed().as_millis() as u64 + 1;
    std::fs::remove_file(&copy).expect("rm");

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let temp = path.with_extension("mcap.relabel");
    let check = |trial: &str| {
        let file = EpisodeFile::open(&path).unwrap_or_else(|e| panic!("{trial}: {e}"));
        assert_eq!(file.steps().expect("steps"), steps, "{trial}: all data");
        assert_eq!(file.revisions.len() as u32 + 1, file.outcome.revision);
        // Temporary files of killed relabels are cleaned up on the next start.
        recover_folder(dir.path()).expect("clean");
        assert_eq!(episodes_in(dir.path()), vec![path.clone()]);
        assert!(!temp.exists(), "{trial}: the temporary is removed");
        file.outcome
    };
    // Killed at random moments over one and a half times its run.
    for trial in 0..12 {
        let mut child = relabel(&path, &format!("random{trial}"));
        std::thread::sleep(Duration::from_millis(rng.random_range(0..full * 3 / 2)));
        let _ = child.kill();
        child.wait().expect("wait");
        check(&format!("random kill {trial}"));
    }
    // Killed for certain in the middle of the rewrite: as soon as the temporary appears.
    for trial in 0..3 {
        let before = EpisodeFile::open(&path).expect("open").outcome;
        let mut child = relabel(&path, &format!("mid{trial}"));
        let started = Instant::now();
        while !temp.exists() && started.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_micros(200));
        }
        assert!(temp.exists(), "the relabel never started its rewrite");
        child.kill().expect("kill");
        child.wait().expect("wait");
        let after = check(&format!("mid-rewrite kill {trial}"));
        assert_eq!(
            after, before,
            "a relabel killed mid-rewrite leaves the old label"
        );
    }
    // And one left to finish changes the label, keeping the old one.
    let mut child = relabel(&path, "last");
    child.wait().expect("wait");
    let outcome = check("finished relabel");
    assert_eq!(outcome.labeler, "last");
}
