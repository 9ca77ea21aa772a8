//! A client of openpi's WebSocket policy protocol (`docs/policy-format.md`): connect, read
//! the server's metadata (its first frame), then one binary msgpack observation out and one
//! binary msgpack reply in per request. A text frame is the server's error (openpi sends
//! the traceback, then closes with 1011). Every wait is bounded: the connection, the
//! handshake and each reply have a timeout, so a server that stops answering is noticed,
//! never waited on for ever.

use std::io::ErrorKind;
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use rmpv::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::{HandshakeError, Message, WebSocket};

use crate::PolicyError;
use crate::wire;

/// A connection to a policy server.
pub struct PolicyClient {
    socket: WebSocket<TcpStream>,
    url: String,
    /// What the server said of itself on connecting.
    pub metadata: Value,
}

impl PolicyClient {
    /// Connects to `url` (`ws://host:port[/path]`) within `timeout` and reads the server's
    /// metadata.
    pub fn connect(url: &str, timeout: Duration) -> Result<Self, PolicyError> {
        let failed = |problem: String| PolicyError::Connect {
            url: url.to_string(),
            problem,
        };
        let request = url
            .into_client_request()
            .map_err(|e| failed(format!("not a WebSocket URL: {e}")))?;
        let uri = request.uri();
        if uri.scheme_str() != Some("ws") {
            return Err(failed(
                "only ws:// is supported (run the policy server on this machine or tunnel to it)"
                    .into(),
            ));
        }
        let host = uri
            .host()
            .ok_or_else(|| failed("the URL names no host".into()))?;
        let port = uri.port_u16().unwrap_or(80);
        let address = (host, port)
            .to_socket_addrs()
            .map_err(|e| failed(format!("cannot resolve {host}: {e}")))?
            .next()
            .ok_or_else(|| failed(format!("{host} resolves to no address")))?;
        let stream = TcpStream::connect_timeout(&address, timeout)
            .map_err(|e| failed(format!("cannot connect: {e}")))?;
        let setup = |e: std::io::Error| failed(format!("cannot set up the connection: {e}"));
        stream.set_nodelay(true).map_err(setup)?;
        stream.set_read_timeout(Some(timeout)).map_err(setup)?;
        stream.set_write_timeout(Some(timeout)).map_err(setup)?;
        let (socket, _) = match tungstenite::client(request, stream) {
            Ok(done) => done,
            Err(HandshakeError::Interrupted(_)) => {
                return Err(failed(format!(
                    "the WebSocket handshake took longer than {timeout:?}"
                )));
            }
            Err(HandshakeError::Failure(e)) => {
                return Err(failed(format!("the WebSocket handshake failed: {e}")));
            }
        };
        let mut client = Self {
            socket,
            url: url.to_string(),
            metadata: Value::Nil,
        };
        let first = client.receive(Instant::now() + timeout)?;
        client.metadata =
            wire::unpack(&first).map_err(|e| failed(format!("its metadata is {e}")))?;
        Ok(client)
    }

    /// The server's URL.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Sends one observation (msgpack bytes) and waits at most `timeout` for the reply.
    pub fn infer(&mut self, observation: &[u8], timeout: Duration) -> Result<Value, PolicyError> {
        self.socket
            .send(Message::binary(observation.to_vec()))
            .map_err(|e| self.lost(format!("sending the observation failed: {e}")))?;
        let reply = self.receive(Instant::now() + timeout)?;
        wire::unpack(&reply).map_err(|e| PolicyError::Malformed(format!("the reply is {e}")))
    }

    /// Answers the server's keep-alive pings while no request is made (openpi's servers
    /// close a connection whose pings go unanswered for 20 s).
    pub fn keep_alive(&mut self) -> Result<(), PolicyError> {
        self.set_timeout(Duration::from_millis(1))?;
        let outcome = match self.socket.read() {
            Ok(Message::Close(frame)) => Err(self.lost(format!("the server closed: {frame:?}"))),
            Ok(Message::Text(text)) => Err(PolicyError::Server(text.to_string())),
            Ok(_) => Ok(()),
            Err(tungstenite::Error::Io(e)) if timed_out(&e) => Ok(()),
            Err(e) => Err(self.lost(e.to_string())),
        };
        let _ = self.socket.flush();
        outcome
    }

    /// The next binary frame before `deadline` (pings are answered on the way).
    fn receive(&mut self, deadline: Instant) -> Result<Vec<u8>, PolicyError> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(PolicyError::Timeout(format!(
                    "{} did not answer in time",
                    self.url
                )));
            }
            self.set_timeout(left)?;
            match self.socket.read() {
                Ok(Message::Binary(bytes)) => return Ok(bytes.to_vec()),
                Ok(Message::Text(text)) => return Err(PolicyError::Server(text.to_string())),
                Ok(Message::Close(frame)) => {
                    return Err(self.lost(format!(
                        "the server closed the connection{}",
                        frame
                            .map(|f| format!(" ({} {})", u16::from(f.code), f.reason))
                            .unwrap_or_default()
                    )));
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if timed_out(&e) => {}
                Err(e) => return Err(self.lost(e.to_string())),
            }
        }
    }

    fn set_timeout(&mut self, timeout: Duration) -> Result<(), PolicyError> {
        let timeout = timeout.max(Duration::from_millis(1));
        self.socket
            .get_mut()
            .set_read_timeout(Some(timeout))
            .map_err(|e| self.lost(e.to_string()))
    }

    fn lost(&self, why: String) -> PolicyError {
        PolicyError::Lost(format!("{}: {why}", self.url))
    }
}

impl Drop for PolicyClient {
    /// Closes the connection politely (a server sees a close, not a broken connection).
    fn drop(&mut self) {
        let _ = self.socket.close(None);
        let _ = self.socket.flush();
    }
}

/// Whether an I/O error is a read timeout (EAGAIN on Unix, `TimedOut` on Windows).
fn timed_out(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}
