//! The bridge client: a [`Robot`] over the protocol of [`super::protocol`].

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use zm_core::pose::Pose;

use super::protocol::{
    ClientMessage, PROTOCOL_VERSION, ServerMessage, WireGripperCommand, WirePose,
};
use crate::robot::{
    CameraFrame, DepthImage, GripperCommand, GripperState, Robot, RobotError, RobotState,
};

/// The longest line accepted from the server (a 4K RGB-D frame in base64 fits).
const MAX_LINE: usize = 256 << 20;

#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub address: SocketAddr,
    pub token: String,
    /// Connect to a non-loopback address. Off by default.
    pub allow_remote: bool,
    pub connect_timeout: Duration,
    /// How long a reply may take beyond the motion's own duration.
    pub reply_timeout: Duration,
}

impl BridgeConfig {
    /// Loopback on `port`, default timeouts.
    pub fn loopback(port: u16, token: &str) -> Self {
        Self {
            address: SocketAddr::from(([127, 0, 0, 1], port)),
            token: token.to_string(),
            allow_remote: false,
            connect_timeout: Duration::from_secs(3),
            reply_timeout: Duration::from_secs(5),
        }
    }
}

/// A robot on the other end of a bridge connection.
pub struct BridgeRobot {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    config: BridgeConfig,
    next_id: u64,
    stopped: Option<String>,
    pub arm: String,
    pub dof: usize,
}

fn connection(e: impl std::fmt::Display) -> RobotError {
    RobotError::Connection(e.to_string())
}

impl BridgeRobot {
    /// Connects and shakes hands.
    pub fn connect(config: BridgeConfig) -> Result<BridgeRobot, RobotError> {
        if !config.allow_remote && !config.address.ip().is_loopback() {
            return Err(RobotError::Connection(format!(
                "{} is not a loopback address; tunnel it to localhost or allow remote bridges explicitly",
                config.address
            )));
        }
        if config.token.is_empty() {
            return Err(RobotError::Connection("the bridge token is empty".into()));
        }
        let stream = TcpStream::connect_timeout(&config.address, config.connect_timeout)
            .map_err(|e| connection(format!("cannot connect to {}: {e}", config.address)))?;
        stream.set_nodelay(true).map_err(connection)?;
        stream
            .set_write_timeout(Some(config.reply_timeout))
            .map_err(connection)?;
        let writer = stream.try_clone().map_err(connection)?;
        let mut robot = BridgeRobot {
            reader: BufReader::new(stream),
            writer,
            config,
            next_id: 1,
            stopped: None,
            arm: String::new(),
            dof: 0,
        };
        robot.send(&ClientMessage::Hello {
            protocol: PROTOCOL_VERSION,
            token: robot.config.token.clone(),
        })?;
        match robot.receive(robot.config.reply_timeout)? {
            ServerMessage::Welcome { protocol, arm, dof } if protocol == PROTOCOL_VERSION => {
                robot.arm = arm;
                robot.dof = dof;
                Ok(robot)
            }
            ServerMessage::Welcome { protocol, .. } => Err(RobotError::Protocol(format!(
                "server speaks protocol {protocol}, this client {PROTOCOL_VERSION}"
            ))),
            ServerMessage::Error { message, .. } => Err(RobotError::Connection(format!(
                "handshake refused: {message}"
            ))),
            other => Err(RobotError::Protocol(format!(
                "expected a welcome, got {other:?}"
            ))),
        }
    }

    /// Why the bridge stopped, if it did.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    fn send(&mut self, message: &ClientMessage) -> Result<(), RobotError> {
        let mut line =
            serde_json::to_string(message).map_err(|e| RobotError::Protocol(e.to_string()))?;
        line.push('\n');
        self.writer
            .write_all(line.as_bytes())
            .and_then(|_| self.writer.flush())
            .map_err(|e| self.lose(format!("send failed: {e}")))
    }

    fn receive(&mut self, timeout: Duration) -> Result<ServerMessage, RobotError> {
        self.reader
            .get_ref()
            .set_read_timeout(Some(timeout.max(Duration::from_millis(1))))
            .map_err(connection)?;
        let mut line = String::new();
        let read = Read::take(&mut self.reader, MAX_LINE as u64).read_line(&mut line);
        match read {
            Ok(0) => Err(self.lose("the server closed the connection".into())),
            Ok(_) if !line.ends_with('\n') => Err(self.lose("reply too long or cut off".into())),
            Ok(_) => {
                serde_json::from_str(&line).map_err(|e| self.lose(format!("malformed reply: {e}")))
            }
            Err(e) => Err(self.lose(format!("no reply within {timeout:?}: {e}"))),
        }
    }

    /// Marks the bridge stopped after a broken exchange and drops the connection (which stops
    /// the server's arm).
    fn lose(&mut self, why: String) -> RobotError {
        if self.stopped.is_none() {
            self.stopped = Some(why.clone());
        }
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
        RobotError::Connection(why)
    }

    fn request(
        &mut self,
        make: impl FnOnce(u64) -> ClientMessage,
        extra: Duration,
    ) -> Result<ServerMessage, RobotError> {
        if let Some(why) = &self.stopped {
            return Err(RobotError::Stopped(why.clone()));
        }
        let id = self.next_id;
        self.next_id += 1;
        self.send(&make(id))?;
        let reply = self.receive(self.config.reply_timeout + extra)?;
        match reply.id() {
            Some(got) if got == id => {}
            other => {
                return Err(self.lose(format!("reply id {other:?} does not answer request {id}")));
            }
        }
        if let ServerMessage::Error { message, .. } = reply {
            return Err(RobotError::Refused(message));
        }
        Ok(reply)
    }

    fn expect_state(&mut self, reply: ServerMessage) -> Result<RobotState, RobotError> {
        match reply {
            ServerMessage::State {
                q,
                tcp,
                gripper_width,
                gripper_closed,
                time_ns,
                ..
            } => {
                let Some(t_b_tcp) = tcp.to_pose() else {
                    return Err(self.lose("state has an invalid TCP pose".into()));
                };
                if q.len() != self.dof || !q.iter().all(|v| v.is_finite()) {
                    return Err(self.lose(format!(
                        "state has {} joint values, expected {} finite ones",
                        q.len(),
                        self.dof
                    )));
                }
                Ok(RobotState {
                    q,
                    t_b_tcp,
                    gripper: GripperState {
                        width: gripper_width,
                        closed: gripper_closed,
                    },
                    time_ns,
                })
            }
            other => Err(self.lose(format!("expected a state, got {}", kind(&other)))),
        }
    }
}

fn kind(m: &ServerMessage) -> &'static str {
    match m {
        ServerMessage::Welcome { .. } => "welcome",
        ServerMessage::State { .. } => "state",
        ServerMessage::Gripper { .. } => "gripper",
        ServerMessage::Frame { .. } => "frame",
        ServerMessage::Ok { .. } => "ok",
        ServerMessage::Error { .. } => "error",
    }
}

fn motion_time(duration_s: f64) -> Duration {
    Duration::from_secs_f64(duration_s.clamp(0.0, 60.0))
}

impl Robot for BridgeRobot {
    fn name(&self) -> &str {
        "bridge"
    }

    fn state(&mut self) -> Result<RobotState, RobotError> {
        let reply = self.request(|id| ClientMessage::GetState { id }, Duration::ZERO)?;
        self.expect_state(reply)
    }

    fn move_joints(&mut self, q: &[f64], duration_s: f64) -> Result<RobotState, RobotError> {
        let q = q.to_vec();
        let reply = self.request(
            |id| ClientMessage::MoveJoints { id, q, duration_s },
            motion_time(duration_s),
        )?;
        self.expect_state(reply)
    }

    fn move_tcp(&mut self, t_b_tcp: &Pose, duration_s: f64) -> Result<RobotState, RobotError> {
        let tcp = WirePose::from_pose(t_b_tcp);
        let reply = self.request(
            |id| ClientMessage::MoveTcp {
                id,
                tcp,
                duration_s,
            },
            motion_time(duration_s),
        )?;
        self.expect_state(reply)
    }

    fn gripper(&mut self, command: GripperCommand) -> Result<GripperState, RobotError> {
        let command = match command {
            GripperCommand::Open => WireGripperCommand::Open,
            GripperCommand::Close => WireGripperCommand::Close,
        };
        match self.request(
            |id| ClientMessage::Gripper { id, command },
            Duration::from_secs(5),
        )? {
            ServerMessage::Gripper { width, closed, .. } if width.is_finite() => {
                Ok(GripperState { width, closed })
            }
            other => Err(self.lose(format!("expected a gripper reply, got {}", kind(&other)))),
        }
    }

    fn capture(&mut self) -> Result<CameraFrame, RobotError> {
        let reply = self.request(|id| ClientMessage::Capture { id }, Duration::from_secs(2))?;
        let ServerMessage::Frame {
            rgb_jpeg,
            depth,
            width,
            height,
            intrinsics: k,
            time_ns,
            ..
        } = reply
        else {
            return Err(self.lose(format!("expected a frame, got {}", kind(&reply))));
        };
        let camera = |m: String| RobotError::Camera(m);
        let jpeg = STANDARD
            .decode(rgb_jpeg)
            .map_err(|e| camera(format!("rgb: {e}")))?;
        let rgb = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
            .map_err(|e| camera(format!("rgb: {e}")))?
            .to_rgb8();
        let bytes = STANDARD
            .decode(depth)
            .map_err(|e| camera(format!("depth: {e}")))?;
        let pixels = width as usize * height as usize;
        if rgb.dimensions() != (width, height) || bytes.len() != pixels * 4 {
            return Err(camera(format!(
                "frame sizes disagree: rgb {:?}, depth {} bytes, announced {width}×{height}",
                rgb.dimensions(),
                bytes.len()
            )));
        }
        let data = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok(CameraFrame {
            rgb,
            depth: DepthImage {
                width,
                height,
                data,
            },
            intrinsics: k.into(),
            labels: None,
            time_ns,
        })
    }

    fn stop(&mut self, reason: &str) -> Result<(), RobotError> {
        let was_running = self.stopped.is_none();
        let result = if was_running {
            let reason_text = reason.to_string();
            self.request(
                |id| ClientMessage::Stop {
                    id,
                    reason: reason_text,
                },
                Duration::ZERO,
            )
            .map(|_| ())
        } else {
            Ok(())
        };
        if self.stopped.is_none() {
            self.stopped = Some(format!("stopped: {reason}"));
        }
        result
    }
}

impl Drop for BridgeRobot {
    fn drop(&mut self) {
        // Closing the connection stops the server's arm (protocol rule 3).
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
    }
}
