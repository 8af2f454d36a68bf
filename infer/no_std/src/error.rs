//! What the bare-metal inference refuses.

use alloc::string::String;

use zm_model::checkpoint::CheckpointError;

/// A refused checkpoint or input.
#[derive(Debug, thiserror::Error)]
pub enum BareError {
    /// The baked config or weights do not make a network.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A frame that is not the training size, or whose byte count does not fit its size.
    #[error(
        "{name} frame: {width}×{height} with {bytes} bytes, the policy takes {want_width}×{want_height} RGB ({} bytes)",
        3 * want_width * want_height
    )]
    Image {
        /// `current` or `goal`.
        name: &'static str,
        /// Given columns.
        width: usize,
        /// Given rows.
        height: usize,
        /// Given byte count.
        bytes: usize,
        /// Training columns.
        want_width: usize,
        /// Training rows.
        want_height: usize,
    },
    /// An input the network cannot take (names the shapes).
    #[error("{0}")]
    Input(String),
    /// The network produced a NaN or infinity (value `index` of its output).
    #[error("the network's output value {index} is not finite")]
    NonFinite {
        /// Row-major index into `steps × action_dim`.
        index: usize,
    },
}
