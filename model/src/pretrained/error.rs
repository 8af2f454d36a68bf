//! What can go wrong while loading trunk weights from a file.

use std::path::PathBuf;

/// A weights file that could not be read, or that does not fit the trunk.
#[derive(Debug, thiserror::Error)]
pub enum TrunkWeightsError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is neither a PyTorch `.pth` nor a safetensors file, or it is malformed.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the reader found.
        message: String,
    },
    /// Keys that do not fit the trunk; every problem is listed, not only the first.
    #[error(
        "{path}: the weights do not fit a ResNet-18 trunk:{}{}{}{}",
        list("missing keys", .missing),
        list("keys the trunk does not have", .extra),
        list("wrong shapes", .wrong_shape),
        list("not finite or not floating point", .bad_values)
    )]
    Keys {
        /// The file.
        path: PathBuf,
        /// torchvision keys of trunk parameters the file does not fill.
        missing: Vec<String>,
        /// File keys that are not torchvision ResNet-18 trunk keys.
        extra: Vec<String>,
        /// `key: file shape, trunk shape` for each mismatch.
        wrong_shape: Vec<String>,
        /// Keys holding NaN or infinite values, or integers where weights belong.
        bad_values: Vec<String>,
    },
    /// The trunk refused tensors that passed every check above (a bug, not a bad file).
    #[error("{path}: applying the weights failed: {message}")]
    Apply {
        /// The file.
        path: PathBuf,
        /// The module's message.
        message: String,
    },
}

fn list(what: &str, keys: &[String]) -> String {
    if keys.is_empty() {
        String::new()
    } else {
        format!("\n  {n} {what}: {}", keys.join(", "), n = keys.len())
    }
}
