//! What a stop leaves behind: it latches for the rest of its connection, each later move refused
//! with the stop's reason; the next client finds a fresh simulator when the listener restores
//! one per session, and the stopped robot when every session shares it (a real arm).

use std::net::SocketAddr;
use std::thread;

use zm_robot::bridge::protocol::{ClientMessage, ServerMessage};
use zm_robot::bridge::{BridgeListener, FreshEachSession, ServeConfig, ShutdownHandle};
use zm_robot::robot::Robot;

use super::harness::{READ_TIMEOUT, Raw, TOKEN, sim};

/// A listener serving the simulator itself, whose stop latches.
struct SimServer {
    address: SocketAddr,
    shutdown: ShutdownHandle,
    thread: thread::JoinHandle<()>,
    home: Vec<f64>,
}

impl SimServer {
    /// `fresh`: each session gets a fresh copy of the trial; otherwise all share one robot.
    fn start(fresh: bool) -> SimServer {
        let mut robot = sim();
        let home = robot.state().unwrap().q;
        let config = ServeConfig {
            token: TOKEN.into(),
            arm: "franka_panda".into(),
            dof: 7,
            idle_timeout: READ_TIMEOUT,
        };
        let listener = BridgeListener::bind("127.0.0.1:0".parse().unwrap(), config).unwrap();
        let (address, shutdown) = (listener.local_addr(), listener.shutdown_handle());
        let thread = thread::spawn(move || {
            if fresh {
                listener.serve_sessions(&mut FreshEachSession::new(robot), |_| {});
            } else {
                listener.serve(&mut robot, |_| {});
            }
        });
        SimServer {
            address,
            shutdown,
            thread,
            home,
        }
    }

    /// A move a short way from home, always within the limits.
    fn nudged(&self) -> Vec<f64> {
        let mut q = self.home.clone();
        q[0] += 0.05;
        q
    }

    fn finish(self) {
        self.shutdown.shutdown();
        self.thread.join().expect("the server did not panic");
    }
}

/// Ends `raw`'s connection and waits for the server to close its side, which it does only once
/// the session has stopped the robot and freed the listener for the next client.
fn hang_up(mut raw: Raw) {
    raw.writer.shutdown(std::net::Shutdown::Write).unwrap();
    assert_eq!(raw.reply(), None, "the server answered a closed connection");
}

fn line(m: &ClientMessage) -> String {
    serde_json::to_string(m).unwrap()
}

fn move_to(id: u64, q: &[f64]) -> String {
    line(&ClientMessage::MoveJoints {
        id,
        q: q.to_vec(),
        duration_s: 0.05,
    })
}

/// The joints of a `state` reply, or a panic naming what came instead.
fn state_q(reply: Option<ServerMessage>) -> Vec<f64> {
    match reply {
        Some(ServerMessage::State { q, .. }) => q,
        other => panic!("expected a state reply, got {other:?}"),
    }
}

/// An `error` reply whose message holds every one of `texts`.
fn assert_refused(reply: Option<ServerMessage>, texts: &[&str]) {
    let Some(ServerMessage::Error { message, .. }) = reply else {
        panic!("expected an error reply, got {reply:?}");
    };
    for text in texts {
        assert!(message.contains(text), "'{text}' missing from '{message}'");
    }
}

/// Client A moves the arm, then stops it: its next move is refused with the stop's reason, and
/// its connection stays usable for reading the state. Returns A, still connected.
fn stop_in_first_session(server: &SimServer) -> Raw {
    let mut a = Raw::hello(server.address);
    a.send(&move_to(1, &server.nudged()));
    assert_eq!(state_q(a.reply()), server.nudged());
    a.send(&line(&ClientMessage::Stop {
        id: 2,
        reason: "operator pressed stop".into(),
    }));
    assert_eq!(a.reply(), Some(ServerMessage::Ok { id: 2 }));
    a.send(&move_to(3, &server.home));
    assert_refused(a.reply(), &["robot is stopped", "operator pressed stop"]);
    a.send(&line(&ClientMessage::GetState { id: 4 }));
    assert_eq!(
        state_q(a.reply()),
        server.nudged(),
        "the refused move moved"
    );
    a
}

#[test]
fn a_stop_latches_for_its_session_and_the_next_client_gets_a_fresh_sim() {
    let server = SimServer::start(true);
    let mut a = stop_in_first_session(&server);
    // A stop is never cleared mid-session: not by a later stop, not by more moves.
    a.send(&move_to(5, &server.nudged()));
    assert_refused(a.reply(), &["operator pressed stop"]);
    hang_up(a);
    let mut b = Raw::hello(server.address);
    b.send(&line(&ClientMessage::GetState { id: 1 }));
    assert_eq!(
        state_q(b.reply()),
        server.home,
        "B starts where the trial starts"
    );
    b.send(&move_to(2, &server.nudged()));
    assert_eq!(
        state_q(b.reply()),
        server.nudged(),
        "B's move is carried out"
    );
    hang_up(b);
    server.finish();
}

#[test]
fn a_refused_move_latches_with_what_was_refused_for_its_session_only() {
    let server = SimServer::start(true);
    let mut a = Raw::hello(server.address);
    a.send(&move_to(1, &[10.0; 7]));
    assert_refused(a.reply(), &["joint limits"]);
    a.send(&move_to(2, &server.home));
    assert_refused(
        a.reply(),
        &[
            "robot is stopped",
            "a bridge request failed",
            "joint limits",
        ],
    );
    hang_up(a);
    let mut b = Raw::hello(server.address);
    b.send(&move_to(1, &server.nudged()));
    assert_eq!(state_q(b.reply()), server.nudged());
    hang_up(b);
    server.finish();
}

#[test]
fn a_shared_robot_stays_stopped_for_the_next_client_and_says_why() {
    let server = SimServer::start(false);
    hang_up(stop_in_first_session(&server));
    let mut b = Raw::hello(server.address);
    b.send(&move_to(1, &server.home));
    // The first stop's reason, not the connection end that followed it.
    assert_refused(b.reply(), &["robot is stopped", "operator pressed stop"]);
    b.send(&line(&ClientMessage::GetState { id: 2 }));
    assert_eq!(state_q(b.reply()), server.nudged(), "where A left it");
    hang_up(b);
    server.finish();
}
