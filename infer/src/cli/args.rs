//! Parsers of the comma-separated values of the command line.

use nalgebra::{Translation3, Vector3};
use zm_core::pose::{Pose, from_euler_xyz, from_rotation_vector};

fn numbers<const N: usize>(text: &str, what: &str) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{what} `{text}`: {e}"))?;
    let values: [f64; N] = values
        .try_into()
        .map_err(|v: Vec<f64>| format!("{what} `{text}`: {} values, expected {N}", v.len()))?;
    if values.iter().any(|v| !v.is_finite()) {
        return Err(format!("{what} `{text}`: values must be finite"));
    }
    Ok(values)
}

/// `x,y,z,a,b,c`: six finite numbers.
pub fn pose_values(text: &str) -> Result<[f64; 6], String> {
    numbers::<6>(text, "pose")
}

/// Position in metres and, in radians, a rotation vector or (with `euler`) extrinsic xyz Euler
/// angles (the official ZeroMimic qpos, as `expected_qpos.json` lists it).
pub fn pose(values: [f64; 6], euler: bool) -> Pose {
    let [x, y, z, a, b, c] = values;
    let rotation = if euler {
        from_euler_xyz([a, b, c])
    } else {
        from_rotation_vector(Vector3::new(a, b, c))
    };
    Pose::from_parts(Translation3::new(x, y, z), rotation)
}

/// `fx,fy,cx,cy` in pixels of the image they are given for.
pub fn intrinsics(text: &str) -> Result<[f64; 4], String> {
    let v = numbers::<4>(text, "intrinsics")?;
    if v[0] <= 0.0 || v[1] <= 0.0 {
        return Err(format!(
            "intrinsics `{text}`: focal lengths must be positive"
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_refuses() {
        let p = pose(pose_values("0.1, 0, 0.5, 0, 0, 1.5").unwrap(), false);
        assert!((p.rotation.angle() - 1.5).abs() < 1e-12);
        let e = pose(pose_values("0,0,0,0,0,1.5").unwrap(), true);
        assert!((e.rotation.angle() - 1.5).abs() < 1e-12);
        assert!(pose_values("1,2,3").is_err());
        assert!(pose_values("1,2,3,4,5,nan").is_err());
        assert!(intrinsics("500,500,228,128").is_ok());
        assert!(intrinsics("0,500,228,128").is_err());
    }
}
