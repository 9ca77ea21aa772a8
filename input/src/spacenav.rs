//! A client of spacenavd, the Linux SpaceMouse daemon, over its Unix socket.
//!
//! Protocol (both versions): every server event is eight native-endian `i32`s: a type (0
//! motion, 1 press, 2 release; v1 adds device, configuration and raw events), then for motion
//! the six axes (x, y, z, rx, ry, rz) and the period in ms, for buttons the button number. On
//! connecting, the client asks for protocol v1 by sending the single word
//! `REQ_TAG | REQ_CHANGE_PROTO | 1`; a v1 server answers with a word whose low byte is the
//! agreed version, a v0 server does not answer and takes the word as a sensitivity, which
//! the client then sets back to 1.0 (v0's one request: a bare `f32`). Events the daemon sent
//! before its answer are kept.
//!
//! Axes: spacenavd's default configuration hands the device's axes on in a y-up frame (y and
//! z swapped; y, z, ry and rz negated: `def_axmap` and `def_axinv` in its `cfgfile.c`). The
//! client turns them back into the device's own axes, as the HID reader reads them, so one
//! SpaceMouse mapping serves both. A custom axis map in `spnavrc` changes what arrives.

use std::collections::BTreeSet;
use std::io::{self, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::spacemouse::{AXES, FULL_SCALE};
use crate::teleop::DeviceState;

/// Tag of every v1 request and response word.
pub const REQ_TAG: i32 = 0x7faa_0000;
/// The protocol-change request.
pub const REQ_CHANGE_PROTO: i32 = 0x5500;
/// The newest protocol this client speaks.
pub const PROTOCOL_VERSION: i32 = 1;
/// Where spacenavd listens unless `SPNAV_SOCKET` says otherwise.
pub const DEFAULT_SOCKET: &str = "/var/run/spnav.sock";
/// How long a v0 server is given to (not) answer the protocol request.
pub const NEGOTIATION_TIMEOUT: Duration = Duration::from_millis(300);

const PACKET: usize = 32;

/// For each device axis (x, y, z, rx, ry, rz as HID reports them), the daemon's axis it
/// arrives as under spacenavd's default configuration, and its sign there.
const DEVICE_AXES_FROM_DAEMON: [(usize, i32); 6] =
    [(0, 1), (2, -1), (1, -1), (3, 1), (5, -1), (4, -1)];

/// The v1 event that a device was added or removed.
const DEVICE_EVENT: i32 = 3;

/// One event from the daemon.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpacenavEvent {
    /// Axes x, y, z, rx, ry, rz and the time since the previous motion event (ms).
    Motion {
        /// Axes x, y, z, rx, ry, rz as the daemon sent them.
        axes: [i32; 6],
        /// Time since the previous motion event (ms).
        period_ms: i32,
    },
    /// A button was pressed or released.
    Button {
        /// The button's number.
        index: i32,
        /// `true` for a press, `false` for a release.
        pressed: bool,
    },
    /// A device was added or removed (v1); the axes read zero until it moves again.
    Device,
    /// A v1 event this client does not use (configuration, raw axis or button).
    Other(i32),
}

/// Parses one 32-byte packet; a request response (tagged word) gives `None`.
pub fn parse_packet(packet: &[u8; PACKET]) -> Option<SpacenavEvent> {
    let word = |i: usize| {
        let b = &packet[4 * i..4 * i + 4];
        i32::from_ne_bytes([b[0], b[1], b[2], b[3]])
    };
    match word(0) {
        0 => Some(SpacenavEvent::Motion {
            axes: [word(1), word(2), word(3), word(4), word(5), word(6)],
            period_ms: word(7),
        }),
        kind @ (1 | 2) => Some(SpacenavEvent::Button {
            index: word(1),
            pressed: kind == 1,
        }),
        DEVICE_EVENT => Some(SpacenavEvent::Device),
        kind if kind & REQ_TAG == REQ_TAG => None,
        kind => Some(SpacenavEvent::Other(kind)),
    }
}

/// The socket path: `$SPNAV_SOCKET`, else the daemon's default.
pub fn socket_path() -> PathBuf {
    std::env::var_os("SPNAV_SOCKET")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SOCKET))
}

/// A connection to spacenavd and the device state it reports.
pub struct SpacenavClient {
    stream: UnixStream,
    version: i32,
    pending: Vec<u8>,
    axes: [i32; 6],
    buttons: BTreeSet<i32>,
    connected: bool,
}

impl SpacenavClient {
    /// Connects and negotiates the protocol version.
    pub fn connect(path: &Path) -> io::Result<Self> {
        let mut stream = UnixStream::connect(path)?;
        let request = REQ_TAG | REQ_CHANGE_PROTO | PROTOCOL_VERSION;
        stream.write_all(&request.to_ne_bytes())?;
        let (version, pending) = negotiate(&mut stream)?;
        if version == 0 {
            // A v0 daemon read our word as a sensitivity: set it back to 1.0.
            stream.write_all(&1.0f32.to_ne_bytes())?;
        }
        stream.set_read_timeout(None)?;
        stream.set_nonblocking(true)?;
        Ok(Self {
            stream,
            version,
            pending,
            axes: [0; 6],
            buttons: BTreeSet::new(),
            connected: true,
        })
    }

    /// The protocol version agreed with the daemon (0 or 1).
    pub fn version(&self) -> i32 {
        self.version
    }

    /// Reads every complete event that has arrived, without blocking; a closed connection
    /// marks the device disconnected (the state then holds the robot still).
    pub fn poll(&mut self) -> Vec<SpacenavEvent> {
        let mut buffer = [0u8; 4096];
        while self.connected {
            match self.stream.read(&mut buffer) {
                Ok(0) => self.disconnect(),
                Ok(n) => self.pending.extend_from_slice(&buffer[..n]),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(_) => self.disconnect(),
            }
        }
        let complete = self.pending.len() / PACKET * PACKET;
        let events: Vec<SpacenavEvent> = self.pending[..complete]
            .chunks_exact(PACKET)
            .filter_map(|chunk| chunk.try_into().ok().and_then(parse_packet))
            .collect();
        self.pending.drain(..complete);
        for event in &events {
            match *event {
                SpacenavEvent::Motion { axes, .. } if axes.iter().all(|v| plausible(*v)) => {
                    self.axes = axes;
                }
                SpacenavEvent::Motion { .. } => {
                    tracing::debug!("spacenavd: motion out of any device's range ignored");
                }
                SpacenavEvent::Button {
                    index,
                    pressed: true,
                } => {
                    self.buttons.insert(index);
                }
                SpacenavEvent::Button {
                    index,
                    pressed: false,
                } => {
                    self.buttons.remove(&index);
                }
                SpacenavEvent::Device => self.release(),
                SpacenavEvent::Other(_) => {}
            }
        }
        events
    }

    fn disconnect(&mut self) {
        self.connected = false;
        self.release();
    }

    /// Axes at rest and no button held.
    fn release(&mut self) {
        self.axes = [0; 6];
        self.buttons.clear();
    }

    /// The state the input layer maps (the same axis and button names as the HID reader).
    pub fn state(&self) -> DeviceState {
        let mut state = DeviceState {
            connected: self.connected,
            ..DeviceState::default()
        };
        for (name, &(from, sign)) in AXES.iter().zip(&DEVICE_AXES_FROM_DAEMON) {
            let value = (sign as f32) * (self.axes[from] as f32) / FULL_SCALE;
            state.axes.insert(name.to_string(), value.clamp(-1.0, 1.0));
        }
        for &b in &self.buttons {
            state.buttons.insert(format!("button{b}"), true);
        }
        state
    }
}

/// Whether a motion value is a reading: a daemon scaling by a NaN sensitivity (a v0 daemon
/// that took the protocol request for one) gives `i32::MIN`.
fn plausible(value: i32) -> bool {
    value != i32::MIN
}

/// The button packets among whole packets (motion scaled by a NaN sensitivity is garbage,
/// a press is not).
fn button_packets(packets: &[u8]) -> Vec<u8> {
    packets
        .chunks_exact(PACKET)
        .filter(|p| {
            let kind = i32::from_ne_bytes([p[0], p[1], p[2], p[3]]);
            matches!(kind, 1 | 2)
        })
        .flatten()
        .copied()
        .collect()
}

/// Waits up to [`NEGOTIATION_TIMEOUT`] for the answer to the protocol request: the agreed
/// version and the bytes of any events that came before or with it. No answer is a v0 daemon,
/// which took the request as a sensitivity (a NaN) until it is set back: its motion of that
/// time is garbage and dropped (its button events, and a packet's unfinished tail, are kept).
fn negotiate(stream: &mut UnixStream) -> io::Result<(i32, Vec<u8>)> {
    let deadline = std::time::Instant::now() + NEGOTIATION_TIMEOUT;
    let mut events = Vec::new();
    let mut unread = Vec::new();
    let mut buffer = [0u8; 4096];
    loop {
        if unread.len() >= 4 {
            let head = i32::from_ne_bytes([unread[0], unread[1], unread[2], unread[3]]);
            if (head & !0xff) == (REQ_TAG | REQ_CHANGE_PROTO) {
                events.extend_from_slice(&unread[4..]);
                return Ok((head & 0xff, events));
            }
            if unread.len() >= PACKET {
                // An event sent before the answer (the puck moved while connecting).
                events.extend(unread.drain(..PACKET));
                continue;
            }
        }
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Ok((0, [button_packets(&events), unread].concat()));
        }
        stream.set_read_timeout(Some(left))?;
        match stream.read(&mut buffer) {
            Ok(0) => {
                return Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "spacenavd closed the connection while the protocol was agreed",
                ));
            }
            Ok(n) => unread.extend_from_slice(&buffer[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                return Ok((0, [button_packets(&events), unread].concat()));
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}
