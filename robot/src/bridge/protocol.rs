//! The bridge protocol, version 1: line-delimited JSON over one TCP connection.
//!
//! Every message is one JSON object on one line (UTF-8, `\n`-terminated, at most 1 MiB with the
//! newline), with a `type` field. The client (`zm-robot`) connects; the server drives the arm
//! and serves one client at a time (another connection gets `error` "busy: another client is
//! connected" and is closed).
//!
//! 1. **Handshake.** The client's first line is
//!    `{"type":"hello","protocol":1,"token":"<shared token>"}`. The server answers
//!    `{"type":"welcome","protocol":1,"arm":"franka_panda","dof":7}` or an `error` and closes.
//!    The token is a secret both sides are configured with; a server must refuse a wrong one
//!    (the reference server compares it in constant time) and must not touch the arm, not even
//!    to stop it, for a client that has not shaken hands.
//! 2. **Requests.** Each later client line carries an `id` (u64, strictly increasing) and the
//!    server answers each with exactly one line carrying the same `id`, in order. A repeated or
//!    decreasing id, a line that is not a valid request, one over 1 MiB, one cut off by the end
//!    of the stream, or no complete line within the server's idle timeout gets an `error` (when
//!    a reply is still possible) and ends the connection:
//!
//!    | request | reply |
//!    |---|---|
//!    | `{"id":1,"type":"get_state"}` | `state` |
//!    | `{"id":2,"type":"move_joints","q":[..],"duration_s":0.1}` | `state`, once the motion is done |
//!    | `{"id":3,"type":"move_tcp","tcp":POSE,"duration_s":0.1}` | `state`, once done |
//!    | `{"id":4,"type":"gripper","command":"open"}` (or `"close"`) | `gripper` |
//!    | `{"id":5,"type":"capture"}` | `frame` |
//!    | `{"id":6,"type":"stop","reason":".."}` | `ok` |
//!
//!    - `state`: `{"id":..,"type":"state","q":[..],"tcp":POSE,"gripper_width":0.08,"gripper_closed":false,"time_ns":..}`
//!    - `gripper`: `{"id":..,"type":"gripper","width":0.012,"closed":true}`
//!    - `frame`: `{"id":..,"type":"frame","rgb_jpeg":"<base64 JPEG>","depth":"<base64 f32 LE, row-major, metres>","width":W,"height":H,"intrinsics":{"width":W,"height":H,"fx":..,"fy":..,"cx":..,"cy":..,"distortion":[k1,k2,p1,p2]},"time_ns":..}`
//!    - `error`: `{"id":..,"type":"error","message":".."}` for a refused or failed request.
//!
//!    `POSE` is `{"translation":[x,y,z],"quaternion_wxyz":[w,x,y,z]}`, the TCP in the base frame
//!    (metres). Joint values are radians. A motion's `duration_s` lies within 0 to 60 s; the
//!    server refuses any other (an `error` reply, and the arm stopped, as for any failure).
//! 3. **Stopping.** The server must stop the arm when it receives `stop`, when the connection
//!    closes or breaks, and when a request fails. The client stops (and refuses every later
//!    command) when a reply is late, malformed or out of order, or the connection drops; it
//!    sends `stop` when it can and closes the connection, which stops the server in any case.
//!    By default the client only connects to loopback addresses: a robot on another host is
//!    reached through an SSH tunnel or by opting in explicitly.
//! 4. **After a stop.** A stop latches for the rest of the connection: every later motion or
//!    gripper request gets an `error` naming the stop's reason (`robot is stopped: ..`), and no
//!    request clears it. A later connection finds what the server's robot is
//!    ([`super::session`]): a real arm stays stopped until its operator clears it on the arm;
//!    the simulator `zm-robot bridge-serve` serves starts each authenticated connection on a
//!    fresh copy of its trial.

use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use zm_core::pose::Pose;

use crate::frames::IntrinsicsSpec;

pub const PROTOCOL_VERSION: u32 = 1;

/// A pose on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WirePose {
    pub translation: [f64; 3],
    pub quaternion_wxyz: [f64; 4],
}

impl WirePose {
    pub fn from_pose(p: &Pose) -> Self {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        Self {
            translation: [t.x, t.y, t.z],
            quaternion_wxyz: [q.w, q.i, q.j, q.k],
        }
    }

    /// `None` for non-finite values or a quaternion far from unit length.
    pub fn to_pose(&self) -> Option<Pose> {
        let [w, x, y, z] = self.quaternion_wxyz;
        let q = Quaternion::new(w, x, y, z);
        let finite = self
            .translation
            .iter()
            .chain(&self.quaternion_wxyz)
            .all(|v| v.is_finite());
        (finite && (q.norm() - 1.0).abs() < 1e-3).then(|| {
            Pose::from_parts(
                Translation3::from(Vector3::from(self.translation)),
                UnitQuaternion::from_quaternion(q),
            )
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WireGripperCommand {
    Open,
    Close,
}

/// Client → server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientMessage {
    Hello {
        protocol: u32,
        token: String,
    },
    GetState {
        id: u64,
    },
    MoveJoints {
        id: u64,
        q: Vec<f64>,
        duration_s: f64,
    },
    MoveTcp {
        id: u64,
        tcp: WirePose,
        duration_s: f64,
    },
    Gripper {
        id: u64,
        command: WireGripperCommand,
    },
    Capture {
        id: u64,
    },
    Stop {
        id: u64,
        reason: String,
    },
}

impl ClientMessage {
    /// The request's id (`None` for a hello, which has none).
    pub fn id(&self) -> Option<u64> {
        match self {
            ClientMessage::Hello { .. } => None,
            ClientMessage::GetState { id }
            | ClientMessage::MoveJoints { id, .. }
            | ClientMessage::MoveTcp { id, .. }
            | ClientMessage::Gripper { id, .. }
            | ClientMessage::Capture { id }
            | ClientMessage::Stop { id, .. } => Some(*id),
        }
    }
}

/// Server → client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    Welcome {
        protocol: u32,
        arm: String,
        dof: usize,
    },
    State {
        id: u64,
        q: Vec<f64>,
        tcp: WirePose,
        gripper_width: f64,
        gripper_closed: bool,
        time_ns: u64,
    },
    Gripper {
        id: u64,
        width: f64,
        closed: bool,
    },
    Frame {
        id: u64,
        rgb_jpeg: String,
        depth: String,
        width: u32,
        height: u32,
        intrinsics: IntrinsicsSpec,
        time_ns: u64,
    },
    Ok {
        id: u64,
    },
    Error {
        #[serde(default)]
        id: Option<u64>,
        message: String,
    },
}

impl ServerMessage {
    /// The request id a reply answers (`None` for the welcome and for handshake errors).
    pub fn id(&self) -> Option<u64> {
        match self {
            ServerMessage::Welcome { .. } => None,
            ServerMessage::State { id, .. }
            | ServerMessage::Gripper { id, .. }
            | ServerMessage::Frame { id, .. }
            | ServerMessage::Ok { id } => Some(*id),
            ServerMessage::Error { id, .. } => *id,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_tagged_as_documented() {
        let m = ClientMessage::MoveJoints {
            id: 2,
            q: vec![0.1, 0.2],
            duration_s: 0.1,
        };
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(
            text,
            r#"{"type":"move_joints","id":2,"q":[0.1,0.2],"duration_s":0.1}"#
        );
        let reply: ServerMessage =
            serde_json::from_str(r#"{"type":"error","id":3,"message":"no"}"#).unwrap();
        assert_eq!(reply.id(), Some(3));
    }
}
