//! The bridge listener and `zm-robot bridge-serve` on 127.0.0.1: authentication, one client at
//! a time, every way a connection can go wrong (each answered, closed, the robot stopped, the
//! server serving the next client), a 10⁴-request soak and a fuzz of the protocol's lines. The
//! robot behind the listener records every command it receives, so the tests see exactly what
//! reached the arm.

#[path = "bridge_serve/harness.rs"]
mod harness;
#[path = "bridge_serve/model.rs"]
mod model;
#[path = "bridge_serve/sessions.rs"]
mod sessions;

use std::io::{BufRead, BufReader, Write};
use std::net::SocketAddr;
use std::thread;
use std::time::{Duration, Instant};

use harness::{
    Call, PANIC_DURATION_S, READ_TIMEOUT, Raw, Server, TOKEN, assert_stopped_after, hello,
    served_ends,
};
use model::{exchange, expected};
use zm_robot::bridge::protocol::{ClientMessage, ServerMessage, WirePose};
use zm_robot::bridge::{
    BUSY_MESSAGE, BridgeConfig, BridgeListener, BridgeRobot, ListenError, ListenEvent, MAX_LINE,
    ServeConfig, ServeEnd,
};
use zm_robot::robot::Robot;
use zm_test_support::fuzz::{self, Verdict};

#[test]
fn a_wrong_token_is_refused_and_the_next_client_is_served() {
    let server = Server::start(READ_TIMEOUT);
    // Wrong content at the right length, a prefix, and the right token one byte longer.
    let wrong = [
        "0123456789abcdef0123456789abcdeF".to_string(),
        TOKEN[..8].to_string(),
        format!("{TOKEN}0"),
    ];
    for token in &wrong {
        let mut raw = Raw::connect(server.address);
        raw.send(&hello(token));
        raw.send(&server.move_home(1));
        raw.assert_error_then_closed("handshake refused");
    }
    // A request before any hello is refused the same way.
    let mut raw = Raw::connect(server.address);
    raw.send(&server.move_home(1));
    raw.assert_error_then_closed("handshake refused");
    let ends = served_ends(&server.events_after(4));
    assert!(
        ends.iter().all(|e| matches!(e, ServeEnd::Refused(_))),
        "{ends:?}"
    );
    assert_eq!(
        server.take_calls(),
        [],
        "an unauthenticated client touched the robot"
    );
    server.assert_serves();
    assert_eq!(server.take_calls()[0], Call::State);
    server.finish();
}

#[test]
fn an_empty_token_cannot_be_served() {
    let err = BridgeListener::bind(
        "127.0.0.1:0".parse().unwrap(),
        ServeConfig {
            token: String::new(),
            arm: "franka_panda".into(),
            dof: 7,
            idle_timeout: READ_TIMEOUT,
        },
    )
    .unwrap_err();
    assert!(matches!(err, ListenError::EmptyToken), "{err}");
}

#[test]
fn a_second_client_is_told_busy_while_one_is_connected() {
    let server = Server::start(READ_TIMEOUT);
    let mut first = Raw::hello(server.address);
    let mut second = Raw::connect(server.address);
    second.send(&hello(TOKEN));
    second.assert_error_then_closed(BUSY_MESSAGE);
    // The first client still holds the arm.
    first.send(&server.move_home(1));
    assert!(matches!(
        first.reply(),
        Some(ServerMessage::State { id: 1, .. })
    ));
    drop(first);
    // Once it has gone (the session ends before the refusal is reported), the next client is
    // served.
    server.events_after(2);
    server.assert_serves();
    let events = server.finish();
    assert!(
        events.iter().any(|e| matches!(e, ListenEvent::Busy { .. })),
        "{events:?}"
    );
    assert_eq!(
        served_ends(&events)[..2],
        [ServeEnd::Disconnected, ServeEnd::Disconnected]
    );
}

#[test]
fn malformed_json_gets_an_error_closes_and_stops_the_robot() {
    let server = Server::start(READ_TIMEOUT);
    for garbage in [r#"{"type":"move_joints","id":2,"q":[0.1,"#, "not json", ""] {
        let mut raw = Raw::hello(server.address);
        raw.send(&server.move_home(1));
        assert!(matches!(
            raw.reply(),
            Some(ServerMessage::State { id: 1, .. })
        ));
        raw.send(garbage);
        raw.send(&server.move_home(3));
        raw.assert_error_then_closed("malformed request");
        let calls = server.take_calls();
        assert_eq!(calls.iter().filter(|c| c.moves()).count(), 1, "{calls:?}");
        assert_stopped_after(&calls, "Violation");
    }
    server.assert_serves();
    server.finish();
}

#[test]
fn an_oversized_line_gets_an_error_and_a_full_sized_one_does_not() {
    let server = Server::start(READ_TIMEOUT);
    // A valid request padded (unknown fields are ignored) to `len` bytes with its newline.
    let padded = |len: usize| {
        let head = r#"{"type":"get_state","id":1,"pad":""#;
        let tail = "\"}";
        format!(
            "{head}{}{tail}",
            "a".repeat(len - head.len() - tail.len() - 1)
        )
    };
    let mut raw = Raw::hello(server.address);
    raw.send(&padded(MAX_LINE));
    assert!(matches!(
        raw.reply(),
        Some(ServerMessage::State { id: 1, .. })
    ));
    raw.send(&server.move_home(2));
    assert!(matches!(
        raw.reply(),
        Some(ServerMessage::State { id: 2, .. })
    ));
    raw.send(&padded(MAX_LINE + 1));
    raw.assert_error_then_closed("request over 1 MiB");
    let calls = server.take_calls();
    assert_eq!(calls.len(), 3, "{calls:?}");
    assert_stopped_after(&calls, "over 1 MiB");
    server.assert_serves();
    server.finish();
}

#[test]
fn an_out_of_order_id_gets_an_error_closes_and_stops_the_robot() {
    let server = Server::start(READ_TIMEOUT);
    for bad in [7u64, 3] {
        let mut raw = Raw::hello(server.address);
        raw.send(r#"{"type":"get_state","id":5}"#);
        raw.send(&server.move_home(7));
        raw.send(&server.move_home(bad));
        raw.send(&server.move_home(8));
        assert!(matches!(
            raw.reply(),
            Some(ServerMessage::State { id: 5, .. })
        ));
        assert!(matches!(
            raw.reply(),
            Some(ServerMessage::State { id: 7, .. })
        ));
        let id = raw.assert_error_then_closed("ids must increase");
        assert_eq!(id, Some(bad));
        let calls = server.take_calls();
        assert_eq!(calls.iter().filter(|c| c.moves()).count(), 1, "{calls:?}");
        assert_stopped_after(&calls, "ids must increase");
    }
    server.assert_serves();
    server.finish();
}

#[test]
fn a_silent_client_times_out_and_the_server_goes_on() {
    let idle = Duration::from_millis(300);
    let server = Server::start(idle);
    // Silent after a move.
    let mut raw = Raw::hello(server.address);
    raw.send(&server.move_home(1));
    assert!(matches!(
        raw.reply(),
        Some(ServerMessage::State { id: 1, .. })
    ));
    let started = Instant::now();
    raw.assert_error_then_closed("idle timeout");
    assert!(started.elapsed() < idle * 4, "{:?}", started.elapsed());
    assert_stopped_after(&server.take_calls(), "TimedOut");
    // A line trickled a byte at a time never completes within the timeout either.
    let mut raw = Raw::hello(server.address);
    let mut writer = raw.writer.try_clone().unwrap();
    let started = Instant::now();
    let trickle = thread::spawn(move || {
        for byte in br#"{"type":"get_state","id":1}"# {
            if writer.write_all(&[*byte]).is_err() {
                return;
            }
            thread::sleep(Duration::from_millis(40));
        }
    });
    raw.assert_error_then_closed("idle timeout");
    assert!(started.elapsed() < idle * 4, "{:?}", started.elapsed());
    trickle.join().unwrap();
    // Silent before the hello: refused, the robot untouched.
    let mut raw = Raw::connect(server.address);
    raw.assert_error_then_closed("idle timeout");
    let calls = server.take_calls();
    assert_eq!(
        calls.len(),
        1,
        "only the stop of the trickling client: {calls:?}"
    );
    let ends = served_ends(&server.events_after(3));
    assert!(matches!(
        ends[..],
        [ServeEnd::TimedOut, ServeEnd::TimedOut, ServeEnd::Refused(_)]
    ));
    server.assert_serves();
    server.finish();
}

#[test]
fn a_robot_that_panics_ends_the_session_and_the_server_goes_on() {
    let server = Server::start(READ_TIMEOUT);
    let mut raw = Raw::hello(server.address);
    let failing = ClientMessage::MoveJoints {
        id: 1,
        q: server.home.q.clone(),
        duration_s: PANIC_DURATION_S,
    };
    raw.send(&serde_json::to_string(&failing).unwrap());
    raw.assert_error_then_closed("the robot failed: the driver failed");
    assert_stopped_after(&server.take_calls(), "Broken");
    server.assert_serves();
    server.finish();
}

#[test]
fn soak_ten_thousand_get_state_requests_in_order() {
    const N: u64 = 10_000;
    let server = Server::start(READ_TIMEOUT);
    let mut raw = Raw::hello(server.address);
    // Pipelined: every request is sent before its reply is read, so order is the server's.
    let mut writer = raw.writer.try_clone().unwrap();
    let sender = thread::spawn(move || {
        let mut batch = String::new();
        for id in 1..=N {
            batch.push_str(&format!("{{\"type\":\"get_state\",\"id\":{id}}}\n"));
            if id % 500 == 0 {
                writer.write_all(batch.as_bytes()).unwrap();
                batch.clear();
            }
        }
    });
    for id in 1..=N {
        match raw.reply() {
            Some(ServerMessage::State { id: got, .. }) => assert_eq!(got, id),
            other => panic!("request {id} answered with {other:?}"),
        }
    }
    sender.join().unwrap();
    drop(raw);
    let events = server.events_after(1);
    assert_eq!(served_ends(&events), [ServeEnd::Disconnected]);
    let calls = server.take_calls();
    assert_eq!(calls.len() as u64, N + 1);
    assert!(calls[..N as usize].iter().all(|c| *c == Call::State));
    server.finish();
}

#[test]
fn fuzz_bridge() {
    let server = Server::start(READ_TIMEOUT);
    let state = &server.home;
    let tcp = WirePose::from_pose(&state.t_b_tcp);
    let seeds: Vec<Vec<u8>> = [
        hello(TOKEN),
        r#"{"type":"get_state","id":1}"#.to_string(),
        server.move_home(2),
        serde_json::to_string(&ClientMessage::MoveTcp {
            id: 3,
            tcp,
            duration_s: 0.1,
        })
        .unwrap(),
        r#"{"type":"gripper","id":4,"command":"close"}"#.to_string(),
        r#"{"type":"gripper","id":5,"command":"open"}"#.to_string(),
        r#"{"type":"capture","id":6}"#.to_string(),
        r#"{"type":"stop","id":7,"reason":"fuzz"}"#.to_string(),
    ]
    .map(String::into_bytes)
    .to_vec();
    // After each case a motion the server must refuse if the case broke the connection.
    let sentinel = format!("{}\n", server.move_home(u64::MAX));
    let count = fuzz::cases().max(10_000);
    let report = fuzz::run_cases("fuzz_bridge", &seeds, count, |input| {
        // One case in four replaces the hello itself; the others follow a good handshake.
        let before_hello = input.iter().fold(0u8, |h, &b| h.wrapping_mul(31) ^ b) % 4 == 0;
        let mut stream = if before_hello {
            Vec::new()
        } else {
            format!("{}\n", hello(TOKEN)).into_bytes()
        };
        stream.extend_from_slice(input);
        stream.push(b'\n');
        stream.extend_from_slice(sentinel.as_bytes());
        let want = expected(&stream);
        let replies = match exchange(server.address, &stream) {
            Ok(r) => r,
            Err(why) => return Verdict::Breach(why),
        };
        want.judge(&replies, &server.take_calls())
    });
    // What `fuzz::run` does with its report, for a count above `fuzz::cases()`.
    println!("{}", report.line());
    if let Some(log) = std::env::var_os(zm_test_support::LOG_VAR) {
        let line = format!("fuzz\t{}\n", report.line());
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        file.write_all(line.as_bytes()).unwrap();
    }
    let events = server.finish();
    assert!(
        !report.failed() && report.cases >= fuzz::cases(),
        "{}\nfirst failures:\n  {}",
        report.line(),
        report.examples.join("\n  ")
    );
    assert!(
        report.accepted > 0 && report.refused > 0,
        "{}",
        report.line()
    );
    assert_eq!(served_ends(&events).len(), count);
}

fn zm_robot() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_zm-robot"))
}

#[test]
fn bridge_serve_help_names_every_option() {
    let out = zm_robot()
        .args(["bridge-serve", "--help"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for option in [
        "--robot",
        "--skill",
        "--arm",
        "--seed",
        "--listen",
        "--token-file",
        "--token-out",
        "--idle-timeout-s",
        "127.0.0.1:7070",
    ] {
        assert!(help.contains(option), "{option} missing from\n{help}");
    }
}

#[test]
fn bridge_serve_refuses_a_remote_listener_without_a_token_file() {
    let out = zm_robot()
        .args(["bridge-serve", "--robot", "sim", "--listen", "0.0.0.0:0"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("not a loopback address") && stderr.contains("--token-file"),
        "{stderr}"
    );
    let out = zm_robot()
        .args(["bridge-serve", "--robot", "franka"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("possible values: sim"));
}

#[test]
fn bridge_serve_serves_the_sim_with_a_private_generated_token() {
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("bridge.token");
    let mut child = zm_robot()
        .args(["bridge-serve", "--robot", "sim", "--listen", "127.0.0.1:0"])
        .args(["--image-size", "64x36", "--token-out"])
        .arg(&token_file)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let served = (|| {
        let address: SocketAddr = line
            .split_once("listening on ")
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .and_then(|a| a.parse().ok())
            .ok_or_else(|| format!("no address in '{line}'"))?;
        let token = std::fs::read_to_string(&token_file).map_err(|e| e.to_string())?;
        let token = token.trim();
        if token.len() != 64 || !token.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(format!("not 32 hex-encoded bytes: {token}"));
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&token_file).unwrap().permissions().mode();
            if mode & 0o777 != 0o600 {
                return Err(format!("token file mode {:o}", mode & 0o777));
            }
        }
        let mut robot = BridgeRobot::connect(BridgeConfig::loopback(address.port(), token))
            .map_err(|e| e.to_string())?;
        let home = robot.state().map_err(|e| e.to_string())?;
        robot
            .stop("the first episode is over")
            .map_err(|e| e.to_string())?;
        drop(robot);
        // The stop latched for that client only: the next one starts a new episode, once the
        // server has seen the first one leave (until then it is busy).
        let deadline = Instant::now() + READ_TIMEOUT;
        let mut robot = loop {
            match BridgeRobot::connect(BridgeConfig::loopback(address.port(), token)) {
                Err(e) if e.to_string().contains("busy") && Instant::now() < deadline => {
                    thread::sleep(Duration::from_millis(10));
                }
                connected => break connected.map_err(|e| e.to_string())?,
            }
        };
        robot
            .move_joints(&home.q, 0.05)
            .map_err(|e| format!("the next client cannot move: {e}"))?;
        Ok((robot.arm.clone(), robot.dof))
    })();
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(served, Ok(("franka_panda".to_string(), 7)));
}
