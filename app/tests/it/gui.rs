//! The window as a person uses it, driven through egui_kittest on a real wgpu device (the
//! CI machine's software Vulkan): keys, buttons, the task chooser, recording, the runtime
//! monitor and errors.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use crate::common;

use std::time::{Duration, Instant};

use egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT, Queryable};
use tandem::gui::GuiArgs;
use tandem::gui::app::TandemApp;
use tandem_episode::EpisodeFile;
use tandem_episode::schema::topic;
use tandem_protocols::operator::OperatorChoice;
use tandem_protocols::protocol::{Driver, ProtocolKind};
use tandem_session::SessionState;
use tandem_session::spec::MonitorInfo;
use tandem_sim::task::TaskKind;

fn args(dir: &std::path::Path) -> GuiArgs {
    GuiArgs {
        out: dir.join("dataset"),
        no_devices: true,
        ..GuiArgs::default()
    }
}

fn harness(args: GuiArgs) -> Harness<'static, TandemApp> {
    Harness::builder()
        .with_size(egui::vec2(1280.0, 720.0))
        .wgpu()
        .build_eframe(move |cc| TandemApp::new(cc, args).expect("the app starts"))
}

/// The window with the scripted expert driving.
fn expert_harness(dir: &std::path::Path) -> Harness<'static, TandemApp> {
    harness(GuiArgs {
        operator: OperatorChoice::Expert,
        ..args(dir)
    })
}

/// Clicks Record and steps the UI until more than `steps` steps are recorded.
fn click_record_and_wait(harness: &mut Harness<'static, TandemApp>, steps: u32) {
    harness.get_by_label("Record").click();
    wait_until(
        harness,
        10.0,
        "recording to start",
        |app| matches!(app.view().state, SessionState::Recording { steps: n, .. } if n > steps),
    );
}

/// Stops the recording, and keeps the episode at its review; returns once it is saved.
fn stop_and_keep(harness: &mut Harness<'static, TandemApp>) {
    harness.get_by_label("Stop recording").click();
    wait_until(harness, 10.0, "the review", |app| {
        matches!(app.view().state, SessionState::Review { .. })
    });
    harness.step();
    harness.get_by_label("Keep (Y)").click();
    wait_until(harness, 10.0, "the episode to be saved", |app| {
        !app.view().saved.is_empty()
    });
}

/// Steps the UI (the session runs in real time on its own thread) until `done` holds.
fn wait_until(
    harness: &mut Harness<'static, TandemApp>,
    seconds: f64,
    what: &str,
    done: impl Fn(&TandemApp) -> bool,
) {
    let start = Instant::now();
    loop {
        harness.step();
        if done(harness.state()) {
            return;
        }
        assert!(
            start.elapsed().as_secs_f64() < seconds,
            "timed out after {seconds} s waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Steps `harness` until a widget labelled `label` is shown (at most `seconds`).
fn wait_for_label(harness: &mut Harness<'static, TandemApp>, seconds: f64, label: &str) {
    let start = Instant::now();
    loop {
        harness.step();
        if harness.query_by_label(label).is_some() {
            return;
        }
        assert!(
            start.elapsed().as_secs_f64() < seconds,
            "timed out after {seconds} s waiting for `{label}`"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn starts_on_lift_with_the_built_in_arm_and_shows_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    harness.step();
    let view = harness.state().view();
    assert_eq!(view.task, TaskKind::Lift);
    assert_eq!(view.robot, "arm7");
    assert!(!view.visuals.is_empty(), "the scene has something to draw");
    harness.get_by_label("lift · arm7");
    harness.get_by_label("Record");
    harness.get_by_label("YOU DRIVE");
    wait_until(&mut harness, 10.0, "the first camera images", |app| {
        app.view().images.contains_key("overhead") && app.view().images.contains_key("wrist")
    });
}

#[test]
fn holding_w_moves_the_tool_forward_and_space_closes_the_gripper_also_after_a_reset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    wait_until(&mut harness, 10.0, "the session to step", |app| {
        app.view().step > 2
    });
    let start = harness.state().view().tcp.translation;

    harness.key_down(egui::Key::W);
    wait_until(&mut harness, 10.0, "the tool to move 3 cm", |app| {
        app.view().tcp.translation.x - start.x > 0.03
    });
    harness.key_up(egui::Key::W);
    harness.step();
    let moved = harness.state().view().tcp.translation - start;
    assert!(
        moved.y.abs() < 0.3 * moved.x && moved.z.abs() < 0.3 * moved.x,
        "W moves along +x, but the tool moved {moved}"
    );

    let open = harness.state().view().gripper_width;
    assert!(open > 0.07, "the gripper starts open ({open} m)");
    harness.key_press(egui::Key::Space);
    wait_until(&mut harness, 10.0, "the gripper to close", |app| {
        app.view().gripper_width < 0.01
    });

    // Backspace resets the task (the gripper opens); one Space press closes it again.
    let seed = harness.state().view().seed;
    harness.key_press(egui::Key::Backspace);
    wait_until(&mut harness, 10.0, "the reset to open the gripper", |app| {
        app.view().seed == seed + 1 && app.view().gripper_width > 0.07
    });
    harness.key_press(egui::Key::Space);
    wait_until(&mut harness, 10.0, "one press to close it again", |app| {
        app.view().gripper_width < 0.01
    });
}

#[test]
fn tab_cycles_the_frame_and_leaves_space_to_the_gripper() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    wait_until(&mut harness, 10.0, "the session to step", |app| {
        app.view().step > 2
    });
    // Tab is the frame key; egui would also focus the first widget of the bar with it.
    let frame = harness.state().view().last.driver.command.frame;
    harness.key_press(egui::Key::Tab);
    wait_until(
        &mut harness,
        10.0,
        "Tab to change the command frame",
        |app| app.view().last.driver.command.frame != frame,
    );
    harness.key_press(egui::Key::Space);
    wait_until(&mut harness, 10.0, "Space to close the gripper", |app| {
        app.view().gripper_width < 0.01
    });
    harness.step();
    harness.step();
    assert!(
        harness.query_by_label("door").is_none(),
        "Space pressed no focused widget (the task list stayed shut)"
    );
    let start = harness.state().view().tcp.translation;
    harness.key_down(egui::Key::W);
    wait_until(&mut harness, 10.0, "W to move the tool 3 cm", |app| {
        (app.view().tcp.translation - start).length() > 0.03
    });
    harness.key_up(egui::Key::W);
}

#[test]
fn the_arrow_keys_drive_the_mobile_base_on_the_door_task() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(GuiArgs {
        task: TaskKind::Door,
        ..args(dir.path())
    });
    wait_until(&mut harness, 10.0, "the session to step", |app| {
        app.view().step > 2
    });
    let start = harness.state().view().tcp.translation;
    harness.key_down(egui::Key::ArrowUp);
    wait_until(
        &mut harness,
        10.0,
        "the base to drive 3 cm forward",
        |app| {
            let view = app.view();
            view.last.driver.command.base[0] > 0.1 && (view.tcp.translation - start).length() > 0.03
        },
    );
    harness.key_up(egui::Key::ArrowUp);
}

#[test]
fn choosing_the_door_task_resets_the_scene_with_the_mobile_arm() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    wait_until(&mut harness, 10.0, "the session to step", |app| {
        app.view().step > 5
    });
    harness.get_by_value("lift").click();
    // The popup is laid out on its first frame and shown from the next.
    harness.step();
    harness.step();
    harness.get_by_label("door").click();
    wait_until(&mut harness, 10.0, "the door scene", |app| {
        app.view().task == TaskKind::Door && app.view().robot == "mobile_arm"
    });
    let view = harness.state().view();
    assert!(
        view.step < 20,
        "the new scene starts from a reset (step {})",
        view.step
    );
    harness.get_by_label("door · mobile_arm");
}

#[test]
fn the_record_button_records_a_valid_episode_with_steps_and_images() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = expert_harness(dir.path());
    harness.step();
    // The expert drives, not the person at the window.
    harness.get_by_label("SCRIPTED OPERATOR DRIVES");
    click_record_and_wait(&mut harness, 20);
    harness.get_by_label("Stop recording").click();
    wait_until(&mut harness, 10.0, "the review", |app| {
        matches!(app.view().state, SessionState::Review { .. })
    });
    // A modal is laid out on its first frame and shown from the next.
    harness.step();
    harness.get_by_label("Episode recorded");
    harness.get_by_label("Keep (Y)").click();
    wait_until(&mut harness, 10.0, "the episode to be saved", |app| {
        !app.view().saved.is_empty()
    });
    let saved = harness.state().view().saved[0].clone();
    let file = EpisodeFile::open(&saved.path).expect("the episode opens");
    let steps = file.message_count(topic::STEP);
    assert!(steps > 20, "{steps} steps");
    assert_eq!(file.info.operator, "expert");
    assert_eq!(
        file.outcome.termination.name(),
        "abort",
        "stopped by the operator"
    );
    for camera in ["overhead", "wrist"] {
        let images = file.image_count(camera);
        assert_eq!(images, steps, "{camera}: one image per step");
    }
    let image = file
        .image_near("overhead", tandem_episode::ImageKind::Color, 0.5)
        .expect("reading an image")
        .expect("an overhead image");
    assert_eq!((image.image.width, image.image.height), (640, 360));
    // The default: H.264 video.
    assert!(file.video_frames("overhead").expect("read").is_some());
}

#[test]
fn the_video_choice_in_the_bar_stores_the_next_recording_raw() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = expert_harness(dir.path());
    harness.step();
    harness.get_by_value("H.264").click();
    step_frames(&mut harness, 2);
    harness
        .get_all_by_label("raw")
        .find(|n| n.accesskit_node().role() != Role::Label)
        .expect("the menu's item")
        .click();
    wait_until(
        &mut harness,
        10.0,
        "the session to take the change",
        |app| {
            app.view()
                .spec
                .as_ref()
                .is_some_and(|s| s.write.video == tandem_episode::VideoCodec::Raw)
        },
    );
    click_record_and_wait(&mut harness, 5);
    stop_and_keep(&mut harness);
    let file = EpisodeFile::open(&harness.state().view().saved[0].path).expect("opens");
    assert!(
        file.video_frames("overhead").expect("read").is_none(),
        "no H.264 stream"
    );
    assert!(
        file.message_count(&topic::camera_image("overhead")) > 5,
        "raw images"
    );
}

/// The window manager's close button: one frame with a close request.
fn request_close(harness: &mut Harness<'static, TandemApp>) {
    harness
        .input_mut()
        .viewports
        .entry(egui::ViewportId::ROOT)
        .or_default()
        .events
        .push(egui::ViewportEvent::Close);
    harness.step();
}

/// Whether the last frame sent the window a command matching `wanted`.
fn sent(harness: &Harness<'static, TandemApp>, wanted: fn(&egui::ViewportCommand) -> bool) -> bool {
    harness
        .output()
        .viewport_output
        .get(&egui::ViewportId::ROOT)
        .is_some_and(|v| v.commands.iter().any(wanted))
}

#[test]
fn closing_the_window_with_an_episode_open_asks_first() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = expert_harness(dir.path());
    let cancels = |c: &egui::ViewportCommand| matches!(c, egui::ViewportCommand::CancelClose);
    let closes = |c: &egui::ViewportCommand| matches!(c, egui::ViewportCommand::Close);

    // Nothing open: the window just closes.
    request_close(&mut harness);
    assert!(
        !sent(&harness, cancels),
        "closing with nothing recorded is not held back"
    );

    click_record_and_wait(&mut harness, 5);
    request_close(&mut harness);
    assert!(
        sent(&harness, cancels),
        "the close is held back while recording"
    );
    harness.step();
    harness.get_by_label("Close Tandem?");
    harness.get_by_label("Cancel (Esc)").click();
    // The click acts in the next frame, the prompt is gone from the one after.
    harness.run_steps(2);
    assert!(harness.query_by_label("Close Tandem?").is_none());
    assert!(matches!(
        harness.state().view().state,
        SessionState::Recording { .. }
    ));

    request_close(&mut harness);
    assert!(sent(&harness, cancels), "asked again at the next close");
    harness.step();
    harness.get_by_label("Stop and review").click();
    wait_until(&mut harness, 10.0, "the review", |app| {
        matches!(app.view().state, SessionState::Review { .. })
    });
    harness.step();
    assert!(harness.query_by_label("Close Tandem?").is_none());
    harness.get_by_label("Episode recorded");

    // In review there is nothing to stop: close anyway, or go back.
    request_close(&mut harness);
    assert!(sent(&harness, cancels));
    harness.step();
    assert!(harness.query_by_label("Stop and review").is_none());
    harness.key_press(egui::Key::Escape);
    harness.run_steps(2);
    assert!(
        harness.query_by_label("Close Tandem?").is_none(),
        "Esc goes back"
    );
    harness.get_by_label("Episode recorded");

    request_close(&mut harness);
    harness.step();
    harness.get_by_label("Close anyway").click();
    harness.step();
    assert!(sent(&harness, closes), "Close anyway closes the window");
    request_close(&mut harness);
    assert!(
        !sent(&harness, cancels),
        "once confirmed, the close goes through"
    );
}

/// Writes a URDF that does not parse as `broken.urdf` in `dir`.
fn write_broken_urdf(dir: &std::path::Path) -> std::path::PathBuf {
    let bad = dir.join("broken.urdf");
    std::fs::write(&bad, "<robot name='x'><link name='a'>").expect("write the fixture");
    bad
}

/// The text of the app's first error notice.
fn first_error(harness: &Harness<'static, TandemApp>) -> String {
    harness
        .state()
        .notices()
        .find(|n| n.error)
        .expect("an error notice")
        .text
        .clone()
}

/// Opens a file dialog with the bar's `opener` button, picks `entry` in it and presses Open.
fn pick_from_dialog(harness: &mut Harness<'static, TandemApp>, opener: &str, entry: &str) {
    harness.get_by_label(opener).click();
    harness.step();
    harness.step();
    harness.get_by_label(entry).click();
    harness.step();
    harness.get_by_label("Open").click();
}

/// The bar's URDF field (its first text field; the policy's is the second).
fn urdf_field<'h>(harness: &'h Harness<'static, TandemApp>) -> egui_kittest::Node<'h> {
    harness
        .get_all_by_role(Role::TextInput)
        .next()
        .expect("the URDF field")
}

/// Steps `frames` UI frames about 20 ms apart, as a key held by a person spans them.
fn step_frames(harness: &mut Harness<'static, TandemApp>, frames: usize) {
    for _ in 0..frames {
        harness.step();
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_bad_urdf_picked_in_the_file_dialog_is_an_error_message_in_the_window() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_broken_urdf(dir.path());
    std::fs::write(dir.path().join("notes.txt"), "not a robot").expect("write the fixture");
    let mut harness = harness(args(dir.path()));
    harness.step();
    // The dialog opens on the folder of the typed path.
    let field = urdf_field(&harness);
    field.focus();
    field.type_text(&dir.path().join("x.urdf").display().to_string());
    harness.step();
    harness.get_by_label("Open URDF…").click();
    harness.step();
    harness.step();
    assert!(
        harness.query_by_label_contains("notes.txt").is_none(),
        "the dialog lists only URDF files"
    );
    harness.get_by_label("🗋 broken.urdf").click();
    harness.step();
    harness.get_by_label("Open").click();
    harness.step();
    harness.step();
    assert!(
        harness.query_by_label("🗋 broken.urdf").is_none(),
        "the file dialog closed"
    );
    // A dialog names the file and the line, and the session keeps the robot it had (the
    // session thread builds the robot and answers within a control period or two).
    wait_for_label(&mut harness, 5.0, "This robot cannot be driven");
    harness.get_by_label_contains("broken.urdf: line 1");
    harness.get_by_label_contains("not well-formed XML");
    harness.get_by_label("Keep driving arm7").click();
    step_frames(&mut harness, 3);
    assert!(
        harness
            .query_by_label("This robot cannot be driven")
            .is_none()
    );
    assert_eq!(harness.state().view().robot, "arm7");
    harness.get_by_value("arm7");
}

#[test]
fn a_bad_urdf_on_the_command_line_stops_at_a_dialog_and_records_nothing_until_answered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(GuiArgs {
        urdf: Some(write_broken_urdf(dir.path())),
        record: true,
        ..args(dir.path())
    });
    step_frames(&mut harness, 5);
    harness.get_by_label("This robot cannot be driven");
    harness.get_by_label_contains("broken.urdf: line 1");
    // Enter, the record key, does nothing behind the dialog.
    harness.key_press(egui::Key::Enter);
    step_frames(&mut harness, 5);
    assert!(
        matches!(harness.state().view().state, SessionState::Practice),
        "nothing recorded with a robot nobody chose: {:?}",
        harness.state().view().state
    );
    harness.get_by_label("Drive the built-in arm7").click();
    wait_until(&mut harness, 10.0, "the asked-for recording", |app| {
        matches!(app.view().state, SessionState::Recording { .. })
    });
    assert_eq!(harness.state().view().robot, "arm7");
}

#[test]
fn a_typed_urdf_path_and_enter_drive_that_robot() {
    let dir = tempfile::tempdir().expect("tempdir");
    let builtin = tandem_sim::assets::assets_dir().join("robots/arm7.urdf");
    let urdf = std::fs::read_to_string(&builtin)
        .expect("the built-in arm's URDF")
        .replace("<robot name=\"arm7\">", "<robot name=\"my_arm\">");
    assert!(urdf.contains("my_arm"), "the fixture is renamed");
    let path = dir.path().join("my_arm.urdf");
    std::fs::write(&path, urdf).expect("write the fixture");
    let mut harness = harness(args(dir.path()));
    harness.step();
    let field = urdf_field(&harness);
    field.focus();
    field.type_text(&path.display().to_string());
    harness.step();
    // Enter, held for a few frames as a person holds it: it loads the robot, and does not
    // also start a recording once the field lets go of the keyboard.
    harness.key_down(egui::Key::Enter);
    step_frames(&mut harness, 5);
    harness.key_up(egui::Key::Enter);
    wait_until(&mut harness, 10.0, "the session to drive my_arm", |app| {
        app.view().robot == "my_arm"
    });
    step_frames(&mut harness, 5);
    assert!(
        matches!(harness.state().view().state, SessionState::Practice),
        "Enter in the field started nothing: {:?}",
        harness.state().view().state
    );
    assert_eq!(harness.state().view().task, TaskKind::Lift);
    assert!(
        harness.state().notices().all(|n| !n.error),
        "no error loading a good URDF"
    );
}

/// A gamepad called "Test Pad" with its deadman held and the left stick at `stick`.
fn push_gamepad(hub: &tandem_input::hub::InputHub, stick: f32) {
    let mut pad = tandem_input::teleop::DeviceState::connected();
    pad.axes.insert("left_stick_y".into(), stick);
    pad.buttons.insert("left_bumper".into(), true);
    hub.publish(
        "gamepad:0",
        tandem_input::hub::DeviceKind::Gamepad,
        "Test Pad",
        pad,
    );
}

#[test]
fn a_gamepad_appears_in_the_device_panel_drives_and_unplugging_it_holds_the_robot() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    harness.step();
    let hub = harness.state().hub().clone();
    push_gamepad(&hub, 0.8);
    wait_until(&mut harness, 10.0, "the gamepad to drive", |app| {
        app.view().last.driver.device == "gamepad:0" && app.view().last.driver.command.is_moving()
    });
    harness.get_by_label("Test Pad (driving)");
    harness.get_by_label("left_stick_y");

    hub.disconnect("gamepad:0");
    wait_until(&mut harness, 10.0, "the robot to be held", |app| {
        app.view().held() == Some("device disconnected")
    });
    assert!(!harness.state().view().last.driver.command.is_moving());
    harness.get_by_label("Held still: device disconnected");
    harness.get_by_label("Episode paused until the device is back");
    harness.get_by_label("disconnected");
    // Paused: the session does not step while the device is gone.
    let paused_at = harness.state().view().step;
    std::thread::sleep(Duration::from_millis(300));
    harness.step();
    assert_eq!(harness.state().view().step, paused_at, "the episode waits");

    // Plugged back in and moved: the episode resumes.
    push_gamepad(&hub, 0.8);
    wait_until(&mut harness, 10.0, "the episode to resume", |app| {
        app.view().step > paused_at + 2
    });
}

#[test]
fn h_shows_the_key_map_of_every_device_from_the_mappings() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    harness.step();
    assert!(harness.query_by_label("open / close the gripper").is_none());
    harness.key_press(egui::Key::H);
    // A window is laid out on its first frame and shown from the next.
    harness.step();
    harness.step();
    // Every button action with its key, gamepad button and SpaceMouse button.
    assert_eq!(
        harness
            .query_all_by_label("open / close the gripper")
            .count(),
        3
    );
    harness.get_by_label("W / S");
    assert_eq!(
        harness.query_all_by_label("start / stop recording").count(),
        2,
        "Enter and the pad's Start"
    );
    assert_eq!(
        harness
            .query_all_by_label("next protocol phase (VBT: fail, recover, succeed)")
            .count(),
        3
    );
    harness.get_by_label("P");
    harness.get_by_label("gamepad west");
    harness.get_by_label("SpaceMouse button2");
    harness.get_by_label("T");
    harness.get_by_label("gamepad right_bumper");
}

#[test]
fn a_monitor_loaded_from_the_bar_charts_live_asks_for_help_and_is_unloaded_for_another_robot() {
    let dir = tempfile::tempdir().expect("tempdir");
    common::wary_monitor(&dir.path().join("dataset"));
    let mut harness = harness(GuiArgs {
        protocol: ProtocolKind::RobotGated,
        no_cameras: true,
        ..args(dir.path())
    });
    harness.step();
    pick_from_dialog(&mut harness, "Load monitor…", "🗋 wary.monitor.json");
    wait_until(&mut harness, 10.0, "the monitor's first samples", |app| {
        app.view().monitor.as_deref() == Some("wary") && !app.view().monitor_samples.is_empty()
    });
    harness.get_by_label("Monitor: wary");
    // The chart says where its threshold is and that nobody calibrated it.
    harness.get_by_label("dashed: α = 0.00 · the rule was given, not calibrated");

    // Nobody touches the devices: the policy drives until the alarm, then waits for help.
    wait_until(
        &mut harness,
        20.0,
        "the robot to hold still and ask for help",
        |app| app.view().protocol.help_requested && app.view().protocol.driver == Driver::Nobody,
    );
    harness.step();
    harness.get_by_label("HELP REQUESTED");
    harness.get_by_label_contains("ALARM: the rule fires");
    let view = harness.state().view();
    assert!(view.monitor_samples.iter().any(|s| s.alarm));
    assert!(view.protocol.policy_steps > 0, "the policy drove first");

    // The takeover key answers: the human drives and the banner goes.
    harness.key_press(egui::Key::T);
    wait_until(&mut harness, 10.0, "the human to take over", |app| {
        app.view().protocol.driver == Driver::Human && !app.view().protocol.help_requested
    });
    harness.step();
    assert!(harness.query_by_label("HELP REQUESTED").is_none());

    // The door's mobile manipulator has another state: the lift monitor is unloaded, said.
    harness.get_by_value("lift").click();
    harness.step();
    harness.step();
    harness.get_by_label("door").click();
    wait_until(&mut harness, 10.0, "the door scene", |app| {
        app.view().task == TaskKind::Door && app.view().monitor.is_none()
    });
    let error = first_error(&harness);
    assert!(
        error.contains("wary.monitor.json") && error.contains("unloaded"),
        "{error}"
    );
    assert!(harness.query_by_label("Unload wary").is_none());
}

#[test]
fn a_monitor_that_stops_midway_is_an_error_toast_and_the_robot_drives_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let monitor = tests::overflowing_onnx_monitor(dir.path());
    let mut harness = harness(GuiArgs {
        protocol: ProtocolKind::RobotGated,
        monitor: Some(monitor),
        no_cameras: true,
        ..args(dir.path())
    });
    wait_until(&mut harness, 20.0, "the monitor to stop", |app| {
        app.notices().any(|n| n.error && n.text.contains("stopped"))
    });
    let error = first_error(&harness);
    assert!(
        error.contains("the monitor overflow stopped at step") && error.contains("inf"),
        "{error}"
    );
    harness.step();
    harness.get_by_label_contains("the monitor overflow stopped at step");
    // Nobody is asked for help by a monitor that says nothing: the policy drives on.
    let step = harness.state().view().step;
    wait_until(&mut harness, 10.0, "more steps", |app| {
        app.view().step > step + 5
    });
    assert!(!harness.state().view().protocol.help_requested);
}

#[test]
fn the_chart_draws_the_calibrated_threshold_and_says_how_it_was_chosen() {
    let dir = tempfile::tempdir().expect("tempdir");
    let monitor = common::calibrated_monitor(&dir.path().join("dataset"));
    let mut harness = harness(GuiArgs {
        monitor: Some(monitor),
        no_cameras: true,
        ..args(dir.path())
    });
    wait_until(&mut harness, 10.0, "the monitor's first samples", |app| {
        !app.view().monitor_samples.is_empty()
    });
    harness.step();
    let file = running_monitor(&harness);
    let calibration = file.calibration.expect("a calibration record").summary();
    assert!(
        calibration
            .starts_with("calibrated for ≤ 10 % false alarms on 2 failed + 2 successful stretches"),
        "{calibration}"
    );
    let (name, at) = file.rule.chart_threshold(file.kind);
    harness.get_by_label(&format!("dashed: {name} = {at:.2} · {calibration}"));
}

#[test]
fn evaluate_shows_the_loaded_monitor_over_a_picked_folder_as_a_heatmap_and_figures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let monitor = common::wary_monitor(&dir.path().join("dataset"));
    let held_out = dir.path().join("dataset").join("held-out");
    tests::record(&held_out, TaskKind::Lift, ProtocolKind::Demo, 1);
    let mut harness = harness(GuiArgs {
        monitor: Some(monitor),
        no_cameras: true,
        ..args(dir.path())
    });
    harness.step();
    // The dialog opens on the dataset folder; a demo of another seed is below it.
    pick_from_dialog(&mut harness, "Evaluate…", "🗀 held-out");
    let start = Instant::now();
    while harness.query_by_label_contains("over 1 episodes").is_none() {
        assert!(start.elapsed().as_secs() < 30, "no evaluation shown");
        harness.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    // The monitor alarms on everything: the one successful demo is a false alarm.
    harness.get_by_label_contains("false alarms 1.00");
    harness.get_by_label_contains("F1 over alpha (rows) × k (columns)");
    assert!(
        harness
            .query_by_label_contains("at the chosen cell")
            .is_none()
    );
    harness
        .get_all_by_role_and_label(Role::Button, "0.00")
        .next()
        .expect("a grid cell")
        .click();
    harness.step();
    harness.step();
    harness.get_by_label_contains("at the chosen cell");

    // A folder typed into the dialog's name field and Enter is the one evaluated (egui_file
    // itself would evaluate the folder it shows).
    let elsewhere = dir.path().join("elsewhere");
    for seed in [7, 8] {
        tests::record(&elsewhere, TaskKind::Lift, ProtocolKind::Demo, seed);
    }
    harness.get_by_label("Evaluate…").click();
    harness.step();
    harness.step();
    let name_field = harness
        .get_all_by_role(Role::TextInput)
        .last()
        .expect("the dialog's name field");
    name_field.focus();
    name_field.type_text(&elsewhere.display().to_string());
    harness.step();
    harness.key_press(egui::Key::Enter);
    let start = Instant::now();
    while harness.query_by_label_contains("over 2 episodes").is_none() {
        assert!(
            start.elapsed().as_secs() < 30,
            "the typed folder was not evaluated"
        );
        harness.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    harness.get_by_label_contains(&format!("dataset {}", elsewhere.display()));
}

/// An episode's id: its file's name without `.mcap`.
fn id_of(path: &std::path::Path) -> String {
    path.file_stem()
        .and_then(|s| s.to_str())
        .expect("a file name")
        .to_string()
}

/// The window on `dir`'s dataset without cameras, its episode browser open and listed.
fn browser_harness(dir: &std::path::Path) -> Harness<'static, TandemApp> {
    let mut harness = harness(GuiArgs {
        no_cameras: true,
        ..args(dir)
    });
    harness.step();
    harness.get_by_label("Episodes… (B)").click();
    wait_until(&mut harness, 10.0, "the listing", |_| true);
    step_frames(&mut harness, 5);
    harness
}

/// The labels of the rows shown whose text contains `part`, top to bottom.
fn labels_containing(harness: &Harness<'static, TandemApp>, part: &'static str) -> Vec<String> {
    harness
        .get_all_by_label_contains(part)
        .filter_map(|n| n.accesskit_node().label())
        .collect()
}

#[test]
fn the_episode_browser_sorts_filters_relabels_and_discards_with_undo() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("dataset");
    // A clean demo and a failing policy rollout (labelling: a failure, uncorrected).
    let demo = tests::record(&data, TaskKind::Lift, ProtocolKind::Demo, 3);
    let failing = tests::record(&data, TaskKind::Lift, ProtocolKind::DaggerLabel, 4);
    let mut harness = browser_harness(dir.path());
    harness.get_by_label_contains("2 of 2 episodes shown · success 50 %");
    let demo_id = id_of(&demo.file.path);
    let failing_id = id_of(&failing.file.path);
    // Sorted by steps, most first, then again the other way: the two swap.
    harness.get_by_label("steps").click();
    step_frames(&mut harness, 2);
    let descending = labels_containing(&harness, "lift-0000");
    harness.get_by_label("steps ⏷").click();
    step_frames(&mut harness, 2);
    harness.get_by_label("steps ⏶");
    let ascending = labels_containing(&harness, "lift-0000");
    assert_eq!(ascending.len(), 2, "{ascending:?}");
    assert_eq!(ascending, descending.into_iter().rev().collect::<Vec<_>>());
    // Filtered by outcome: only the failure.
    harness.get_by_value("any outcome").click();
    step_frames(&mut harness, 2);
    harness
        .get_all_by_label("failure")
        .find(|n| n.accesskit_node().role() != Role::Label)
        .expect("the menu's item")
        .click();
    step_frames(&mut harness, 2);
    harness.get_by_label_contains("1 of 2 episodes shown · success 0 %");
    assert_eq!(
        labels_containing(&harness, "lift-0000"),
        vec![failing_id.clone()]
    );
    harness.get_by_label("Clear").click();
    step_frames(&mut harness, 2);

    // Relabel the failure a success: a new revision in the file.
    harness.get_by_label(&failing_id).click();
    step_frames(&mut harness, 2);
    harness
        .get_by_role_and_label(Role::RadioButton, "success")
        .click();
    harness.get_by_label("Relabel").click();
    step_frames(&mut harness, 5);
    let file = tandem_episode::EpisodeFile::open(&failing.file.path).expect("still readable");
    assert!(file.outcome.success, "{:?}", file.outcome);
    // The editor brought the termination along: the label does not contradict itself.
    assert_eq!(file.outcome.termination.name(), "success");
    assert_eq!(file.outcome.revision, 2);
    assert_eq!(file.revisions.len(), 1, "the first label is kept");
    // The browser shows the earlier label.
    step_frames(&mut harness, 5);
    harness.get_by_label("Earlier labels (1)").click();
    step_frames(&mut harness, 2);
    harness.get_by_label_contains("revision 1: failure");
    // Its determinism check from the browser: the replay matches, and the column says so.
    harness.get_by_label("Verify replay").click();
    let start = Instant::now();
    while harness.query_by_label_contains("replay matches").is_none() {
        assert!(start.elapsed().as_secs() < 30, "no replay verdict");
        step_frames(&mut harness, 1);
    }
    step_frames(&mut harness, 5);
    harness.get_by_label("✔");

    // Discard the demo to the trash; undo brings back the same bytes.
    let bytes = std::fs::read(&demo.file.path).expect("read");
    harness.get_by_label(&demo_id).click();
    step_frames(&mut harness, 2);
    harness.get_by_label("Discard to trash").click();
    step_frames(&mut harness, 5);
    assert!(!demo.file.path.exists());
    assert_eq!(tandem_episode::trash::trashed(&data).len(), 1);
    harness.get_by_label_contains("1 of 1 episodes shown");
    harness.get_by_label("Undo discard").click();
    step_frames(&mut harness, 5);
    assert_eq!(std::fs::read(&demo.file.path).expect("restored"), bytes);
    assert!(tandem_episode::trash::trashed(&data).is_empty());

    // Discarded again, it is listed in the trash view and restored from there.
    harness.get_by_label(&demo_id).click();
    step_frames(&mut harness, 2);
    harness.get_by_label("Discard to trash").click();
    step_frames(&mut harness, 5);
    harness.get_by_label("Trash (1)").click();
    step_frames(&mut harness, 2);
    harness.get_by_label_contains("demo · success · arm7");
    harness.get_by_label("Restore").click();
    step_frames(&mut harness, 5);
    assert_eq!(std::fs::read(&demo.file.path).expect("restored"), bytes);
    harness.get_by_label("the trash is empty");
}

#[test]
fn export_lerobot_writes_the_episodes_the_filters_show_beside_the_dataset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("dataset");
    let demo = tests::record(&data, TaskKind::Lift, ProtocolKind::Demo, 3);
    tests::record(&data, TaskKind::Lift, ProtocolKind::DaggerLabel, 4);
    let mut harness = browser_harness(dir.path());
    harness.get_by_label("Export LeRobot… (2 episodes)");
    // Only the successes: the filter chooses what is exported.
    harness.get_by_value("any outcome").click();
    step_frames(&mut harness, 2);
    harness
        .get_all_by_label("success")
        .find(|n| n.accesskit_node().role() != Role::Label)
        .expect("the menu's item")
        .click();
    step_frames(&mut harness, 2);
    harness.get_by_label("Export LeRobot… (1 episodes)").click();
    let start = Instant::now();
    while harness
        .query_by_label_contains("as LeRobot v3.0 to")
        .is_none()
    {
        harness.step();
        assert!(
            start.elapsed().as_secs_f64() < 30.0,
            "no message of the export: {:?}",
            labels_containing(&harness, "export")
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = dir.path().join("dataset-lerobot");
    harness.get_by_label_contains(&format!(
        "exported 1 episodes ({} frames",
        demo.file.outcome.num_steps
    ));
    let info: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("meta/info.json")).expect("the dataset's info.json"),
    )
    .expect("JSON");
    assert_eq!(info["total_episodes"], 1);
    assert_eq!(info["total_frames"], demo.file.outcome.num_steps);
    // A second export goes to a new folder, never into the first.
    harness.get_by_label("Export LeRobot… (1 episodes)").click();
    wait_until(&mut harness, 30.0, "the second export", |_| {
        dir.path().join("dataset-lerobot-2/meta/info.json").exists()
    });
}

#[test]
fn r_rewinds_the_world_two_seconds_in_practice() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = expert_harness(dir.path());
    wait_until(&mut harness, 30.0, "three seconds of driving", |app| {
        app.view().step >= 60
    });
    let before = harness.state().view().step;
    harness.key_press(egui::Key::R);
    wait_until(&mut harness, 10.0, "the rewind", |app| {
        app.notices().any(|n| n.text.contains("rewound 2.0 s"))
    });
    let after = harness.state().view().step;
    assert!(
        after + 30 <= before + 5,
        "from step {before} back about 40 steps, at {after}"
    );
}

#[test]
fn an_episode_replayed_from_the_browser_scrubs_to_its_recorded_poses_and_drives_nothing() {
    use foxglove::messages::FrameTransforms;
    use tandem_sim::description::Shape;
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("dataset");
    let recorded = tests::record(&data, TaskKind::Lift, ProtocolKind::Vbt, 1);
    let id = id_of(&recorded.file.path);
    let mut harness = browser_harness(dir.path());
    harness.get_by_label(&id).click();
    step_frames(&mut harness, 2);
    harness.get_by_label("▶ Replay").click();
    wait_until(&mut harness, 20.0, "the episode read for replay", |app| {
        app.replay().is_some()
    });
    let replay = harness.state().replay().expect("the replay is open");
    assert_eq!(replay.index(), 0);
    // The bar counts the recorded steps as the details panel and the file do: from 0.
    harness.step();
    let last = recorded.file.outcome.num_steps - 1;
    harness.get_by_label_contains(&format!("step 0 / {last} ·"));
    // The cube drawn where the file's /tf has it, at the playhead.
    let file = EpisodeFile::open(&recorded.file.path).expect("opens");
    let tf = file
        .protobuf_messages::<FrameTransforms>(topic::TF)
        .expect("tf");
    let recorded_cube = |index: usize| {
        let t = tf[index]
            .1
            .transforms
            .iter()
            .find(|t| t.child_frame_id == "cube")
            .and_then(|t| t.translation)
            .expect("a cube frame");
        tandem_sim::Vector::new(t.x as f32, t.y as f32, t.z as f32)
    };
    let drawn_cube = |app: &TandemApp| {
        let replay = app.replay().expect("open");
        replay
            .visuals()
            .iter()
            .find(|v| matches!(v.shape, Shape::Box { half_extents } if half_extents == tandem_sim::Vector::splat(0.025)))
            .map(|v| v.pose.translation)
            .expect("the cube")
    };
    // Right steps a frame; End goes to the last step, where VBT has lifted the cube.
    let tool_before = harness.state().view().tcp.translation;
    for _ in 0..10 {
        harness.key_press(egui::Key::ArrowRight);
        harness.step();
    }
    assert_eq!(harness.state().replay().map(|r| r.index()), Some(10));
    // W, which moves the tool forward when driving, drives nothing while replaying.
    harness.key_down(egui::Key::W);
    step_frames(&mut harness, 30);
    harness.key_up(egui::Key::W);
    harness.key_press(egui::Key::End);
    step_frames(&mut harness, 2);
    let last = recorded.summary.steps as usize - 1;
    assert_eq!(harness.state().replay().map(|r| r.index()), Some(last));
    let drawn = drawn_cube(harness.state());
    assert!((drawn - recorded_cube(last)).length() < 1e-5, "{drawn:?}");
    assert!(drawn.z > 0.05, "lifted at the end: {drawn:?}");
    // Home and N: to the first event (VBT's deliberate failure comes after the start).
    harness.key_press(egui::Key::Home);
    harness.key_press(egui::Key::N);
    step_frames(&mut harness, 2);
    let at = harness.state().replay().map(|r| r.index()).expect("open");
    let first_marker = harness.state().replay().expect("open").playback().markers[0].index;
    assert_eq!(at, first_marker);
    assert!((drawn_cube(harness.state()) - recorded_cube(at)).length() < 1e-5);
    let tool_after = harness.state().view().tcp.translation;
    assert!(
        (tool_after - tool_before).length() < 0.005,
        "the live robot moved while replaying: {tool_before:?} → {tool_after:?}"
    );
    // The timeline's plots are there, and Esc goes back to the live session and to the
    // browser the replay was opened from.
    harness.get_by_label("Actions");
    assert!(
        harness.query_by_label("▶ Replay").is_none(),
        "the browser gave way"
    );
    harness.key_press(egui::Key::Escape);
    step_frames(&mut harness, 2);
    assert!(harness.state().replay().is_none());
    harness.get_by_label("▶ Replay");
    assert!(
        harness
            .state()
            .notices()
            .all(|n| !n.text.contains("replaying")),
        "no notice about a replay that is closed"
    );
}

#[test]
fn a_file_that_cannot_be_replayed_is_an_error_naming_it_and_the_live_session_stays() {
    let dir = tempfile::tempdir().expect("tempdir");
    let broken = dir.path().join("truncated.mcap");
    std::fs::write(&broken, b"\x89MCAP0\r\n").expect("write");
    let mut harness = harness(GuiArgs {
        replay: Some(broken),
        no_cameras: true,
        ..args(dir.path())
    });
    wait_until(&mut harness, 20.0, "the read to end", |app| {
        !app.replay_opening()
    });
    step_frames(&mut harness, 2);
    assert!(harness.state().replay().is_none());
    let error = first_error(&harness);
    assert!(error.contains("truncated.mcap"), "{error}");
}

#[test]
fn r_while_recording_goes_on_as_a_branch_and_trashes_the_take_before_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("dataset");
    let mut harness = harness(GuiArgs {
        operator: OperatorChoice::Expert,
        record: true,
        keep_all: true,
        episodes: None,
        no_cameras: true,
        ..args(dir.path())
    });
    wait_until(
        &mut harness,
        30.0,
        "three seconds recorded",
        |app| matches!(app.view().state, SessionState::Recording { steps, .. } if steps >= 60),
    );
    let pressed = Instant::now();
    harness.key_press(egui::Key::R);
    wait_until(&mut harness, 10.0, "the rewind", |app| {
        app.notices().any(|n| n.text.contains("is in the trash"))
    });
    // The REC timer is the take's own time, rewound with it: behind the wall clock.
    let (time, steps) = match harness.state().view().state {
        SessionState::Recording { steps, .. } => (harness.state().view().time, steps),
        ref other => panic!("not recording: {other:?}"),
    };
    harness.get_by_label(&format!("REC  {time:.1} s · {steps} steps"));
    let since_start = 3.0 + pressed.elapsed().as_secs_f64();
    assert!(
        time < since_start - 1.5,
        "{time} s recorded after {since_start} s"
    );
    // Recording goes on, and the take the expert finishes is kept: the branch.
    wait_until(&mut harness, 60.0, "the branch kept", |app| {
        !app.view().saved.is_empty()
    });
    let saved = harness.state().view().saved[0].path.clone();
    let branch = EpisodeFile::open(&saved).expect("the branch opens");
    let trashed = tandem_episode::trash::trashed(&data);
    assert_eq!(trashed.len(), 1, "{trashed:?}");
    let parent = EpisodeFile::open(&trashed[0]).expect("the parent opens");
    let origin = branch.info.branch.clone().expect("a branch");
    assert_eq!(origin.of, parent.info.episode_id);
    assert!(origin.step > 0 && origin.step < parent.outcome.num_steps);
    assert_eq!(parent.outcome.failure_reason, "rewound");
    let (own, theirs) = (
        branch.steps().expect("steps"),
        parent.steps().expect("steps"),
    );
    let at = origin.step as usize;
    assert_eq!(own[..at], theirs[..at]);
    // `tandem episode show` says where it branched off.
    let shown = common::tandem()
        .args(["episode", "show"])
        .arg(&saved)
        .output()
        .expect("run tandem episode show");
    let shown = String::from_utf8_lossy(&shown.stdout);
    let line = format!("branch     of {} at step {}", origin.of, origin.step);
    assert!(shown.contains(&line), "{shown}");
}

#[test]
fn a_policy_file_loaded_from_the_bar_drives_hg_dagger_and_the_hud_shows_its_round_trip() {
    let dir = tempfile::tempdir().expect("tempdir");
    let width = tests::lift_policy_width();
    let bias = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.06, 0.0, 0.0];
    tests::write_onnx_policy(dir.path(), "affine", &vec![0.0; width * 9], &bias);
    let mut harness = harness(GuiArgs {
        protocol: ProtocolKind::HgDagger,
        no_cameras: true,
        ..args(dir.path())
    });
    harness.step();
    // The dialog opens on the folder of the typed path.
    let field = harness
        .get_all_by_role(Role::TextInput)
        .nth(1)
        .expect("the policy field");
    field.focus();
    field.type_text(&dir.path().join("x.policy.json").display().to_string());
    harness.step();
    pick_from_dialog(&mut harness, "Load policy…", "🗋 affine.policy.json");
    wait_until(&mut harness, 20.0, "the loaded policy to drive", |app| {
        let report = app
            .view()
            .last
            .policy
            .as_ref()
            .and_then(|p| p.policy.as_ref());
        report.is_some_and(|r| r.chunk.is_some() && r.source.contains("affine.policy.json"))
    });
    harness.step();
    harness.get_by_label("Round trip");
    harness.get_by_label_contains("affine.policy.json");
    assert_eq!(
        harness.state().view().protocol.driver,
        Driver::Policy,
        "the policy drives HG-DAgger"
    );
    // Back to the scripted expert: the policy's section goes.
    harness.get_by_label("Scripted policy").click();
    wait_until(&mut harness, 20.0, "the scripted policy", |app| {
        app.view()
            .spec
            .as_ref()
            .is_some_and(|s| !s.policy.is_learned())
            && app
                .view()
                .last
                .policy
                .as_ref()
                .is_some_and(|p| p.policy.is_none())
    });
    harness.step();
    assert!(harness.query_by_label("Round trip").is_none());
}

#[test]
fn fit_policy_fits_on_the_dataset_off_the_ui_thread_deploys_it_and_opens_the_next_round() {
    let dir = tempfile::tempdir().expect("tempdir");
    let dataset = dir.path().join("dataset");
    for seed in 0..2 {
        tests::record(&dataset, TaskKind::Lift, ProtocolKind::Demo, seed);
    }
    let mut harness = harness(GuiArgs {
        no_cameras: true,
        ..args(dir.path())
    });
    harness.step();
    assert_eq!(harness.state().view().round, 0);
    harness.get_by_label("Fit policy").click();
    // The fit runs on its own thread: the bar shows its progress, the session goes on.
    harness.step();
    harness.step();
    harness.get_by_label_contains("fitting:");
    let fitted = dataset.join("policy-round-0.policy.json");
    wait_until(
        &mut harness,
        60.0,
        "the fitted policy to drive round 1",
        |app| {
            let view = app.view();
            let drives = view
                .last
                .policy
                .as_ref()
                .and_then(|p| p.policy.as_ref())
                .is_some_and(|r| r.source.contains("policy-round-0.policy.json"));
            view.round == 1 && drives && view.protocol.driver == Driver::Policy
        },
    );
    assert!(
        fitted.is_file(),
        "the policy is written beside the episodes"
    );
    let spec = harness.state().view().spec.clone().expect("a spec");
    assert_eq!(spec.protocol, ProtocolKind::HgDagger, "demos → HG-DAgger");
    assert!(
        harness
            .state()
            .notices()
            .any(|n| !n.error && n.text.contains("fitted") && n.text.contains("round 1")),
        "the fit is said"
    );
    harness.step();
    // The HUD shows the round; the episodes recorded now are of round 1.
    harness.get_by_label("Round");
    harness.get_by_label("Fit policy");
    click_record_and_wait(&mut harness, 5);
    stop_and_keep(&mut harness);
    let saved = harness.state().view().saved[0].clone();
    let file = EpisodeFile::open(&saved.path).expect("the episode opens");
    assert_eq!(file.info.round, 1);
    assert_eq!(file.info.protocol, "hg_dagger");
}

/// What the window says of the monitor it runs.
fn running_monitor(harness: &Harness<'static, TandemApp>) -> MonitorInfo {
    let view = harness.state().view();
    view.monitor_file.clone().expect("the monitor's file")
}

/// "Fit monitor" → `kind` on a dataset of `protocols`' episodes (two seeds each): waits until
/// the fitted monitor runs, and returns its file's path and the harness.
fn fit_monitor_from_the_bar(
    protocols: &[ProtocolKind],
    kind: &str,
) -> (
    tempfile::TempDir,
    std::path::PathBuf,
    Harness<'static, TandemApp>,
) {
    let dir = tempfile::tempdir().expect("tempdir");
    let dataset = dir.path().join("dataset");
    for seed in 0..2 {
        for &protocol in protocols {
            tests::record(&dataset, TaskKind::Lift, protocol, seed);
        }
    }
    let mut harness = harness(GuiArgs {
        no_cameras: true,
        ..args(dir.path())
    });
    harness.step();
    assert!(harness.state().view().monitor.is_none());
    harness.get_by_label("Fit monitor").click();
    // The menu is laid out on its first frame and shown from the next.
    harness.step();
    harness.step();
    harness.get_by_label(kind).click();
    // The fit runs on its own thread: the bar shows its progress, the session goes on.
    harness.step();
    harness.step();
    harness.get_by_label_contains("monitor:");
    let fitted = dataset.join(format!("monitor-{kind}-round-0.monitor.json"));
    wait_until(&mut harness, 90.0, "the fitted monitor to run", |app| {
        let view = app.view();
        view.monitor_file.as_ref().is_some_and(|m| m.path == fitted)
            && !view.monitor_samples.is_empty()
    });
    harness.step();
    (dir, fitted, harness)
}

#[test]
fn fit_monitor_fits_a_calibrated_monitor_on_the_dataset_off_the_ui_thread_and_previews_it() {
    let (_dir, fitted, harness) =
        fit_monitor_from_the_bar(&[ProtocolKind::Demo, ProtocolKind::DaggerLabel], "value");
    assert!(
        fitted.is_file(),
        "the monitor is written beside the episodes"
    );
    let file = running_monitor(&harness);
    let calibration = file.calibration.expect("a calibration record");
    assert!(calibration.warning().is_none(), "{}", calibration.summary());
    assert!(
        harness.state().notices().any(|n| !n.error
            && n.text.contains("fitted")
            && n.text.contains(&calibration.summary())),
        "the fit and its calibration are said"
    );
    // The chart draws the calibrated threshold; the bar offers the fit again.
    let (name, at) = file.rule.chart_threshold(file.kind);
    harness.get_by_label(&format!(
        "dashed: {name} = {at:.2} · {}",
        calibration.summary()
    ));
    harness.get_by_label("Fit monitor");
}

#[test]
fn fit_monitor_on_successes_alone_warns_and_keeps_the_seeds_thresholds() {
    let (_dir, _fitted, harness) = fit_monitor_from_the_bar(&[ProtocolKind::Demo], "value");
    let file = running_monitor(&harness);
    let warning = file
        .calibration
        .as_ref()
        .and_then(|c| c.warning())
        .expect("an uncalibrated rule warns");
    assert!(
        harness
            .state()
            .notices()
            .any(|n| n.error && n.text == warning),
        "the window says the rule is not calibrated"
    );
}

/// The window at `size` (logical points) on `dir`'s dataset, the expert driving.
fn sized_harness(dir: &std::path::Path, size: egui::Vec2) -> Harness<'static, TandemApp> {
    let args = GuiArgs {
        operator: OperatorChoice::Expert,
        no_cameras: true,
        ..args(dir)
    };
    Harness::builder()
        .with_size(size)
        .wgpu()
        .build_eframe(move |cc| TandemApp::new(cc, args).expect("the app starts"))
}

#[test]
fn the_layout_fits_1280x720_and_1920x1080_buttons_stay_put_and_notices_overlay() {
    for size in [egui::vec2(1280.0, 720.0), egui::vec2(1920.0, 1080.0)] {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut harness = sized_harness(dir.path(), size);
        step_frames(&mut harness, 3);
        let screen = egui::Rect::from_min_size(egui::Pos2::ZERO, size);
        // The bar: two rows at most, every button on screen.
        let buttons = [
            "Record",
            "Keys (H)",
            "Episodes… (B)",
            "Open URDF…",
            "Reset",
            "Load monitor…",
            "Load policy…",
            "Fit policy",
        ];
        let before: Vec<egui::Rect> = buttons
            .iter()
            .map(|b| harness.get_by_label(b).rect())
            .collect();
        for (name, rect) in buttons.iter().zip(&before) {
            assert!(
                screen.contains_rect(*rect) && rect.max.y < 80.0,
                "{size:?}: {name} at {rect:?}"
            );
        }
        let seed_before = harness.state().view().seed;
        // Record becomes Stop recording; nothing after it moves.
        harness.get_by_label("Record").click();
        wait_until(&mut harness, 20.0, "recording", |app| {
            app.view().has_episode_open()
        });
        step_frames(&mut harness, 2);
        assert_eq!(
            harness.get_by_label("Stop recording").rect(),
            before[0],
            "{size:?}"
        );
        for (name, rect) in buttons.iter().zip(&before).skip(1) {
            assert_eq!(harness.get_by_label(name).rect(), *rect, "{size:?}: {name}");
        }
        // A kept episode's notices are toasts over the viewport: right of the HUD, above
        // the window's bottom edge, and the HUD's figures keep their place.
        let timing = harness.get_by_label("Timing").rect();
        harness.get_by_label("Stop recording").click();
        step_frames(&mut harness, 3);
        harness.key_press(egui::Key::Y);
        wait_until(&mut harness, 20.0, "the episode kept", |app| {
            app.view().seed != seed_before
        });
        step_frames(&mut harness, 3);
        let saved = harness.get_by_label_contains("saved ").rect();
        let hud = harness.get_by_label("Recording").rect();
        assert!(
            saved.min.x > hud.max.x && screen.contains_rect(saved),
            "{size:?}: the notice at {saved:?}"
        );
        assert_eq!(harness.get_by_label("Timing").rect(), timing, "{size:?}");
        // The key map fits the window: taller than 720 points, it scrolls.
        harness.key_press(egui::Key::H);
        step_frames(&mut harness, 3);
        let first = harness.get_by_label("W / S").rect();
        assert!(
            screen.contains_rect(first) && first.min.y > 40.0,
            "{size:?}: the key map at {first:?}, under the bar"
        );
        let last = harness.get_by_label("wheel");
        last.scroll_to_me();
        step_frames(&mut harness, 3);
        let last = harness.get_by_label("wheel").rect();
        assert!(
            screen.contains_rect(last),
            "{size:?}: the key map's last rows at {last:?}"
        );
    }
}

#[test]
fn position_control_chosen_in_the_device_panel_holds_the_tool_at_the_sticks_offset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut harness = harness(args(dir.path()));
    harness.step();
    let hub = harness.state().hub().clone();
    // The pad at rest in the hand (deadman held), then chosen to drive by position.
    let publish = |stick: f32| push_gamepad(&hub, stick);
    publish(0.0);
    step_frames(&mut harness, 3);
    // The device panel is below the HUD: scrolled to, as a person would.
    harness.get_by_label("position").scroll_to_me();
    step_frames(&mut harness, 3);
    harness.get_by_label("position").click();
    step_frames(&mut harness, 2);
    let (entries, _, _) = hub.snapshot();
    assert_eq!(
        entries.iter().find(|e| e.id == "gamepad:0").map(|e| e.mode),
        Some(tandem_input::mapping::ControlMode::Position)
    );
    let start = harness.state().view().tcp.translation;
    // Full stick: the tool goes the reach (15 cm) forward and stays there.
    publish(1.0);
    let reach = hub.mappings().gamepad.reach.linear;
    wait_until(
        &mut harness,
        20.0,
        "the tool at the stick's offset",
        |app| ((app.view().tcp.translation - start).length() - reach).abs() < 0.01,
    );
    let there = harness.state().view().tcp.translation;
    step_frames(&mut harness, 25);
    let later = harness.state().view().tcp.translation;
    assert!(
        (later - there).length() < 0.01,
        "held at the offset: {there:?} → {later:?}"
    );
    // Stick released: back to where it started.
    publish(0.0);
    wait_until(&mut harness, 20.0, "the tool back at its anchor", |app| {
        (app.view().tcp.translation - start).length() < 0.01
    });
}
