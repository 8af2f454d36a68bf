//! `fuzz_calibration`, `fuzz_affordance`, `fuzz_graspnet_npy`, `fuzz_arm`: damaged copies of the
//! robot's input files fed to their real file readers ([`Calibration::from_file`],
//! [`VrbJsonAffordance::from_file`], [`GraspGroupSource::from_file`], [`ArmModel::from_file`]).
//! Each reader must refuse with an error that names the file, or return a value that passes the
//! same validation as a clean file (finite numbers, positive sizes); none may panic, hang or
//! allocate without bound (this binary counts allocations). The seeds are the sample files under
//! `robot/samples/` and `robot/arms/`, plus files the project's own writers produced.

use std::path::{Path, PathBuf};

use zm_core::pose::Pose;
use zm_robot::frames::Calibration;
use zm_robot::grasp::{GraspGroupSource, VrbJsonAffordance};
use zm_robot::kinematics::arm::ArmModel;
use zm_test_support::fuzz::{self, CountingAllocator, Verdict, verdict};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn crate_file(rel: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn finite_pose(pose: &Pose, what: &str) -> Result<(), String> {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    if t.iter().chain(q.coords.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} is not finite: {pose:?}"))
    }
}

/// Writes each case to one path in a tempdir and hands that path to `read`.
fn fuzz_file(
    target: &str,
    name: &str,
    seeds: &[Vec<u8>],
    read: impl Fn(&Path) -> Verdict,
) -> fuzz::Report {
    let dir = tempfile::tempdir().unwrap();
    let case: PathBuf = dir.path().join(name);
    for (i, seed) in seeds.iter().enumerate() {
        std::fs::write(&case, seed).unwrap();
        assert_eq!(
            read(&case),
            Verdict::Accepted,
            "{target}: seed {i} must read"
        );
    }
    fuzz::run(target, seeds, |bytes| {
        if let Err(e) = std::fs::write(&case, bytes) {
            return Verdict::Breach(format!("cannot write the case: {e}"));
        }
        read(&case)
    })
}

fn valid_calibration(c: &Calibration) -> Result<(), String> {
    finite_pose(&c.t_bc, "t_bc")?;
    let k = c.intrinsics;
    if k.width == 0 || k.height == 0 {
        return Err(format!("image size {}×{}", k.width, k.height));
    }
    let numbers = [k.fx, k.fy, k.cx, k.cy];
    if !numbers.iter().chain(&k.distortion).all(|v| v.is_finite()) || k.fx <= 0.0 || k.fy <= 0.0 {
        return Err(format!("intrinsics {k:?}"));
    }
    // What was accepted writes back into a file the reader accepts again.
    Calibration::from_json_str(&c.to_json(), "rewritten.json")
        .map(|_| ())
        .map_err(|e| format!("the rewritten calibration is refused: {e}"))
}

#[test]
fn fuzz_calibration() {
    let sample = crate_file("samples/calibration.json");
    let clean = Calibration::from_json_str(std::str::from_utf8(&sample).unwrap(), "sample")
        .expect("the sample calibration reads");
    // The writer's own output, and a matrix-form transform.
    let written = clean.to_json().into_bytes();
    let m = clean.t_bc.to_homogeneous();
    let rows: Vec<String> = (0..4)
        .map(|r| {
            format!(
                "[{}, {}, {}, {}]",
                m[(r, 0)],
                m[(r, 1)],
                m[(r, 2)],
                m[(r, 3)]
            )
        })
        .collect();
    let k = clean.intrinsics;
    let matrix = format!(
        "{{\"t_bc\": {{\"matrix\": [{}]}}, \"intrinsics\": {{\"width\": {}, \"height\": {}, \
         \"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {}, \"distortion\": [0.1, -0.2, 0.0, 0.0]}}}}",
        rows.join(", "),
        k.width,
        k.height,
        k.fx,
        k.fy,
        k.cx,
        k.cy
    )
    .into_bytes();
    fuzz_file(
        "fuzz_calibration",
        "calibration.json",
        &[sample, written, matrix],
        |path| {
            verdict(
                Calibration::from_file(path),
                &["calibration.json"],
                valid_calibration,
            )
        },
    );
}

fn valid_affordance(a: &VrbJsonAffordance) -> Result<(), String> {
    if a.image_size.contains(&0) {
        return Err(format!("image size {:?}", a.image_size));
    }
    let points = std::iter::once(&a.contact).chain(&a.post_contact);
    if points.flat_map(|p| p.coords.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(format!("non-finite pixel: {a:?}"))
    }
}

#[test]
fn fuzz_affordance() {
    let sample = crate_file("samples/vrb_affordance.json");
    let uncropped =
        br#"{"image_size": [320, 240], "contact_points": [[160.5, 120.0], [161.0, 119.5]],
 "task": "open the drawer"}"#
            .to_vec();
    fuzz_file(
        "fuzz_affordance",
        "affordance.json",
        &[sample, uncropped],
        |path| {
            verdict(
                VrbJsonAffordance::from_file(path),
                &["affordance.json"],
                valid_affordance,
            )
        },
    );
}

/// A GraspGroup `.npy` (NPY 1.0, C order) of `rows`, each `[score, width, height, depth, R, t,
/// object_id]`, as numpy's `np.save` writes it.
fn grasp_group_npy(rows: &[[f64; 17]], f32: bool) -> Vec<u8> {
    let descr = if f32 { "<f4" } else { "<f8" };
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, 17), }}",
        rows.len()
    );
    // The magic, version and length take 10 bytes; the header ends in '\n' at a 64-byte bound.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in rows.iter().flatten() {
        if f32 {
            out.extend_from_slice(&(*v as f32).to_le_bytes());
        } else {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

fn valid_grasps(g: &GraspGroupSource) -> Result<(), String> {
    for (i, c) in g.candidates.iter().enumerate() {
        finite_pose(&c.t_c_tcp, &format!("grasp {i}"))?;
        if !(c.width.is_finite() && c.width >= 0.0 && c.score.is_finite()) {
            return Err(format!("grasp {i}: width {} score {}", c.width, c.score));
        }
    }
    Ok(())
}

#[test]
fn fuzz_graspnet_npy() {
    // Identity and a quarter turn about z, at two points.
    let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let turn = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let row = |score: f64, r: [f64; 9], t: [f64; 3]| {
        let mut v = [0.0; 17];
        v[..4].copy_from_slice(&[score, 0.04, 0.02, 0.03]);
        v[4..13].copy_from_slice(&r);
        v[13..16].copy_from_slice(&t);
        v[16] = -1.0;
        v
    };
    let rows = [
        row(0.9, identity, [0.1, 0.0, 0.5]),
        row(0.4, turn, [-0.05, 0.02, 0.6]),
    ];
    let seeds = [
        grasp_group_npy(&rows, false),
        grasp_group_npy(&rows, true),
        grasp_group_npy(&[], false),
    ];
    fuzz_file("fuzz_graspnet_npy", "grasps.npy", &seeds, |path| {
        verdict(
            GraspGroupSource::from_file(path),
            &["grasps.npy"],
            valid_grasps,
        )
    });
}

fn valid_arm(arm: &ArmModel) -> Result<(), String> {
    finite_pose(&arm.t_flange_tcp, "tcp")?;
    if arm.dof() == 0 || arm.home.len() != arm.dof() {
        return Err(format!("{} joints, home {:?}", arm.dof(), arm.home));
    }
    let limits = arm
        .joints
        .iter()
        .flat_map(|j| [j.lower, j.upper, j.max_velocity]);
    if !limits
        .chain(arm.home.iter().copied())
        .chain(arm.gripper_width)
        .all(f64::is_finite)
    {
        return Err(format!(
            "a non-finite limit, home or gripper width: {arm:?}"
        ));
    }
    Ok(())
}

#[test]
fn fuzz_arm() {
    let seeds = [
        crate_file("arms/franka_panda.json"),
        crate_file("arms/widowx_250s.json"),
    ];
    fuzz_file("fuzz_arm", "arm.json", &seeds, |path| {
        verdict(ArmModel::from_file(path), &["arm.json"], valid_arm)
    });
}
