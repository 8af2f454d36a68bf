//! The bridge against in-process servers on 127.0.0.1: a whole episode through the reference
//! server wrapping a simulator, the token handshake, the loopback rule, reply timeouts and the
//! stop on a dropped connection.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::thread;
use std::time::Duration;

use nalgebra::Point3;
use zm_core::action::{ActionRepr, DEFAULT_CHUNK};
use zm_robot::bridge::{BridgeConfig, BridgeRobot, ServeEnd, serve_connection};
use zm_robot::executor::{Executor, ExecutorConfig, Outcome};
use zm_robot::frames::Retargeting;
use zm_robot::grasp::{AntipodalParams, AntipodalSampler, VrbJsonAffordance};
use zm_robot::kinematics::ArmModel;
use zm_robot::log::EpisodeLog;
use zm_robot::robot::{Robot, RobotError};
use zm_robot::safety::{SafetyGuard, SafetyLimits};
use zm_robot::sim::{SimConfig, SimRobot};
use zm_world::skill::SynthSkill;

const TOKEN: &str = "test-token-1234";

fn listener() -> (TcpListener, u16) {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let port = l.local_addr().unwrap().port();
    (l, port)
}

fn config(port: u16) -> BridgeConfig {
    BridgeConfig {
        reply_timeout: Duration::from_millis(500),
        ..BridgeConfig::loopback(port, TOKEN)
    }
}

#[test]
fn a_whole_episode_runs_through_the_bridge() {
    let sim_config = SimConfig {
        image_size: [456, 256],
        ..SimConfig::new(SynthSkill::SlideOpening, ArmModel::franka_panda())
    };
    // Try a few seeds: the claim is that the bridge carries an episode, not that every seed's
    // grasp works.
    for seed in 0..6u64 {
        let sim = SimRobot::new(sim_config.clone(), seed).expect("sim");
        let calibration = sim.calibration();
        let policy = sim.oracle(DEFAULT_CHUNK, ActionRepr::default());
        let goal = sim.goal_image().clone();
        // What an offline affordance model would have written: the handle's pixel.
        let handle = sim.target_in_camera(false);
        let px = calibration.intrinsics.project(&handle).unwrap();
        let vrb = VrbJsonAffordance::from_json_str(
            &format!(
                r#"{{"image_size": [{}, {}], "contact_points": [[{}, {}]]}}"#,
                calibration.intrinsics.width, calibration.intrinsics.height, px.x, px.y
            ),
            "vrb.json",
        )
        .unwrap();
        let gripper = sim.config().gripper;
        let (l, port) = listener();
        let server = thread::spawn(move || {
            let (stream, _) = l.accept().unwrap();
            let mut sim = sim;
            let end = serve_connection(
                stream,
                &mut sim,
                TOKEN,
                "franka_panda",
                7,
                Duration::from_secs(10),
            );
            (end, sim)
        });
        let mut robot = BridgeRobot::connect(config(port)).expect("handshake");
        assert_eq!((robot.arm.as_str(), robot.dof), ("franka_panda", 7));
        let arm = ArmModel::franka_panda();
        let mut log = EpisodeLog::disabled();
        let report = Executor::new(
            &mut robot,
            SafetyGuard::new(arm.clone(), SafetyLimits::for_arm(&arm)),
            Retargeting::with_default_offset(calibration.t_bc),
            gripper,
            &mut log,
            ExecutorConfig {
                // Without the simulator's goal signal the bridge runs every query: two chunks
                // pull the drawer past success but not into its end stop.
                max_queries: 2,
                ..ExecutorConfig::default()
            },
        )
        .run(
            "open drawer",
            &vrb,
            &AntipodalSampler::new(gripper, AntipodalParams::default()),
            policy.as_ref(),
            &goal,
        )
        .expect("no bridge error");
        drop(robot);
        let (end, mut sim) = server.join().unwrap();
        assert_eq!(end, ServeEnd::Disconnected);
        let progress = sim.task_progress().unwrap();
        println!(
            "bridge episode, seed {seed}: {:?}, drawer progress {:.2}",
            report.outcome, progress.fraction
        );
        // The dropped connection stopped the simulated arm.
        assert!(matches!(
            sim.move_joints(&[0.0; 7], 0.1),
            Err(RobotError::Stopped(_))
        ));
        if report.outcome == Outcome::Completed {
            assert!(report.steps > 10 && progress.fraction > 0.5, "{report:?}");
            return;
        }
    }
    panic!("no seed completed an episode through the bridge");
}

#[test]
fn a_wrong_token_is_refused() {
    let sim = SimRobot::new(
        SimConfig {
            image_size: [64, 36],
            ..SimConfig::new(SynthSkill::SlideOpening, ArmModel::franka_panda())
        },
        1,
    )
    .unwrap();
    let (l, port) = listener();
    let server = thread::spawn(move || {
        let (stream, _) = l.accept().unwrap();
        let mut sim = sim;
        serve_connection(
            stream,
            &mut sim,
            TOKEN,
            "franka_panda",
            7,
            Duration::from_secs(5),
        )
    });
    let err = BridgeRobot::connect(BridgeConfig {
        token: "wrong".into(),
        ..config(port)
    })
    .err()
    .expect("refused");
    assert!(err.to_string().contains("handshake refused"), "{err}");
    assert!(matches!(server.join().unwrap(), ServeEnd::Refused(_)));
}

#[test]
fn non_loopback_addresses_are_refused_before_connecting() {
    let err = BridgeRobot::connect(BridgeConfig {
        // TEST-NET-1: never reached, the check comes first.
        address: "192.0.2.1:7070".parse().unwrap(),
        ..BridgeConfig::loopback(7070, TOKEN)
    })
    .err()
    .expect("refused");
    assert!(err.to_string().contains("not a loopback address"), "{err}");
}

/// A server that shakes hands, answers `answered` requests with a fixed state, then stays
/// silent until the client goes away, and reports whether it saw the client leave.
fn silent_server(l: TcpListener, answered: usize) -> thread::JoinHandle<bool> {
    thread::spawn(move || {
        let (stream, _) = l.accept().unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut writer = stream.try_clone().unwrap();
        let mut reader = BufReader::new(stream);
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        writer
            .write_all(b"{\"type\":\"welcome\",\"protocol\":1,\"arm\":\"fake\",\"dof\":7}\n")
            .unwrap();
        for _ in 0..answered {
            line.clear();
            reader.read_line(&mut line).unwrap();
            let request: serde_json::Value = serde_json::from_str(&line).unwrap();
            let id = request["id"].as_u64().unwrap();
            let reply = format!(
                "{{\"type\":\"state\",\"id\":{id},\"q\":[0,0,0,-1.5,0,1.5,0],\"tcp\":{{\"translation\":[0.3,0,0.5],\"quaternion_wxyz\":[0,1,0,0]}},\"gripper_width\":0.08,\"gripper_closed\":false,\"time_ns\":0}}\n"
            );
            writer.write_all(reply.as_bytes()).unwrap();
        }
        // Silent from here: read until the client hangs up.
        loop {
            line.clear();
            match reader.read_line(&mut line) {
                Ok(0) => return true,
                Ok(_) => continue,
                Err(_) => return false,
            }
        }
    })
}

#[test]
fn a_late_reply_stops_the_bridge_and_the_server_sees_the_hang_up() {
    let (l, port) = listener();
    let server = silent_server(l, 1);
    let mut robot = BridgeRobot::connect(config(port)).unwrap();
    let state = robot.state().expect("first request answered");
    assert!((state.t_b_tcp.translation.vector - Point3::new(0.3, 0.0, 0.5).coords).norm() < 1e-12);
    let err = robot.move_joints(&[0.0; 7], 0.05).unwrap_err();
    assert!(matches!(err, RobotError::Connection(_)), "{err}");
    assert!(robot.stopped().is_some());
    // Every later command is refused without being sent.
    assert!(matches!(robot.state(), Err(RobotError::Stopped(_))));
    assert!(
        server.join().unwrap(),
        "the server did not see the connection close"
    );
}

#[test]
fn a_malformed_reply_stops_the_bridge() {
    let (l, port) = listener();
    let server = thread::spawn(move || {
        let (stream, _) = l.accept().unwrap();
        let mut writer = stream.try_clone().unwrap();
        let mut reader = BufReader::new(stream);
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        writer
            .write_all(b"{\"type\":\"welcome\",\"protocol\":1,\"arm\":\"fake\",\"dof\":7}\n")
            .unwrap();
        line.clear();
        reader.read_line(&mut line).unwrap();
        writer
            .write_all(b"{\"type\":\"state\",\"id\":99}\n")
            .unwrap();
        line.clear();
        let _ = reader.read_line(&mut line);
    });
    let mut robot = BridgeRobot::connect(config(port)).unwrap();
    assert!(robot.state().is_err());
    assert!(matches!(robot.state(), Err(RobotError::Stopped(_))));
    drop(robot);
    server.join().unwrap();
}

#[test]
fn the_cli_runs_an_episode_over_the_bridge_and_logs_it() {
    let sim = SimRobot::new(
        SimConfig::new(SynthSkill::SlideOpening, ArmModel::franka_panda()),
        2,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let calibration = sim.calibration();
    let calib = dir.path().join("calib.json");
    std::fs::write(&calib, calibration.to_json()).unwrap();
    let px = calibration
        .intrinsics
        .project(&sim.target_in_camera(false))
        .unwrap();
    let vrb = dir.path().join("vrb.json");
    std::fs::write(
        &vrb,
        format!(
            r#"{{"image_size": [{}, {}], "contact_points": [[{}, {}]]}}"#,
            calibration.intrinsics.width, calibration.intrinsics.height, px.x, px.y
        ),
    )
    .unwrap();
    let goal = dir.path().join("goal.png");
    sim.goal_image().save(&goal).unwrap();
    let log = dir.path().join("bridge.mcap");
    let (l, port) = listener();
    let server = thread::spawn(move || {
        let (stream, _) = l.accept().unwrap();
        let mut sim = sim;
        serve_connection(
            stream,
            &mut sim,
            TOKEN,
            "franka_panda",
            7,
            Duration::from_secs(20),
        )
    });
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zm-robot"))
        .args([
            "run",
            "--robot",
            "bridge",
            "--task",
            "open drawer",
            "--max-queries",
            "1",
        ])
        .arg("--bridge")
        .arg(format!("127.0.0.1:{port}"))
        .arg("--calib")
        .arg(&calib)
        .arg("--affordance")
        .arg(&vrb)
        .arg("--goal")
        .arg(&goal)
        .arg("--log")
        .arg(&log)
        .env("ZM_BRIDGE_TOKEN", TOKEN)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["outcome"]["outcome"].is_string(), "{report}");
    assert_eq!(server.join().unwrap(), ServeEnd::Disconnected);
    let summary = zm_robot::log::read_back(&log).unwrap();
    assert_eq!(
        summary.metadata.get("robot").map(String::as_str),
        Some("bridge")
    );
    assert!(summary.counts.get("/camera/color").copied().unwrap_or(0) >= 1);
    println!("CLI over the bridge: {}", report["outcome"]);
}
