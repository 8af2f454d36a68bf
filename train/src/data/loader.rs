//! Batches decoded ahead of the training step on a scoped thread (which itself decodes the
//! samples of a batch in parallel), so JPEG decoding overlaps the forward/backward pass.

use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::Scope;

use super::batch::{BatchSource, HostBatch, SampleDraw};
use crate::config::AugmentConfig;

/// Starts producing the batches of `plan` in order; at most `prefetch` wait in the channel.
/// The thread stops early when the receiver is dropped.
pub fn spawn<'scope, 'env>(
    scope: &'scope Scope<'scope, 'env>,
    source: &'env BatchSource<'env>,
    augment: &'env AugmentConfig,
    plan: Vec<Vec<SampleDraw>>,
    prefetch: usize,
) -> Receiver<HostBatch> {
    let (tx, rx) = sync_channel(prefetch.max(1));
    scope.spawn(move || {
        for draws in plan {
            if tx.send(source.build(&draws, augment)).is_err() {
                break;
            }
        }
    });
    rx
}
