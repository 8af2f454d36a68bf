//! A reference bridge server: serves any [`Robot`] over one connection, following the rules of
//! [`super::protocol`]. Real drivers can wrap their arm in a `Robot` and use it as is, or mirror
//! it in their own language; the tests serve a [`SimRobot`](crate::sim::SimRobot) with it.
//! [`super::listener`] accepts connections and serves them one at a time with it.
//!
//! The server trusts nothing it reads: a line must be a complete, `\n`-terminated JSON request
//! of at most [`MAX_LINE`] bytes that arrives within the idle timeout, the first one must carry
//! the token, and request ids must increase. Anything else ends the connection, and the robot
//! only ever sees requests that passed all of these checks.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, TcpStream};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use image::codecs::jpeg::JpegEncoder;
use subtle::ConstantTimeEq;

use super::protocol::{
    ClientMessage, PROTOCOL_VERSION, ServerMessage, WireGripperCommand, WirePose,
};
use super::session::{SessionRobot, SharedRobot};
use crate::robot::{GripperCommand, Robot, RobotError, RobotState};

/// The longest request line accepted, newline included (requests are small; this bounds what a
/// client can make the server buffer).
pub const MAX_LINE: usize = 1 << 20;

/// The longest motion a request may ask for, seconds. The executor's steps take a fraction of a
/// second; a longer request is a client bug, and a huge one would overflow a robot's clock.
pub const MAX_MOTION_S: f64 = 60.0;

/// How long a connection that ends with an error reply is drained before it is dropped, so the
/// reply is not lost to a TCP reset over unread input. Capped by the idle timeout.
pub(super) const LINGER: Duration = Duration::from_secs(1);
/// The most bytes drained from such a connection.
const DRAIN_LIMIT: usize = 4 << 20;

/// Why a served connection ended. In every case but `Refused` the robot was stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServeEnd {
    /// The client closed the connection.
    Disconnected,
    /// The connection broke (an I/O error).
    Broken(String),
    /// The client broke the protocol after the handshake: a malformed, oversized or cut-off
    /// line, or a request id that did not increase.
    Violation(String),
    /// No complete request arrived within the idle timeout.
    TimedOut,
    /// The handshake failed (wrong token or protocol, or no valid hello in time); the robot
    /// was never commanded, not even stopped, so an unauthenticated client cannot touch it.
    Refused(String),
}

/// What a served connection needs to know.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServeConfig {
    /// The shared secret every client's hello must carry. An empty token refuses everyone.
    pub token: String,
    /// The arm's name announced in the welcome (`franka_panda`).
    pub arm: String,
    /// The arm's joint count announced in the welcome.
    pub dof: usize,
    /// The longest a client may take to send one complete request line.
    pub idle_timeout: Duration,
}

/// Serves `robot` to the client on `stream` until the connection ends, then stops the robot
/// (unless the client never shook hands). `idle_timeout` bounds the time a client may take to
/// send one complete request.
pub fn serve_connection(
    stream: TcpStream,
    robot: &mut dyn Robot,
    token: &str,
    arm: &str,
    dof: usize,
    idle_timeout: Duration,
) -> ServeEnd {
    let config = ServeConfig {
        token: token.to_string(),
        arm: arm.to_string(),
        dof,
        idle_timeout,
    };
    serve_session(&stream, &mut SharedRobot(robot), &config, || {})
}

/// [`serve_connection`] on a borrowed stream, driving the robot `robots` hands the session
/// once the client has authenticated. `release` runs once the robot is stopped and before the
/// client can see the end (the last reply, or the close), so a listener can take the next
/// client as soon as this one knows it is done.
pub(crate) fn serve_session(
    stream: &TcpStream,
    robots: &mut dyn SessionRobot,
    config: &ServeConfig,
    release: impl FnOnce(),
) -> ServeEnd {
    // A robot that panics (a driver bug) ends the session like a broken connection: the arm
    // is stopped, the client told, and a listener goes on to the next client.
    let (end, last_reply) = catch_unwind(AssertUnwindSafe(|| serve(stream, robots, config)))
        .unwrap_or_else(|payload| {
            let why = format!("the robot failed: {}", panic_message(payload.as_ref()));
            (ServeEnd::Broken(why.clone()), Some(error_line(why)))
        });
    if !matches!(end, ServeEnd::Refused(_)) {
        let reason = format!("bridge connection ended: {end:?}");
        let _ = catch_unwind(AssertUnwindSafe(|| robots.current().stop(&reason)));
    }
    release();
    if let Some(reply) = last_reply {
        let _ = send(stream, &reply);
        close_gracefully(stream, config.idle_timeout.min(LINGER));
    }
    end
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic".into())
}

/// An `error` line without a request id.
pub(super) fn error_line(message: String) -> ServerMessage {
    ServerMessage::Error { id: None, message }
}

pub(super) fn send(mut stream: &TcpStream, m: &ServerMessage) -> std::io::Result<()> {
    let mut line = serde_json::to_string(m).map_err(std::io::Error::other)?;
    line.push('\n');
    stream.write_all(line.as_bytes())
}

/// Sends the end of the stream, then reads (and drops) what the client still sends for a
/// moment, so closing does not reset the connection before the client has read the last reply.
pub(super) fn close_gracefully(mut stream: &TcpStream, linger: Duration) {
    let _ = stream.shutdown(Shutdown::Write);
    let deadline = Instant::now() + linger;
    let mut sink = [0u8; 8192];
    let mut drained = 0;
    while drained < DRAIN_LIMIT {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() || stream.set_read_timeout(Some(left)).is_err() {
            return;
        }
        match stream.read(&mut sink) {
            Ok(0) | Err(_) => return,
            Ok(n) => drained += n,
        }
    }
}

/// One attempt at reading a request line.
enum LineRead {
    /// A complete line, newline included, is in the buffer.
    Line,
    /// The client closed the connection between two lines.
    Closed,
    /// The client closed the connection in the middle of a line.
    CutOff,
    /// No newline within [`MAX_LINE`] bytes.
    Oversized,
    TimedOut,
    Failed(std::io::Error),
}

/// Reads one `\n`-terminated line of at most [`MAX_LINE`] bytes into `line`, which must arrive
/// whole within `timeout` (a per-read timeout alone would let a client trickle a byte at a time
/// and hold the arm's connection for ever).
fn read_line(
    reader: &mut BufReader<&TcpStream>,
    line: &mut Vec<u8>,
    timeout: Duration,
) -> LineRead {
    line.clear();
    // A timeout too long to add to the clock (`Duration::MAX`) is no deadline.
    let deadline = Instant::now().checked_add(timeout);
    loop {
        if reader.buffer().is_empty() {
            let left = deadline.map_or(timeout, |d| d.saturating_duration_since(Instant::now()));
            if left.is_zero() {
                return LineRead::TimedOut;
            }
            if let Err(e) = reader.get_ref().set_read_timeout(Some(left)) {
                return LineRead::Failed(e);
            }
        }
        let available = match reader.fill_buf() {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return LineRead::TimedOut;
            }
            Err(e) => return LineRead::Failed(e),
        };
        if available.is_empty() {
            return if line.is_empty() {
                LineRead::Closed
            } else {
                LineRead::CutOff
            };
        }
        let room = MAX_LINE - line.len();
        match available.iter().position(|&b| b == b'\n') {
            Some(i) if i < room => {
                line.extend_from_slice(&available[..=i]);
                reader.consume(i + 1);
                return LineRead::Line;
            }
            _ => {
                let take = available.len().min(room);
                line.extend_from_slice(&available[..take]);
                reader.consume(take);
                if line.len() >= MAX_LINE {
                    return LineRead::Oversized;
                }
            }
        }
    }
}

/// Whether `given` is the server's token. The bytes are compared in constant time, so the
/// time a refusal takes says nothing about how much of a guess was right; only a length
/// mismatch is decided early, and it is a refusal too. An empty server token matches nothing.
fn token_matches(given: &str, expected: &str) -> bool {
    let equal: bool = given.as_bytes().ct_eq(expected.as_bytes()).into();
    equal & !expected.is_empty()
}

/// How a served connection ended: why, and the reply that tells the client (sent by the caller
/// after the robot is stopped, so a client that reads it knows the arm is still).
type Ending = (ServeEnd, Option<ServerMessage>);

/// The next request line, parsed; or how the connection ends. Before the handshake every
/// failure is a refusal: the robot is not the client's to stop. The ending is boxed: it is
/// large, and most lines are requests.
fn next_message(
    reader: &mut BufReader<&TcpStream>,
    line: &mut Vec<u8>,
    config: &ServeConfig,
    handshake_done: bool,
) -> Result<ClientMessage, Box<Ending>> {
    let end = |why: String| {
        let reply = error_line(why.clone());
        if handshake_done {
            Box::new((ServeEnd::Violation(why), Some(reply)))
        } else {
            Box::new((
                ServeEnd::Refused(format!("handshake refused: {why}")),
                Some(reply),
            ))
        }
    };
    match read_line(reader, line, config.idle_timeout) {
        LineRead::Line => {}
        LineRead::Closed if handshake_done => return Err(Box::new((ServeEnd::Disconnected, None))),
        LineRead::Closed => {
            return Err(Box::new((
                ServeEnd::Refused("closed before the hello".into()),
                None,
            )));
        }
        LineRead::CutOff => return Err(end("request cut off by the end of the stream".into())),
        LineRead::Oversized => return Err(end("request over 1 MiB".into())),
        LineRead::TimedOut => {
            let why = format!(
                "idle timeout: no complete request within {:?}",
                config.idle_timeout
            );
            if handshake_done {
                return Err(Box::new((ServeEnd::TimedOut, Some(error_line(why)))));
            }
            return Err(end(why));
        }
        LineRead::Failed(e) if handshake_done => {
            return Err(Box::new((ServeEnd::Broken(e.to_string()), None)));
        }
        LineRead::Failed(e) => {
            return Err(Box::new((ServeEnd::Refused(e.to_string()), None)));
        }
    }
    serde_json::from_slice(line).map_err(|e| end(format!("malformed request: {e}")))
}

/// Serves until the connection ends; returns how it ended. The session's robot is taken from
/// `robots` only once the client has authenticated.
fn serve(stream: &TcpStream, robots: &mut dyn SessionRobot, config: &ServeConfig) -> Ending {
    let broken = |e: std::io::Error| (ServeEnd::Broken(e.to_string()), None);
    // A client that stops reading replies must not block the server for ever either.
    if let Err(e) = stream.set_write_timeout(Some(config.idle_timeout)) {
        return broken(e);
    }
    let mut reader = BufReader::new(stream);
    let mut line = Vec::new();
    let hello = match next_message(&mut reader, &mut line, config, false) {
        Ok(message) => message,
        Err(ending) => return *ending,
    };
    let authenticated = match &hello {
        ClientMessage::Hello { protocol, token } => {
            token_matches(token, &config.token) & (*protocol == PROTOCOL_VERSION)
        }
        _ => false,
    };
    if !authenticated {
        let why = "handshake refused: wrong token or protocol".to_string();
        return (ServeEnd::Refused(why.clone()), Some(error_line(why)));
    }
    // Taken before the welcome, so the client's first request finds the session's robot.
    let robot = robots.begin_session();
    let welcome = ServerMessage::Welcome {
        protocol: PROTOCOL_VERSION,
        arm: config.arm.clone(),
        dof: config.dof,
    };
    if let Err(e) = send(stream, &welcome) {
        return broken(e);
    }
    let mut last_id: Option<u64> = None;
    loop {
        let message = match next_message(&mut reader, &mut line, config, true) {
            Ok(message) => message,
            Err(ending) => return *ending,
        };
        if let Some(id) = message.id() {
            if let Some(last) = last_id
                && id <= last
            {
                let why = format!("request id {id} does not follow {last}: ids must increase");
                let reply = ServerMessage::Error {
                    id: Some(id),
                    message: why.clone(),
                };
                return (ServeEnd::Violation(why), Some(reply));
            }
            last_id = Some(id);
        }
        let answer = handle(robot, message);
        if let ServerMessage::Error { message, .. } = &answer {
            // Protocol rule 3: a failed request stops the arm (the connection stays usable),
            // before the client hears of the failure. The reason names the failure, so a
            // later refusal says what stopped the arm.
            let _ = robot.stop(&format!("a bridge request failed: {message}"));
        }
        if let Err(e) = send(stream, &answer) {
            return broken(e);
        }
    }
}

fn state_message(id: u64, s: RobotState) -> ServerMessage {
    ServerMessage::State {
        id,
        q: s.q,
        tcp: WirePose::from_pose(&s.t_b_tcp),
        gripper_width: s.gripper.width,
        gripper_closed: s.gripper.closed,
        time_ns: s.time_ns,
    }
}

/// A motion's duration must lie within `0..=MAX_MOTION_S` seconds.
fn check_duration(duration_s: f64) -> Result<(), RobotError> {
    if (0.0..=MAX_MOTION_S).contains(&duration_s) {
        Ok(())
    } else {
        Err(RobotError::Refused(format!(
            "duration_s {duration_s} is not within 0 to {MAX_MOTION_S} s"
        )))
    }
}

fn handle(robot: &mut dyn Robot, message: ClientMessage) -> ServerMessage {
    let error = |id: u64, e: RobotError| ServerMessage::Error {
        id: Some(id),
        message: e.to_string(),
    };
    match message {
        ClientMessage::Hello { .. } => error_line("already connected".into()),
        ClientMessage::GetState { id } => robot
            .state()
            .map_or_else(|e| error(id, e), |s| state_message(id, s)),
        ClientMessage::MoveJoints { id, q, duration_s } => check_duration(duration_s)
            .and_then(|()| robot.move_joints(&q, duration_s))
            .map_or_else(|e| error(id, e), |s| state_message(id, s)),
        ClientMessage::MoveTcp {
            id,
            tcp,
            duration_s,
        } => match tcp.to_pose() {
            Some(pose) => check_duration(duration_s)
                .and_then(|()| robot.move_tcp(&pose, duration_s))
                .map_or_else(|e| error(id, e), |s| state_message(id, s)),
            None => error(id, RobotError::Refused("invalid TCP pose".into())),
        },
        ClientMessage::Gripper { id, command } => {
            let command = match command {
                WireGripperCommand::Open => GripperCommand::Open,
                WireGripperCommand::Close => GripperCommand::Close,
            };
            robot.gripper(command).map_or_else(
                |e| error(id, e),
                |g| ServerMessage::Gripper {
                    id,
                    width: g.width,
                    closed: g.closed,
                },
            )
        }
        ClientMessage::Capture { id } => match robot.capture() {
            Ok(frame) => {
                let mut jpeg = Vec::new();
                if let Err(e) =
                    JpegEncoder::new_with_quality(&mut jpeg, 90).encode_image(&frame.rgb)
                {
                    return error(id, RobotError::Camera(e.to_string()));
                }
                let depth: Vec<u8> = frame
                    .depth
                    .data
                    .iter()
                    .flat_map(|z| z.to_le_bytes())
                    .collect();
                let k = frame.intrinsics;
                ServerMessage::Frame {
                    id,
                    rgb_jpeg: STANDARD.encode(jpeg),
                    depth: STANDARD.encode(depth),
                    width: frame.depth.width,
                    height: frame.depth.height,
                    intrinsics: k.into(),
                    time_ns: frame.time_ns,
                }
            }
            Err(e) => error(id, e),
        },
        ClientMessage::Stop { id, reason } => robot
            .stop(&reason)
            .map_or_else(|e| error(id, e), |_| ServerMessage::Ok { id }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_match_only_exactly() {
        assert!(token_matches("secret", "secret"));
        assert!(!token_matches("secreT", "secret"));
        assert!(!token_matches("secret-and-more", "secret"));
        assert!(!token_matches("secre", "secret"));
        assert!(
            !token_matches("", ""),
            "an empty server token refuses everyone"
        );
    }
}
