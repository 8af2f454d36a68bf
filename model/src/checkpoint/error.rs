//! The one error type of saving and loading checkpoints.

use alloc::string::String;
#[cfg(feature = "std")]
use std::path::PathBuf;

use zm_core::action::ActionRepr;

use super::FORMAT_VERSION;

/// What can go wrong saving or loading a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file system operation failed.
    #[cfg(feature = "std")]
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `config.json` did not parse (includes an unknown `arch` or representation).
    #[error("{path}: {source}")]
    Json {
        /// The file (a path, or what names bytes held in memory).
        path: String,
        /// The cause.
        source: serde_json::Error,
    },
    /// Written by a different format version.
    #[error("checkpoint format_version {found}, this build reads {FORMAT_VERSION}")]
    Version {
        /// The file's version.
        found: u32,
    },
    /// A different network than asked for.
    #[error("checkpoint holds a `{found}` policy, expected `{expected}`")]
    WrongArch {
        /// Asked for.
        expected: &'static str,
        /// In the file.
        found: &'static str,
    },
    /// A different action representation than asked for.
    #[error("checkpoint actions are {found:?}, expected {expected:?}")]
    WrongRepresentation {
        /// Asked for.
        expected: ActionRepr,
        /// In the file.
        found: ActionRepr,
    },
    /// Normalization statistics that do not fit the model.
    #[error("normalization statistics of `{feature}`: {why}")]
    Stats {
        /// `state` or `action`.
        feature: String,
        /// What is wrong.
        why: String,
    },
    /// The model config cannot build a network.
    #[error("model config: {0}")]
    Model(String),
    /// A version, statistics or model-config refusal, with the file it came from.
    #[error("{path}: {source}")]
    InFile {
        /// The `config.json` (a path, or what names bytes held in memory).
        path: String,
        /// The refusal.
        source: alloc::boxed::Box<CheckpointError>,
    },
    /// `model.bpk` is unreadable or truncated, or its tensors do not match the model
    /// (missing, unused, or wrongly shaped).
    #[error("{path}: {message}")]
    Weights {
        /// The weights file (a path, or what names bytes held in memory).
        path: String,
        /// burn's message, naming the tensors.
        message: String,
    },
}

impl CheckpointError {
    /// The refusal with `path` attached, for the variants that carry no path of their own.
    pub fn in_file(self, path: &str) -> Self {
        match self {
            e @ (Self::Version { .. } | Self::Stats { .. } | Self::Model(_)) => Self::InFile {
                path: path.into(),
                source: alloc::boxed::Box::new(e),
            },
            e => e,
        }
    }

    /// The refusal itself, without the file [`CheckpointError::InFile`] wraps it in.
    pub fn root(&self) -> &Self {
        match self {
            Self::InFile { source, .. } => source.root(),
            e => e,
        }
    }
}
