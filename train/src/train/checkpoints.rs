//! Writing checkpoints: the network they hold (the EMA for DP), their metadata, and the
//! resumable `checkpoints/last` with the optimizer and training state.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use zm_model::checkpoint::{CheckpointMeta, ImageSize, Network};

use super::{BACKBONE_WEIGHTS_KEY, Session, TrainError, Trainer};
use crate::checkpoint::{self as ckpt, CHECKPOINTS_DIR, LAST, Resumable};
use crate::policy::Net;

impl Session<'_> {
    /// The network validation and checkpoints use: the EMA for DP, the weights for ACT.
    pub(super) fn eval_net(&self, t: &Trainer) -> Result<Net, TrainError> {
        match (&t.net, &t.ema) {
            (Some(Net::Diffusion(_)), Some(ema)) => Ok(Net::Diffusion(ema.shadow().clone())),
            (Some(net), _) => Ok(net.valid()),
            (None, _) => Err(TrainError::Model("internal: the network is missing".into())),
        }
    }

    fn meta(&self, t: &Trainer) -> CheckpointMeta {
        let (w, h) = self.shape.image;
        let mut metadata = std::collections::BTreeMap::new();
        let s = &t.state;
        metadata.insert("skill".into(), serde_json::json!(self.data.manifest.skill));
        metadata.insert(
            "dataset".into(),
            serde_json::json!(self.data.root.display().to_string()),
        );
        metadata.insert("epoch".into(), serde_json::json!(s.history.len()));
        metadata.insert("step".into(), serde_json::json!(s.step));
        metadata.insert("seed".into(), serde_json::json!(self.config.seed));
        metadata.insert("chunk".into(), serde_json::json!(self.data.manifest.chunk));
        metadata.insert(
            "image_normalization".into(),
            serde_json::json!("rgb/255 then ImageNet mean/std"),
        );
        metadata.insert(
            "tool".into(),
            serde_json::json!(concat!("zm-train ", env!("CARGO_PKG_VERSION"))),
        );
        if let Some(source) = &t.backbone_source {
            metadata.insert(BACKBONE_WEIGHTS_KEY.into(), serde_json::json!(source));
        }
        if let Some(v) = s.history.last().and_then(|r| r.val) {
            metadata.insert("val_l1".into(), serde_json::json!(v.l1));
        }
        CheckpointMeta {
            format_version: zm_model::checkpoint::FORMAT_VERSION,
            network: self.policy.clone(),
            action_representation: self.data.manifest.action_repr,
            normalization: self.data.normalizer.normalization(),
            image_size: ImageSize {
                height: h as usize,
                width: w as usize,
            },
            metadata,
        }
    }

    pub(super) fn save_policy(&self, t: &Trainer, dir: &Path) -> Result<(), TrainError> {
        let policy = self.eval_net(t)?.into_network();
        ckpt::save(dir, &self.meta(t), &policy, None)?;
        Ok(())
    }

    pub(super) fn save_last(&self, t: &mut Trainer) -> Result<(), TrainError> {
        let policy = self.eval_net(t)?.into_network();
        let raw = match &t.net {
            Some(Net::Diffusion(m)) => Some(m),
            _ => None,
        };
        let dir = self.out.join(CHECKPOINTS_DIR).join(LAST);
        ckpt::save(
            &dir,
            &self.meta(t),
            &policy,
            Some(Resumable {
                state: &t.state,
                optimizer: &t.optimizer,
                raw,
            }),
        )?;
        t.last_save = Instant::now();
        Ok(())
    }
}

impl Net {
    pub fn into_network(self) -> Network {
        match self {
            Net::Act(m) => Network::Act(Box::new(m)),
            Net::Diffusion(m) => Network::Diffusion(Box::new(m)),
        }
    }
}
