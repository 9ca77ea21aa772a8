//! The spacenavd client against a local fake daemon speaking protocol v0 and v1: version
//! negotiation, motion and button events, and a disconnect that stops the robot at once.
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

/// A fake daemon: negotiates like a v0 or v1 spacenavd, sends a motion and a button press,
/// and closes the connection when told to. Returns what the client sent.
fn fake_daemon(
    listener: UnixListener,
    version: i32,
    close: mpsc::Receiver<()>,
) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let (mut stream, _) = listener.accept().expect("accept");
        let mut received = vec![0u8; 4];
        stream
            .read_exact(&mut received)
            .expect("the protocol request");
        if version == 1 {
            let answer = REQ_TAG | REQ_CHANGE_PROTO | 1;
            stream.write_all(&answer.to_ne_bytes()).expect("answer");
        } else {
            // A v0 daemon says nothing; the client then restores the sensitivity.
            let mut sensitivity = [0u8; 4];
            stream
                .read_exact(&mut sensitivity)
                .expect("the sensitivity");
            received.extend_from_slice(&sensitivity);
        }
        // Sent in pieces, as a socket may deliver them.
        let mut events = packet([0, 350, -175, 0, 0, 0, 35, 16]);
        events.extend(packet([1, 0, 0, 0, 0, 0, 0, 0]));
        let (first, rest) = events.split_at(13);
        stream.write_all(first).expect("write");
        std::thread::sleep(Duration::from_millis(20));
        stream.write_all(rest).expect("write");
        let _ = close.recv();
        received
    })
}

fn spacemouse_mapping() -> Mapping {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/devices/spacemouse.toml");
    Mapping::load(&path).expect("mapping")
}

fn run(version: i32) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("tempdir");
    let socket = dir.path().join("spnav.sock");
    let listener = UnixListener::bind(&socket).expect("bind");
    let (close, closed) = mpsc::channel();
    let daemon = fake_daemon(listener, version, closed);
    let mut client = SpacenavClient::connect(&socket).expect("connect");
    assert_eq!(client.version(), version);
    let mut events = Vec::new();
    let started = Instant::now();
    while events.len() < 2 && started.elapsed() < Duration::from_secs(5) {
        events.extend(client.poll());
        std::thread::sleep(Duration::from_millis(2));
    }
    assert_eq!(
        events,
        vec![
            SpacenavEvent::Motion {
                axes: [350, -175, 0, 0, 0, 35],
                period_ms: 16
            },
            SpacenavEvent::Button {
                index: 0,
                pressed: true
            },
        ]
    );
    let state = client.state();
    assert!(state.connected);
    assert_eq!(
        (state.axes["tx"], state.axes["ty"], state.axes["rz"]),
        (1.0, -0.5, 0.1)
    );
    assert!(state.buttons["button0"]);
    let mut teleop = Teleop::new(spacemouse_mapping());
    assert!(teleop.update(&state).command.is_moving());

    // The daemon goes away mid-motion: the next poll holds the robot still.
    close.send(()).expect("close");
    let received = daemon.join().expect("daemon");
    let started = Instant::now();
    while client.state().connected && started.elapsed() < Duration::from_secs(5) {
        client.poll();
        std::thread::sleep(Duration::from_millis(2));
    }
    let gone = teleop.update(&client.state());
    assert!(!gone.command.is_moving());
    assert_eq!(gone.held, Some("device disconnected"));
    received
}

#[test]
fn a_v1_daemon_negotiates_version_1_and_its_events_drive_the_mapping() {
    let received = run(1);
    let request = REQ_TAG | REQ_CHANGE_PROTO | PROTOCOL_VERSION;
    assert_eq!(received, request.to_ne_bytes().to_vec());
}

#[test]
fn a_v0_daemon_is_detected_and_its_sensitivity_restored() {
    let received = run(0);
    assert_eq!(
        &received[4..],
        &1.0f32.to_ne_bytes(),
        "sensitivity set back to 1.0"
    );
}
