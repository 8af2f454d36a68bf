//! `zm-infer-embedded`: one self-contained executable holding its checkpoint (baked at build
//! time from `ZM_EMBED_CHECKPOINT`), with no command-line framework.
//!
//! ```text
//! zm-infer-embedded CURRENT.jpg GOAL.jpg x,y,z,rx,ry,rz [--euler] [--runs N]
//! ```
//! prints the chunk as JSON; `--runs N` times N predictions and prints the median and the
//! process's peak RSS instead.

use std::process::ExitCode;
use std::time::Instant;

use nalgebra::{Translation3, Vector3};
use zm_core::pose::{Pose, from_euler_xyz, from_rotation_vector};
use zm_infer::embedded::policy_from_static;
use zm_infer::preprocess::load_rgb;
use zm_infer::{InferError, LoadOptions};

mod baked {
    #![allow(dead_code)]
    include!(concat!(env!("OUT_DIR"), "/embedded_checkpoint.rs"));
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("zm-infer-embedded: {e}");
            ExitCode::FAILURE
        }
    }
}

fn usage() -> InferError {
    InferError::Usage(
        "usage: zm-infer-embedded CURRENT GOAL x,y,z,rx,ry,rz [--euler] [--runs N]".into(),
    )
}

fn run() -> Result<(), InferError> {
    let Some((config, weights)) = baked::CHECKPOINT else {
        return Err(InferError::Usage(
            "built without a checkpoint: rebuild with ZM_EMBED_CHECKPOINT=DIR".into(),
        ));
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let euler = args.iter().any(|a| a == "--euler");
    let runs = match args.iter().position(|a| a == "--runs") {
        Some(i) => Some(
            args.get(i + 1)
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|n| *n > 0)
                .ok_or_else(usage)?,
        ),
        None => None,
    };
    let positional: Vec<&String> = args
        .iter()
        .enumerate()
        .filter(|(i, a)| !(a.starts_with("--") || *i > 0 && args[i - 1] == "--runs"))
        .map(|(_, a)| a)
        .collect();
    let [current, goal, pose] = positional[..] else {
        return Err(usage());
    };
    let pose = parse_pose(pose, euler)?;
    let policy = policy_from_static(config, weights, &LoadOptions::default())?;
    let (current, goal) = (load_rgb(current.as_ref())?, load_rgb(goal.as_ref())?);
    match runs {
        None => {
            let chunk = policy.predict(&current, &goal, &pose)?;
            let text = serde_json::to_string_pretty(&chunk.to_json())
                .map_err(|e| InferError::Usage(e.to_string()))?;
            println!("{text}");
        }
        Some(n) => {
            policy.predict(&current, &goal, &pose)?;
            let mut ms: Vec<f64> = (0..n)
                .map(|_| {
                    let t = Instant::now();
                    policy
                        .predict(&current, &goal, &pose)
                        .map(|_| t.elapsed().as_secs_f64() * 1e3)
                })
                .collect::<Result<_, _>>()?;
            ms.sort_by(f64::total_cmp);
            println!(
                "{{\"runs\": {n}, \"median_ms\": {:.2}, \"peak_rss_mib\": {:.1}}}",
                ms[n / 2],
                zm_infer::bench::peak_rss_mib().unwrap_or(f64::NAN)
            );
        }
    }
    Ok(())
}

fn parse_pose(text: &str, euler: bool) -> Result<Pose, InferError> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| InferError::Usage(format!("pose `{text}`: {e}")))?;
    let [x, y, z, a, b, c] = v[..] else {
        return Err(InferError::Usage(format!(
            "pose `{text}`: 6 values expected"
        )));
    };
    let rotation = if euler {
        from_euler_xyz([a, b, c])
    } else {
        from_rotation_vector(Vector3::new(a, b, c))
    };
    Ok(Pose::from_parts(Translation3::new(x, y, z), rotation))
}
