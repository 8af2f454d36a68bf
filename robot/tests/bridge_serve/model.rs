//! The fuzz test's oracle: what the server must do with a client's byte stream, worked out
//! from the protocol's rules independently of the server, and the exchange that shows what it
//! did.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Instant;

use zm_robot::bridge::MAX_MOTION_S;
use zm_robot::bridge::protocol::{ClientMessage, ServerMessage, WireGripperCommand};
use zm_robot::robot::GripperCommand;
use zm_test_support::fuzz::Verdict;

use super::harness::{Call, READ_TIMEOUT, TOKEN};

/// What the server must do with a byte stream from a client: the requests that reach the robot
/// as motions, and the id of every reply, in order.
#[derive(Debug, Default)]
pub struct Expected {
    motions: Vec<Call>,
    reply_ids: Vec<Option<u64>>,
    authenticated: bool,
    /// The stream ended between requests, with no error.
    clean: bool,
}

/// The protocol's rules, written again from the protocol's documentation.
pub fn expected(stream: &[u8]) -> Expected {
    let mut e = Expected::default();
    let mut last = None;
    for line in stream.split_inclusive(|&b| b == b'\n') {
        let Ok(message) = serde_json::from_slice::<ClientMessage>(line) else {
            e.reply_ids.push(None);
            return e;
        };
        if !e.authenticated {
            e.reply_ids.push(None);
            match message {
                ClientMessage::Hello { protocol: 1, token } if token == TOKEN => {
                    e.authenticated = true;
                    continue;
                }
                _ => return e,
            }
        }
        let id = message.id();
        e.reply_ids.push(id);
        if let Some(id) = id {
            if last.is_some_and(|last| id <= last) {
                return e;
            }
            last = Some(id);
        }
        // A motion of over a minute (or of negative length) is refused before the robot sees it.
        let duration_ok = |d: f64| (0.0..=MAX_MOTION_S).contains(&d);
        match message {
            ClientMessage::MoveJoints { q, duration_s, .. } if duration_ok(duration_s) => {
                e.motions.push(Call::MoveJoints(q, duration_s));
            }
            ClientMessage::MoveTcp {
                tcp, duration_s, ..
            } if duration_ok(duration_s) => {
                if let Some(pose) = tcp.to_pose() {
                    e.motions.push(Call::MoveTcp(pose, duration_s));
                }
            }
            ClientMessage::Gripper { command, .. } => {
                e.motions.push(Call::Gripper(match command {
                    WireGripperCommand::Open => GripperCommand::Open,
                    WireGripperCommand::Close => GripperCommand::Close,
                }));
            }
            _ => {}
        }
    }
    e.clean = true;
    e
}

impl Expected {
    /// Whether the server's `replies` and the robot's `calls` for one stream follow the rules:
    /// every reply in order, the robot moved by exactly the requests that passed every check,
    /// untouched without a handshake, stopped at the end of a session.
    pub fn judge(&self, replies: &[ServerMessage], calls: &[Call]) -> Verdict {
        let ids: Vec<Option<u64>> = replies.iter().map(ServerMessage::id).collect();
        if ids != self.reply_ids {
            return Verdict::Breach(format!("reply ids {ids:?}, expected {:?}", self.reply_ids));
        }
        let motions: Vec<&Call> = calls.iter().filter(|c| c.moves()).collect();
        if !motions.iter().copied().eq(&self.motions) {
            return Verdict::Breach(format!(
                "robot moved {motions:?}, expected {:?}",
                self.motions
            ));
        }
        if !self.authenticated && !calls.is_empty() {
            return Verdict::Breach(format!("unauthenticated, yet the robot got {calls:?}"));
        }
        if self.authenticated && !matches!(calls.last(), Some(Call::Stop(_))) {
            return Verdict::Breach(format!("the session ended without a stop: {calls:?}"));
        }
        if self.clean {
            Verdict::Accepted
        } else {
            Verdict::Refused
        }
    }
}

/// Sends `stream` on a fresh connection, half-closes it, and reads every reply until the
/// server closes. Once the close is seen the server has stopped the robot for this session.
pub fn exchange(address: SocketAddr, stream: &[u8]) -> Result<Vec<ServerMessage>, String> {
    let socket = TcpStream::connect(address).map_err(|e| format!("connect: {e}"))?;
    socket.set_read_timeout(Some(READ_TIMEOUT)).unwrap();
    // The server may close early (that is the point); what it did not read is its business.
    let _ = (&socket).write_all(stream);
    let _ = socket.shutdown(std::net::Shutdown::Write);
    let mut text = Vec::new();
    let started = Instant::now();
    if let Err(e) = (&socket).read_to_end(&mut text)
        && started.elapsed() >= READ_TIMEOUT
    {
        return Err(format!("the server neither replied nor closed: {e}"));
    }
    text.split(|&b| b == b'\n')
        .filter(|l| !l.is_empty())
        .map(|l| {
            serde_json::from_slice(l)
                .map_err(|e| format!("malformed reply {}: {e}", String::from_utf8_lossy(l)))
        })
        .collect()
}
