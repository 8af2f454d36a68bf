//! ACT, the Action Chunking Transformer with its CVAE, exactly as LeRobot 0.4.4 builds it.
//!
//! The network works in normalized space: images ImageNet-normalized
//! ([`crate::resnet::imagenet_normalize`], an explicit step the caller runs, as LeRobot's
//! processor does), state and actions z-scored by the caller.

pub mod attention;
pub mod config;
pub mod cvae;
pub mod init;
pub mod loss;
pub mod model;
pub mod position;
pub mod transformer;

pub use config::{ActConfig, ActConfigError, FeedForwardActivation};
pub use cvae::{CvaeEncoder, LatentParams};
pub use loss::{ActLoss, act_loss};
pub use model::{Act, ActInputError, ActObservation, ActOutput};
