//! [`InferError`]: everything that can go wrong between a checkpoint directory and a chunk.

use std::path::PathBuf;

use zm_model::checkpoint::CheckpointError;
use zm_model::lerobot::LerobotImportError;

/// What can go wrong loading a policy or running it.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The directory holds neither checkpoint format.
    #[error("{dir}: not a checkpoint directory ({why})")]
    NotACheckpoint {
        /// The directory.
        dir: PathBuf,
        /// What was looked for.
        why: String,
    },
    /// The project's own checkpoint failed to load (version, arch, shapes, truncated weights).
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    /// `--device` names a backend this build lacks, or a device the machine does not have.
    #[error(transparent)]
    Device(#[from] zm_model::device::DeviceError),
    /// A LeRobot checkpoint failed to import (config, keys, shapes, truncated safetensors).
    #[error("LeRobot checkpoint: {0}")]
    Lerobot(#[from] LerobotImportError),
    /// The checkpoint holds another network than the caller asked for.
    #[error("checkpoint holds a `{found}` policy, expected `{expected}`")]
    WrongArch {
        /// Asked for.
        expected: &'static str,
        /// In the checkpoint.
        found: &'static str,
    },
    /// A LeRobot checkpoint without the statistics this crate needs to (de)normalize.
    #[error("{dir}: {why}")]
    MissingStats {
        /// The checkpoint directory.
        dir: PathBuf,
        /// What is missing and how to supply it.
        why: String,
    },
    /// A LeRobot checkpoint, which does not record how its actions are represented, loaded
    /// without being told: decoding with a guessed representation would give wrong poses.
    #[error(
        "{dir}: a LeRobot checkpoint does not record how its actions are represented; pass \
         `--repr NAME` (LoadOptions::representation), e.g. `--repr relT+relO`, or write \
         {sidecar} into the checkpoint directory, e.g. {{\"action_representation\": \"relT+relO\"}} \
         (names: relT+relO, absT+absO, absT+relO, relT+absO, zeromimic-euler)",
        sidecar = crate::repr_sidecar::SIDECAR_FILE
    )]
    MissingRepresentation {
        /// The checkpoint directory.
        dir: PathBuf,
    },
    /// The representation sidecar of a LeRobot checkpoint is unreadable, or names another
    /// representation than the caller asked for.
    #[error("{path}: {why}")]
    RepresentationSidecar {
        /// The sidecar file.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
    /// Something in a batch file is refused: the file, and the error about one of its tensors.
    #[error("{path}: {source}")]
    Batch {
        /// The batch file.
        path: PathBuf,
        /// What is wrong (names the tensor).
        source: Box<InferError>,
    },
    /// A batch tensor's observation-history axis does not hold the policy's `n_obs_steps`.
    #[error(
        "input `{name}` has shape {shape:?}, {steps} observation step(s); the policy takes \
         n_obs_steps = {expected} (expected {layout})"
    )]
    ObservationSteps {
        /// The tensor's key.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// The steps it holds (1 for a layout without the history axis).
        steps: usize,
        /// The policy's `n_obs_steps`.
        expected: usize,
        /// The layouts accepted for this key.
        layout: String,
    },
    /// A named input tensor is absent.
    #[error("input `{0}` is missing")]
    MissingInput(String),
    /// An input tensor has a shape the network cannot take.
    #[error("input `{name}` has shape {shape:?}, expected {expected}")]
    InputShape {
        /// The input's name.
        name: String,
        /// Its shape.
        shape: Vec<usize>,
        /// What was expected.
        expected: String,
    },
    /// An input holds NaN or infinity.
    #[error("input `{0}` holds non-finite values")]
    NonFiniteInput(String),
    /// An image the preprocessing refuses (size, aspect ratio, colour).
    #[error("image `{name}`: {why}")]
    Image {
        /// Which image (`current`, `goal`, or a file name).
        name: String,
        /// Why it is refused.
        why: String,
    },
    /// The pose holds NaN or infinity, or its rotation is not a unit quaternion.
    #[error("pose is not a finite rigid transform: {0}")]
    InvalidPose(String),
    /// The network produced NaN or infinity: never returned as a result.
    #[error("the predicted chunk holds non-finite values (step {step}, component {component})")]
    NonFiniteOutput {
        /// First bad chunk step.
        step: usize,
        /// Its component.
        component: usize,
    },
    /// Writing a safetensors file failed.
    #[error("{path}: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The serializer's message.
        message: String,
    },
    /// A command-line value that does not parse.
    #[error("{0}")]
    Usage(String),
}

impl InferError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io { path, source }
    }
}
