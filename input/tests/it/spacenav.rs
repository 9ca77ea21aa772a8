//! The spacenavd client against a local fake daemon speaking protocol v0 and v1: version
//! negotiation (also with an event sent before the answer), motion in the daemon's default
//! axis convention read back as the device's own axes, button events, a device-removed event
//! and a disconnect that both stop the robot at once.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]
#![cfg(unix)]

use std::io::{Read, Write};
use std::os::unix::net::UnixListener;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use tandem_input::mapping::Mapping;
use tandem_input::spacenav::{
    PROTOCOL_VERSION, REQ_CHANGE_PROTO, REQ_TAG, SpacenavClient, SpacenavEvent,
};
use tandem_input::teleop::Teleop;

fn packet(words: [i32; 8]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_ne_bytes()).collect()
}

/// What the test tells the fake daemon to do next.
enum Daemon {
    /// Send a motion event a NaN sensitivity garbled (every axis `i32::MIN`).
    Garbage,
    /// Send a v1 "device removed" event.
    RemoveDevice,
    /// Close the connection.
    Close,
}

/// A motion event: x 350, y -175, rz 35 in the daemon's axes (its default configuration's
/// y-up frame): the device's x +1, z +0.5 and ry -0.1 of full scale.
const MOTION: [i32; 8] = [0, 350, -175, 0, 0, 0, 35, 16];

/// A fake daemon: negotiates like a v0 or v1 spacenavd (if `early`, it sends a motion event
/// before its answer, as one does when the puck moves while the client connects), sends
/// a motion and a button press, then does what it is told. Returns what the client sent.
fn fake_daemon(
    listener: UnixListener,
    version: i32,
    early: bool,
    commands: mpsc::Receiver<Daemon>,
) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().expect("accept");
        let mut received = vec![0u8; 4];
        stream
            .read_exact(&mut received)
            .expect("the protocol request");
        if version == 1 {
            if early {
                stream.write_all(&packet(MOTION)).expect("early event");
            }
            let answer = REQ_TAG | REQ_CHANGE_PROTO | 1;
            stream.write_all(&answer.to_ne_bytes()).expect("answer");
        } else {
            // A v0 daemon says nothing, and took the request as a NaN sensitivity: motion
            // meanwhile comes out as garbage. The client then restores the sensitivity.
            if early {
                let garbage = [0, i32::MIN, i32::MIN, i32::MIN, 0, 0, 0, 16];
                stream.write_all(&packet(garbage)).expect("early event");
            }
            let mut sensitivity = [0u8; 4];
            stream
                .read_exact(&mut sensitivity)
                .expect("the sensitivity");
            received.extend_from_slice(&sensitivity);
        }
        // Sent in pieces, as a socket may deliver them.
        let mut events = packet(MOTION);
        events.extend(packet([1, 0, 0, 0, 0, 0, 0, 0]));
        let (first, rest) = events.split_at(13);
        stream.write_all(first).expect("write");
        std::thread::sleep(Duration::from_millis(20));
        stream.write_all(rest).expect("write");
        while let Ok(command) = commands.recv() {
            match command {
                Daemon::Garbage => stream
                    .write_all(&packet([0, i32::MIN, i32::MIN, i32::MIN, 0, 0, 0, 16]))
                    .expect("garbage"),
                Daemon::RemoveDevice => stream
                    .write_all(&packet([3, 1, 0, 0, 0, 0, 0, 0]))
                    .expect("device event"),
                Daemon::Close => break,
            }
        }
        received
    })
}

/// Polls until `done` holds of the client (or 5 s pass); the events read.
fn poll_until(
    client: &mut SpacenavClient,
    done: impl Fn(&SpacenavClient, &[SpacenavEvent]) -> bool,
) -> Vec<SpacenavEvent> {
    let mut events = Vec::new();
    let started = Instant::now();
    while !done(client, &events) && started.elapsed() < Duration::from_secs(5) {
        events.extend(client.poll());
        std::thread::sleep(Duration::from_millis(2));
    }
    events
}

fn spacemouse_mapping() -> Mapping {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices/spacemouse.toml");
    Mapping::load(&path).expect("mapping")
}

fn run(version: i32, early: bool) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("tempdir");
    let socket = dir.path().join("spnav.sock");
    let listener = UnixListener::bind(&socket).expect("bind");
    let (daemon_tx, commands) = mpsc::channel();
    let daemon = fake_daemon(listener, version, early, commands);
    let mut client = SpacenavClient::connect(&socket).expect("connect");
    assert_eq!(client.version(), version);
    // A v1 daemon's early event is kept; a v0 daemon's is garbage and dropped.
    let expected_len = if early && version == 1 { 3 } else { 2 };
    let events = poll_until(&mut client, |_, events| events.len() >= expected_len);
    let motion = SpacenavEvent::Motion {
        axes: [350, -175, 0, 0, 0, 35],
        period_ms: 16,
    };
    let mut expected = vec![motion; expected_len - 1];
    expected.push(SpacenavEvent::Button {
        index: 0,
        pressed: true,
    });
    assert_eq!(events, expected);
    let state = client.state();
    assert!(state.connected);
    let axes = |name: &str| state.axes[name];
    assert_eq!(
        [
            axes("tx"),
            axes("ty"),
            axes("tz"),
            axes("rx"),
            axes("ry"),
            axes("rz")
        ],
        [1.0, 0.0, 0.5, 0.0, -0.1, 0.0],
        "the device's own axes, as over HID"
    );
    assert!(state.buttons["button0"]);
    let mut teleop = Teleop::new(spacemouse_mapping());
    assert!(teleop.update(&state).command.is_moving());

    // A garbled motion event changes nothing.
    daemon_tx.send(Daemon::Garbage).expect("garbage");
    poll_until(&mut client, |_, events| !events.is_empty());
    assert_eq!(client.state().axes, state.axes, "garbage ignored");

    if version == 1 {
        // The puck is unplugged from the daemon: the robot holds still at once.
        daemon_tx.send(Daemon::RemoveDevice).expect("remove");
        poll_until(&mut client, |_, events| {
            events.contains(&SpacenavEvent::Device)
        });
        let state = client.state();
        assert!(state.connected);
        assert!(state.axes.values().all(|&v| v == 0.0), "{state:?}");
        assert!(!teleop.update(&state).command.is_moving());
    }

    // The daemon goes away mid-motion: the next poll holds the robot still.
    daemon_tx.send(Daemon::Close).expect("close");
    let received = daemon.join().expect("daemon");
    poll_until(&mut client, |client, _| !client.state().connected);
    let gone = teleop.update(&client.state());
    assert!(!gone.command.is_moving());
    assert_eq!(gone.held, Some("device disconnected"));
    received
}

#[test]
fn a_v1_daemon_negotiates_version_1_and_its_events_drive_the_mapping() {
    let received = run(1, false);
    let request = REQ_TAG | REQ_CHANGE_PROTO | PROTOCOL_VERSION;
    assert_eq!(received, request.to_ne_bytes().to_vec());
}

#[test]
fn a_v0_daemon_is_detected_and_its_sensitivity_restored() {
    let received = run(0, false);
    assert_eq!(
        &received[4..],
        &1.0f32.to_ne_bytes(),
        "sensitivity set back to 1.0"
    );
}

#[test]
fn an_event_sent_before_the_answer_is_kept_and_the_version_still_agreed() {
    run(1, true);
}

#[test]
fn a_v0_daemons_garbage_before_its_sensitivity_is_restored_is_dropped() {
    run(0, true);
}
