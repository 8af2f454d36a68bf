//! `--device cpu|wgpu|cuda` of `zm-train` and `zm-infer`: burn's flex CPU backend, or a GPU
//! backend when the binary was built with its feature (`wgpu`, `cuda`) and the machine has the
//! device.

use burn::tensor::Device;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// burn's flex backend (pure Rust, SIMD + rayon).
    #[default]
    Cpu,
    Wgpu,
    Cuda,
}

impl std::str::FromStr for DeviceChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "cpu" | "flex" => Ok(DeviceChoice::Cpu),
            "wgpu" => Ok(DeviceChoice::Wgpu),
            "cuda" => Ok(DeviceChoice::Cuda),
            other => Err(format!(
                "unknown device '{other}' (expected cpu, wgpu or cuda)"
            )),
        }
    }
}

impl std::fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DeviceChoice::Cpu => "cpu",
            DeviceChoice::Wgpu => "wgpu",
            DeviceChoice::Cuda => "cuda",
        })
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DeviceError {
    #[error(
        "--device {0}: this binary was built without the `{0}` feature (rebuild it with `cargo build --release -p zm-train -p zm-infer --features {0}`)"
    )]
    NotCompiled(DeviceChoice),
    #[error("--device {0}: no {0} device is available on this machine")]
    Unavailable(DeviceChoice),
}

/// The plain (non-autodiff) device for `choice`.
pub fn open(choice: DeviceChoice) -> Result<Device, DeviceError> {
    match choice {
        DeviceChoice::Cpu => Ok(Device::flex()),
        DeviceChoice::Wgpu => wgpu(),
        DeviceChoice::Cuda => cuda(),
    }
}

/// Enumerating a GPU runtime without its driver can panic inside the runtime; that is "not
/// available", not a crash.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn first_of(kind: burn::tensor::DeviceType, choice: DeviceChoice) -> Result<Device, DeviceError> {
    let found = std::panic::catch_unwind(|| Device::enumerate(kind).into_iter().next());
    match found {
        Ok(Some(device)) => Ok(device),
        _ => Err(DeviceError::Unavailable(choice)),
    }
}

#[cfg(feature = "wgpu")]
fn wgpu() -> Result<Device, DeviceError> {
    first_of(burn::tensor::DeviceType::Wgpu, DeviceChoice::Wgpu)
}

#[cfg(not(feature = "wgpu"))]
fn wgpu() -> Result<Device, DeviceError> {
    Err(DeviceError::NotCompiled(DeviceChoice::Wgpu))
}

#[cfg(feature = "cuda")]
fn cuda() -> Result<Device, DeviceError> {
    first_of(burn::tensor::DeviceType::Cuda, DeviceChoice::Cuda)
}

#[cfg(not(feature = "cuda"))]
fn cuda() -> Result<Device, DeviceError> {
    Err(DeviceError::NotCompiled(DeviceChoice::Cuda))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_always_opens_and_names_parse() {
        assert!(open(DeviceChoice::Cpu).is_ok());
        assert_eq!("CUDA".parse::<DeviceChoice>(), Ok(DeviceChoice::Cuda));
        assert!("tpu".parse::<DeviceChoice>().is_err());
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_backend_not_compiled_in_says_so() {
        let e = open(DeviceChoice::Cuda).unwrap_err().to_string();
        assert!(e.contains("without the `cuda` feature"), "{e}");
    }
}
