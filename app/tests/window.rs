//! The real window under Xvfb: it starts, renders, lets the expert drive for a few seconds,
//! saves a screenshot that shows the scene, writes its timing figures and exits cleanly.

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
