//! A reference bridge server: serves any [`Robot`] over one connection, following the rules of
//! [`super::protocol`]. Real drivers can wrap their arm in a `Robot` and use it as is, or mirror
//! it in their own language; the tests serve a [`SimRobot`](crate::sim::SimRobot) with it.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use image::codecs::jpeg::JpegEncoder;

use super::protocol::{
    ClientMessage, PROTOCOL_VERSION, ServerMessage, WireGripperCommand, WirePose,
};
use crate::robot::{GripperCommand, Robot, RobotError, RobotState};

const MAX_LINE: u64 = 1 << 20;

/// Why a served connection ended. In every case but `Refused` the robot was stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ServeEnd {
    /// The client closed the connection.
    Disconnected,
    /// The connection broke or went silent for longer than the idle timeout.
    Broken(String),
    /// The handshake failed (wrong token or protocol); the robot was never commanded.
    Refused(String),
}

/// Serves `robot` to the client on `stream` until the connection ends, then stops the robot.
/// `idle_timeout` bounds the silence between two requests.
pub fn serve_connection(
    stream: TcpStream,
    robot: &mut dyn Robot,
    token: &str,
    arm: &str,
    dof: usize,
    idle_timeout: Duration,
) -> ServeEnd {
    let end = serve(stream, robot, token, arm, dof, idle_timeout);
    if !matches!(end, ServeEnd::Refused(_)) {
        let _ = robot.stop(&format!("bridge connection ended: {end:?}"));
    }
    end
}

fn serve(
    stream: TcpStream,
    robot: &mut dyn Robot,
    token: &str,
    arm: &str,
    dof: usize,
    idle_timeout: Duration,
) -> ServeEnd {
    let broken = |e: std::io::Error| ServeEnd::Broken(e.to_string());
    if let Err(e) = stream.set_read_timeout(Some(idle_timeout)) {
        return broken(e);
    }
    let mut writer = match stream.try_clone() {
        Ok(w) => w,
        Err(e) => return broken(e),
    };
    let mut reader = BufReader::new(stream);
    let reply = |writer: &mut TcpStream, m: &ServerMessage| -> Result<(), ServeEnd> {
        let mut line = serde_json::to_string(m).map_err(|e| ServeEnd::Broken(e.to_string()))?;
        line.push('\n');
        writer.write_all(line.as_bytes()).map_err(broken)
    };
    let mut handshake_done = false;
    loop {
        let mut line = String::new();
        match Read::take(&mut reader, MAX_LINE).read_line(&mut line) {
            Ok(0) => return ServeEnd::Disconnected,
            Ok(_) => {}
            Err(e) => return broken(e),
        }
        let message: ClientMessage = match serde_json::from_str(&line) {
            Ok(m) => m,
            Err(e) => {
                let _ = reply(
                    &mut writer,
                    &ServerMessage::Error {
                        id: None,
                        message: format!("malformed request: {e}"),
                    },
                );
                return ServeEnd::Broken(format!("malformed request: {e}"));
            }
        };
        if !handshake_done {
            match message {
                ClientMessage::Hello { protocol, token: t }
                    if protocol == PROTOCOL_VERSION && t == token =>
                {
                    handshake_done = true;
                    let welcome = ServerMessage::Welcome {
                        protocol: PROTOCOL_VERSION,
                        arm: arm.to_string(),
                        dof,
                    };
                    if let Err(end) = reply(&mut writer, &welcome) {
                        return end;
                    }
                    continue;
                }
                _ => {
                    let why = "handshake refused: wrong token or protocol".to_string();
                    let _ = reply(
                        &mut writer,
                        &ServerMessage::Error {
                            id: None,
                            message: why.clone(),
                        },
                    );
                    return ServeEnd::Refused(why);
                }
            }
        }
        let answer = handle(robot, message);
        let failed = matches!(answer, ServerMessage::Error { .. });
        if let Err(end) = reply(&mut writer, &answer) {
            return end;
        }
        if failed {
            // Protocol rule 3: a failed request stops the arm (the connection stays usable).
            let _ = robot.stop("a bridge request failed");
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

fn handle(robot: &mut dyn Robot, message: ClientMessage) -> ServerMessage {
    let error = |id: u64, e: RobotError| ServerMessage::Error {
        id: Some(id),
        message: e.to_string(),
    };
    match message {
        ClientMessage::Hello { .. } => ServerMessage::Error {
            id: None,
            message: "already connected".into(),
        },
        ClientMessage::GetState { id } => robot
            .state()
            .map_or_else(|e| error(id, e), |s| state_message(id, s)),
        ClientMessage::MoveJoints { id, q, duration_s } => robot
            .move_joints(&q, duration_s)
            .map_or_else(|e| error(id, e), |s| state_message(id, s)),
        ClientMessage::MoveTcp {
            id,
            tcp,
            duration_s,
        } => match tcp.to_pose() {
            Some(pose) => robot
                .move_tcp(&pose, duration_s)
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
