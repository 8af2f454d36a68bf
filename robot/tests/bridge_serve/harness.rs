//! What the bridge listener's tests share: a robot that records what reaches it, a listener
//! serving it on a thread, and a client that speaks raw lines.

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use zm_core::pose::Pose;
use zm_robot::bridge::protocol::{ClientMessage, ServerMessage};
use zm_robot::bridge::{
    BridgeConfig, BridgeListener, BridgeRobot, ListenEvent, ServeConfig, ServeEnd, ShutdownHandle,
};
use zm_robot::kinematics::ArmModel;
use zm_robot::robot::{CameraFrame, GripperCommand, GripperState, Robot, RobotError, RobotState};
use zm_robot::sim::{SimConfig, SimRobot};
use zm_world::skill::SynthSkill;

/// The listener's token (a client that knows it is the operator's).
pub const TOKEN: &str = "0123456789abcdef0123456789abcdef";
pub const READ_TIMEOUT: Duration = Duration::from_secs(5);
/// A joint move of this duration makes the [`Recorder`] panic, as a buggy driver would.
pub const PANIC_DURATION_S: f64 = 42.4242;

/// One command the robot received.
#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    State,
    MoveJoints(Vec<f64>, f64),
    MoveTcp(Pose, f64),
    Gripper(GripperCommand),
    Capture,
    Stop(String),
}

impl Call {
    pub fn moves(&self) -> bool {
        matches!(
            self,
            Call::MoveJoints(..) | Call::MoveTcp(..) | Call::Gripper(_)
        )
    }
}

/// The simulator, recording every command before passing it on (all but the stop).
pub struct Recorder {
    sim: SimRobot,
    calls: Arc<Mutex<Vec<Call>>>,
}

impl Recorder {
    fn record(&self, call: Call) {
        self.calls.lock().unwrap().push(call);
    }
}

impl Robot for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn state(&mut self) -> Result<RobotState, RobotError> {
        self.record(Call::State);
        self.sim.state()
    }
    fn move_joints(&mut self, q: &[f64], duration_s: f64) -> Result<RobotState, RobotError> {
        self.record(Call::MoveJoints(q.to_vec(), duration_s));
        assert!(duration_s != PANIC_DURATION_S, "the driver failed");
        self.sim.move_joints(q, duration_s)
    }
    fn move_tcp(&mut self, t_b_tcp: &Pose, duration_s: f64) -> Result<RobotState, RobotError> {
        self.record(Call::MoveTcp(*t_b_tcp, duration_s));
        self.sim.move_tcp(t_b_tcp, duration_s)
    }
    fn gripper(&mut self, command: GripperCommand) -> Result<GripperState, RobotError> {
        self.record(Call::Gripper(command));
        self.sim.gripper(command)
    }
    fn capture(&mut self) -> Result<CameraFrame, RobotError> {
        self.record(Call::Capture);
        self.sim.capture()
    }
    /// Recorded, not passed on: the simulator's stop latches, and each test's later sessions
    /// must be able to move it again to show what reaches the arm.
    fn stop(&mut self, reason: &str) -> Result<(), RobotError> {
        self.record(Call::Stop(reason.to_string()));
        Ok(())
    }
}

pub fn sim() -> SimRobot {
    SimRobot::new(
        SimConfig {
            image_size: [64, 36],
            ..SimConfig::new(SynthSkill::SlideOpening, ArmModel::franka_panda())
        },
        1,
    )
    .expect("sim")
}

/// A listener serving a [`Recorder`] on a thread.
pub struct Server {
    pub address: SocketAddr,
    calls: Arc<Mutex<Vec<Call>>>,
    events: Arc<Mutex<Vec<ListenEvent>>>,
    shutdown: ShutdownHandle,
    thread: thread::JoinHandle<()>,
    /// The simulated arm's start configuration (a move there is always allowed).
    pub home: RobotState,
}

impl Server {
    pub fn start(idle_timeout: Duration) -> Server {
        let mut sim = sim();
        let home = sim.state().unwrap();
        let config = ServeConfig {
            token: TOKEN.into(),
            arm: "franka_panda".into(),
            dof: 7,
            idle_timeout,
        };
        let listener = BridgeListener::bind("127.0.0.1:0".parse().unwrap(), config).unwrap();
        let calls = Arc::new(Mutex::new(Vec::new()));
        let events = Arc::new(Mutex::new(Vec::new()));
        let (address, shutdown) = (listener.local_addr(), listener.shutdown_handle());
        let mut robot = Recorder {
            sim,
            calls: Arc::clone(&calls),
        };
        let log = Arc::clone(&events);
        let thread = thread::spawn(move || {
            listener.serve(&mut robot, |e| log.lock().unwrap().push(e.clone()));
        });
        Server {
            address,
            calls,
            events,
            shutdown,
            thread,
            home,
        }
    }

    pub fn take_calls(&self) -> Vec<Call> {
        std::mem::take(&mut *self.calls.lock().unwrap())
    }

    /// The listener's events once there are at least `n`.
    pub fn events_after(&self, n: usize) -> Vec<ListenEvent> {
        let deadline = Instant::now() + READ_TIMEOUT;
        loop {
            let events = self.events.lock().unwrap().clone();
            if events.len() >= n || Instant::now() > deadline {
                return events;
            }
            thread::sleep(Duration::from_millis(2));
        }
    }

    pub fn move_home(&self, id: u64) -> String {
        serde_json::to_string(&ClientMessage::MoveJoints {
            id,
            q: self.home.q.clone(),
            duration_s: 0.05,
        })
        .unwrap()
    }

    /// A well-behaved client gets served: the server is still up after whatever came before.
    pub fn assert_serves(&self) {
        let mut robot = BridgeRobot::connect(BridgeConfig {
            reply_timeout: READ_TIMEOUT,
            ..BridgeConfig::loopback(self.address.port(), TOKEN)
        })
        .expect("the next client is served");
        robot.state().expect("and answered");
    }

    pub fn finish(self) -> Vec<ListenEvent> {
        self.shutdown.shutdown();
        self.thread.join().expect("the server did not panic");
        self.events.lock().unwrap().clone()
    }
}

/// A client speaking raw lines.
pub struct Raw {
    reader: BufReader<TcpStream>,
    pub writer: TcpStream,
}

impl Raw {
    pub fn connect(address: SocketAddr) -> Raw {
        let stream = TcpStream::connect(address).unwrap();
        stream.set_read_timeout(Some(READ_TIMEOUT)).unwrap();
        Raw {
            writer: stream.try_clone().unwrap(),
            reader: BufReader::new(stream),
        }
    }

    /// Connected and through the handshake.
    pub fn hello(address: SocketAddr) -> Raw {
        let mut raw = Raw::connect(address);
        raw.send(&hello(TOKEN));
        assert!(matches!(raw.reply(), Some(ServerMessage::Welcome { .. })));
        raw
    }

    pub fn send(&mut self, line: &str) {
        self.writer.write_all(line.as_bytes()).unwrap();
        self.writer.write_all(b"\n").unwrap();
    }

    /// The next reply; `None` once the server has closed the connection.
    pub fn reply(&mut self) -> Option<ServerMessage> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => Some(serde_json::from_str(&line).expect("a well-formed reply")),
        }
    }

    /// An `error` reply containing `text`, then the end of the connection.
    pub fn assert_error_then_closed(&mut self, text: &str) -> Option<u64> {
        let Some(ServerMessage::Error { id, message }) = self.reply() else {
            panic!("expected an error reply containing '{text}'");
        };
        assert!(message.contains(text), "{message}");
        assert!(self.reply().is_none(), "the connection stays open");
        // Closing our side too ends the server's wait for it at once.
        let _ = self.writer.shutdown(std::net::Shutdown::Both);
        id
    }
}

pub fn hello(token: &str) -> String {
    format!(r#"{{"type":"hello","protocol":1,"token":"{token}"}}"#)
}

pub fn served_ends(events: &[ListenEvent]) -> Vec<ServeEnd> {
    events
        .iter()
        .filter_map(|e| match e {
            ListenEvent::Served { end, .. } => Some(end.clone()),
            _ => None,
        })
        .collect()
}

/// The robot's commands end with a stop that names why the connection ended.
pub fn assert_stopped_after(calls: &[Call], why: &str) {
    match calls.last() {
        Some(Call::Stop(reason)) => assert!(reason.contains(why), "{reason}"),
        other => panic!("the robot was not stopped last: {other:?} in {calls:?}"),
    }
}
