//! A policy server in Rust, speaking openpi's WebSocket protocol as its Python server does:
//! the metadata frame on connect, one binary reply per binary observation, an error as a
//! text frame followed by a close with code 1011. It serves what a handler answers, so the
//! tests and `tandem bench policy` can stand in for a slow, broken or vanishing server
//! without Python. (The researcher's own server is `examples/python/policy_server.py`.)

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use rmpv::Value;
use tungstenite::protocol::CloseFrame;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

use crate::wire;

/// What the server does with one observation.
pub enum Answer {
    /// Sends this reply.
    Reply(Value),
    /// Sends this text (a traceback, as openpi does) and closes the connection with 1011.
    Error(String),
    /// Closes the connection without answering (a server that dies).
    Drop,
}

/// A server on a local port, serving every connection on a thread of its own until dropped.
pub struct PolicyServer {
    address: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PolicyServer {
    /// Starts serving on a free port of 127.0.0.1: `metadata` on every connect, then
    /// `handler`'s answer to each observation (its unpacked msgpack value).
    pub fn start(
        metadata: Value,
        handler: impl FnMut(&Value) -> Answer + Send + 'static,
    ) -> std::io::Result<Self> {
        Self::start_at("127.0.0.1:0", metadata, handler)
    }

    /// Starts serving on `address` (`HOST:PORT`), as [`PolicyServer::start`].
    pub fn start_at(
        address: &str,
        metadata: Value,
        handler: impl FnMut(&Value) -> Answer + Send + 'static,
    ) -> std::io::Result<Self> {
        let listener = TcpListener::bind(address)?;
        listener.set_nonblocking(true)?;
        let address = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let handler: Shared = Arc::new(Mutex::new(Box::new(handler)));
        let metadata = Arc::new(metadata);
        let thread = std::thread::Builder::new()
            .name("policy-server".into())
            .spawn(move || {
                let mut connections = Vec::new();
                while !stopped.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((stream, _)) => {
                            let (metadata, handler, stopped) =
                                (metadata.clone(), handler.clone(), stopped.clone());
                            let connection = std::thread::Builder::new()
                                .name("policy-connection".into())
                                .spawn(move || serve(stream, &metadata, &handler, &stopped));
                            if let Ok(connection) = connection {
                                connections.push(connection);
                            }
                        }
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(2));
                        }
                        Err(_) => break,
                    }
                }
                for connection in connections {
                    let _ = connection.join();
                }
            })?;
        Ok(Self {
            address,
            stop,
            thread: Some(thread),
        })
    }

    /// The URL a client connects to.
    pub fn url(&self) -> String {
        format!("ws://{}", self.address)
    }

    /// Serves until the process ends (`tandem policy serve`).
    pub fn wait(mut self) {
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Serves the policy file `policy` (its `infer` on each observation) with the metadata a
/// client needs: its layout, frame, replanning, objects, history, robot, task and state
/// width.
pub fn serve_file(
    address: &str,
    mut policy: crate::source::FilePolicy,
) -> std::io::Result<PolicyServer> {
    use crate::source::PolicySource;
    let manifest = policy.manifest().clone();
    let features = &manifest.features;
    let state_width = features.width() - features.objects_width();
    let mut metadata = vec![
        (
            Value::from("action_layout"),
            Value::from(manifest.actions.layout.name()),
        ),
        (
            Value::from("frame"),
            Value::from(<&str>::from(manifest.actions.frame)),
        ),
        (
            Value::from("replan_steps"),
            Value::from(manifest.actions.schedule.replan_steps),
        ),
        (
            Value::from("objects"),
            Value::Array(
                features
                    .objects
                    .iter()
                    .map(|o| Value::from(o.as_str()))
                    .collect(),
            ),
        ),
        (Value::from("history"), Value::from(manifest.history as u64)),
        (Value::from("robot"), Value::from(features.robot.as_str())),
        (Value::from("task"), Value::from(features.task.as_str())),
        (Value::from("state_width"), Value::from(state_width as u64)),
    ];
    if !features.yaw_symmetry.is_empty() {
        metadata.push((
            Value::from("yaw_symmetry"),
            Value::Array(
                features
                    .yaw_symmetry
                    .iter()
                    .map(|&n| Value::from(n))
                    .collect(),
            ),
        ));
    }
    let metadata = Value::Map(metadata);
    let width = manifest.actions.layout.width();
    PolicyServer::start_at(address, metadata, move |value| {
        let started = std::time::Instant::now();
        let answer = wire::observation_of(value)
            .map_err(|e| e.to_string())
            .and_then(|observation| policy.infer(&observation).map_err(|e| e.to_string()));
        match answer {
            Ok(rows) => {
                let values: Vec<f32> = rows.iter().flatten().copied().collect();
                let ms = started.elapsed().as_secs_f64() * 1e3;
                Answer::Reply(wire::reply_value(&values, rows.len(), width, ms))
            }
            Err(e) => Answer::Error(format!("Traceback: the policy could not answer\n{e}")),
        }
    })
}

impl Drop for PolicyServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The handler, shared by the connections (one answers at a time).
type Shared = Arc<Mutex<Box<dyn FnMut(&Value) -> Answer + Send>>>;

/// Serves one connection until it closes, the handler drops it, or the server stops.
fn serve(stream: TcpStream, metadata: &Value, handler: &Shared, stop: &AtomicBool) {
    if stream.set_nonblocking(false).is_err()
        || stream
            .set_read_timeout(Some(Duration::from_millis(50)))
            .is_err()
    {
        return;
    }
    let _ = stream.set_nodelay(true);
    let Ok(mut socket) = accept(stream) else {
        return;
    };
    if socket.send(Message::binary(wire::pack(metadata))).is_err() {
        return;
    }
    while !stop.load(Ordering::Relaxed) {
        let observation = match socket.read() {
            Ok(Message::Binary(bytes)) => bytes,
            Ok(Message::Close(_)) => return,
            Ok(_) => continue,
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
            {
                continue;
            }
            Err(_) => return,
        };
        let answer = match wire::unpack(&observation) {
            Ok(value) => {
                let mut handler = handler.lock().unwrap_or_else(|p| p.into_inner());
                handler(&value)
            }
            Err(e) => Answer::Error(format!("cannot read the observation: {e}")),
        };
        match answer {
            Answer::Reply(reply) => {
                if socket.send(Message::binary(wire::pack(&reply))).is_err() {
                    return;
                }
            }
            Answer::Error(text) => {
                let _ = socket.send(Message::text(text));
                let _ = socket.close(Some(CloseFrame {
                    code: CloseCode::Error,
                    reason: "Internal server error. Traceback included in previous frame.".into(),
                }));
                let _ = socket.flush();
                return;
            }
            Answer::Drop => return,
        }
    }
}

/// The WebSocket handshake of a new connection, its stream blocking with a read timeout.
fn accept(stream: TcpStream) -> Result<WebSocket<TcpStream>, ()> {
    let mut pending = tungstenite::accept(stream);
    // A read timeout during the handshake interrupts it; it goes on where it stopped.
    for _ in 0..100 {
        match pending {
            Ok(socket) => return Ok(socket),
            Err(tungstenite::HandshakeError::Interrupted(mid)) => pending = mid.handshake(),
            Err(tungstenite::HandshakeError::Failure(_)) => return Err(()),
        }
    }
    Err(())
}
