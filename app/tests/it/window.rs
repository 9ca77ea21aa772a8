//! The real window under Xvfb: it starts, renders, lets the expert drive for a few seconds,
//! saves a screenshot that shows the scene, writes its timing figures and exits cleanly
//! (`--frames` and SIGTERM with a take open finish it, leaving no part file); and it runs
//! whole VBT and HG-DAgger episodes with the scripted operators, and a robot-gated one whose
//! monitor asks for help.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// An Xvfb server on a free display, stopped on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Xvfb {
    fn start() -> Self {
        let mut child = Command::new("Xvfb")
            .args([
                "-displayfd",
                "1",
                "-screen",
                "0",
                "1600x900x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start Xvfb (CI installs the xvfb package)");
        let stdout = child.stdout.take().expect("Xvfb stdout");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("Xvfb prints its display number");
        let number = line.trim();
        assert!(!number.is_empty(), "Xvfb did not start");
        Self {
            child,
            display: format!(":{number}"),
        }
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn the_window_renders_the_expert_driving_and_exits_cleanly() {
    let xvfb = Xvfb::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let shot = dir.path().join("window.png");
    let stats = dir.path().join("stats.json");
    let output = Command::new(env!("CARGO_BIN_EXE_tandem"))
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .args(["--operator", "expert", "--no-devices", "--frames", "240"])
        .arg("--out")
        .arg(dir.path().join("dataset"))
        .arg("--screenshot")
        .arg(&shot)
        .arg("--stats")
        .arg(&stats)
        .output()
        .expect("run tandem");
    assert!(
        output.status.success(),
        "tandem exited with {}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );

    let figures: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&stats).expect("stats written")).expect("json");
    assert!(figures["frames"].as_u64().unwrap_or(0) >= 240, "{figures}");
    assert!(
        figures["control_steps"].as_u64().unwrap_or(0) >= 20,
        "the expert drove for at least a second: {figures}"
    );
    assert_eq!(figures["window_px"], serde_json::json!([1280.0, 720.0]));

    let image = image::open(&shot)
        .expect("the screenshot is a PNG")
        .to_rgb8();
    assert_eq!(image.dimensions(), (1280, 720));
    let count =
        |xs: std::ops::Range<u32>, ys: std::ops::Range<u32>, class: fn([i32; 3]) -> bool| {
            ys.flat_map(|y| xs.clone().map(move |x| (x, y)))
                .filter(|&(x, y)| class(image.get_pixel(x, y).0.map(i32::from)))
                .count()
        };
    let red = |[r, g, b]: [i32; 3]| r > 150 && g < 80 && b < 80;
    let table = |[r, g, b]: [i32; 3]| r > 120 && r > b + 25 && g > b && r - g < 40;
    // The viewport (centre of the window) shows the red cube and the wooden table.
    let cube_px = count(320..940, 100..700, red);
    assert!(
        cube_px > 50,
        "no cube in the viewport ({cube_px} red pixels)"
    );
    let table_px = count(320..940, 100..700, table);
    assert!(
        table_px > 20_000,
        "no table in the viewport ({table_px} table pixels)"
    );
    // The cameras panel (right) shows the overhead and wrist images, both mostly table.
    let previews_px = count(950..1270, 40..460, table);
    assert!(
        previews_px > 30_000,
        "no camera images in the cameras panel ({previews_px} table pixels)"
    );
}

/// The dataset a window left when it closed with a take open: that take, the newest
/// episode, finished as `abort` (reason `closed`) with its steps, and no part or rewrite
/// left anywhere.
fn assert_closed_cleanly(data: &std::path::Path) {
    let episodes = common::episodes_in(data);
    let newest = episodes.last().expect("an episode");
    let file = tandem_episode::EpisodeFile::open(newest).expect("the closed take opens");
    assert_eq!(file.outcome.failure_reason, "closed", "{:?}", file.outcome);
    assert!(file.outcome.num_steps > 0);
    let left: Vec<_> = [data.to_path_buf(), data.join(".trash")]
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p.to_string_lossy();
            name.ends_with(".part") || name.ends_with(".relabel")
        })
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// The window on `xvfb`, the expert recording into `data` from the start (no devices, no
/// cameras), not yet run.
fn recording_window(xvfb: &Xvfb, data: &std::path::Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_tandem"));
    command
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .args([
            "--operator",
            "expert",
            "--no-devices",
            "--no-cameras",
            "--record",
        ])
        .arg("--out")
        .arg(data);
    command
}

#[test]
fn frames_running_out_and_sigterm_close_the_window_and_finish_the_open_take() {
    let xvfb = Xvfb::start();
    let dir = tempfile::tempdir().expect("tempdir");
    // `--frames` runs out while the take is recorded (or in review, if the expert was quick).
    let data = dir.path().join("frames");
    let output = recording_window(&xvfb, &data)
        .args(["--frames", "60"])
        .output()
        .expect("run tandem");
    assert!(
        output.status.success(),
        "tandem exited with {}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert_closed_cleanly(&data);

    // SIGTERM while recording.
    let data = dir.path().join("sigterm");
    let child = recording_window(&xvfb, &data)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run tandem");
    // Recording: its part file has grown past its header.
    let started = std::time::Instant::now();
    let recording = || {
        std::fs::read_dir(&data)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| {
                e.file_name().to_string_lossy().ends_with(".mcap.part")
                    && e.metadata().is_ok_and(|m| m.len() > 4096)
            })
    };
    while !recording() {
        assert!(
            started.elapsed().as_secs() < 120,
            "the window never started recording"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    std::thread::sleep(std::time::Duration::from_secs(1));
    let pid = libc::pid_t::try_from(child.id()).expect("a pid");
    // SAFETY: sending a signal to the child this test started and has not reaped.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let output = child.wait_with_output().expect("tandem exits");
    assert!(
        output.status.success(),
        "tandem exited with {} after SIGTERM: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert_closed_cleanly(&data);
}

/// Runs the window with the scripted operators under `protocol` until one episode is kept,
/// and returns the episode file and the screenshot taken as it closed.
fn scripted_episode(
    xvfb: &Xvfb,
    protocol: &str,
    extra: &[&std::ffi::OsStr],
    dir: &std::path::Path,
) -> (std::path::PathBuf, image::RgbImage) {
    let shot = dir.join(format!("{protocol}.png"));
    let data = dir.join(protocol);
    let output = Command::new(env!("CARGO_BIN_EXE_tandem"))
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .args([
            "--protocol",
            protocol,
            "--operator",
            "expert",
            "--no-devices",
        ])
        .args(["--no-cameras", "--record", "--keep-all", "--episodes", "1"])
        .args(extra)
        // A bound, not the expected length: the episode ends the run.
        .args(["--frames", "20000"])
        .arg("--out")
        .arg(&data)
        .arg("--screenshot")
        .arg(&shot)
        .output()
        .expect("run tandem");
    assert!(
        output.status.success(),
        "tandem --protocol {protocol} exited with {}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let episode = std::fs::read_dir(&data)
        .expect("the dataset folder")
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("one episode kept");
    // The `--episodes` exit leaves no take it started unfinished.
    let parts: Vec<_> = std::fs::read_dir(&data)
        .expect("the dataset folder")
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".part"))
        .collect();
    assert!(parts.is_empty(), "{protocol}: {parts:?}");
    let image = image::open(&shot).expect("the screenshot").to_rgb8();
    (episode, image)
}

/// Pixels of the HUD (the left panel) within 40 of `colour` in every channel.
fn hud_pixels(image: &image::RgbImage, colour: [i32; 3]) -> usize {
    pixels_in(image, 0..300, colour)
}

/// Pixels in the columns `xs` within 40 of `colour` in every channel.
fn pixels_in(image: &image::RgbImage, xs: std::ops::Range<u32>, colour: [i32; 3]) -> usize {
    (0..720)
        .flat_map(|y| xs.clone().map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let p = image.get_pixel(x, y).0.map(i32::from);
            (0..3).all(|c| (p[c] - colour[c]).abs() < 40)
        })
        .count()
}

#[test]
fn the_window_runs_whole_scripted_vbt_and_hg_dagger_episodes() {
    let xvfb = Xvfb::start();
    let dir = tempfile::tempdir().expect("tempdir");

    let (episode, image) = scripted_episode(&xvfb, "vbt", &[], dir.path());
    let file = tandem_episode::EpisodeFile::open(&episode).expect("the VBT episode opens");
    assert_eq!(file.info.protocol, "vbt");
    assert_eq!(
        file.outcome.checks["vbt_valid"], "true",
        "{:?}",
        file.outcome
    );
    assert_eq!(file.info.operator, "scripted_vbt");
    // The next episode has begun: the HUD shows the fail phase in its red.
    let red = hud_pixels(&image, [215, 60, 50]);
    assert!(red > 30, "no fail phase in the HUD ({red} red pixels)");

    let (episode, image) = scripted_episode(&xvfb, "hg-dagger", &[], dir.path());
    let file = tandem_episode::EpisodeFile::open(&episode).expect("the HG-DAgger episode opens");
    assert_eq!(file.info.protocol, "hg_dagger");
    assert!(file.outcome.num_interventions >= 1, "{:?}", file.outcome);
    assert!(
        file.outcome.success,
        "the corrected policy succeeds: {:?}",
        file.outcome
    );
    // The new episode starts with the policy driving: the banner in its blue.
    let blue = hud_pixels(&image, [60, 130, 230]);
    assert!(blue > 30, "no POLICY DRIVES banner ({blue} blue pixels)");
}

#[test]
fn the_window_runs_a_robot_gated_episode_whose_monitor_asks_for_help() {
    let xvfb = Xvfb::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let monitor = common::wary_monitor(dir.path());
    let (episode, _) = scripted_episode(
        &xvfb,
        "robot-gated",
        &["--monitor".as_ref(), monitor.as_os_str()],
        dir.path(),
    );
    let file = tandem_episode::EpisodeFile::open(&episode).expect("the episode opens");
    assert_eq!(file.info.protocol, "robot_gated");
    assert_eq!(file.info.protocol_params["monitor"], "wary");
    let steps = file.steps().expect("steps").len();
    let samples = file.monitor().expect("/monitor");
    assert_eq!(samples.len(), steps, "a monitor sample on every step");
    let events = file.events().expect("events");
    let asked = events
        .iter()
        .position(|e| e.kind == tandem_episode::EventKind::HelpRequest)
        .expect("the robot asked for help");
    assert!(
        events[asked..]
            .iter()
            .any(|e| e.kind == tandem_episode::EventKind::Takeover),
        "the scripted human answered: {events:?}"
    );

    // Mid-episode (or in its review, the session paused), the chart's novelty line in its
    // purple runs across the right panel.
    let shot = dir.path().join("chart.png");
    let output = Command::new(env!("CARGO_BIN_EXE_tandem"))
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .args(["--protocol", "robot-gated", "--operator", "expert"])
        .args([
            "--no-devices",
            "--no-cameras",
            "--record",
            "--frames",
            "150",
        ])
        .arg("--monitor")
        .arg(&monitor)
        .arg("--out")
        .arg(dir.path().join("chart"))
        .arg("--screenshot")
        .arg(&shot)
        .output()
        .expect("run tandem");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let image = image::open(&shot).expect("the screenshot").to_rgb8();
    let purple = pixels_in(&image, 940..1280, [170, 90, 220]);
    assert!(
        purple > 60,
        "no novelty line in the chart ({purple} pixels)"
    );
}
