//! ResNet-18 with frozen batch norm (ACT's trunk) on [`FoldedConv`]s, channels-last from the
//! stem to layer4. Built once from the loaded burn module; its output is checked against the
//! module's own forward in the tests.

use zm_model::resnet::{BasicBlock, FrozenBatchNorm2d, Norm2d, ResNet18};

use super::conv::{FoldedConv, Nhwc, fold, max_pool_3x3_s2, recycle};
use crate::error::InferError;

#[derive(Debug, Clone)]
struct Block {
    conv1: FoldedConv,
    conv2: FoldedConv,
    downsample: Option<FoldedConv>,
}

/// The folded trunk.
#[derive(Debug, Clone)]
pub struct FastResNet {
    stem: FoldedConv,
    blocks: Vec<Block>,
}

fn affine(bn: &FrozenBatchNorm2d) -> Result<(Vec<f32>, Vec<f32>), InferError> {
    let (scale, shift) = bn.folded();
    let v = |t: burn::tensor::Tensor<1>| {
        t.into_data()
            .try_into_vec::<f32>()
            .map_err(|e| InferError::Usage(format!("norm is not f32: {e:?}")))
    };
    Ok((v(scale)?, v(shift)?))
}

fn frozen(norm: &Norm2d) -> Result<&FrozenBatchNorm2d, InferError> {
    match norm {
        Norm2d::Frozen(bn) => Ok(bn),
        Norm2d::Group(_) => Err(InferError::Usage(
            "the fast trunk folds frozen batch norm only (not GroupNorm)".into(),
        )),
    }
}

fn block(b: &BasicBlock) -> Result<Block, InferError> {
    Ok(Block {
        conv1: fold(&b.conv1, Some(affine(frozen(&b.bn1)?)?))?,
        conv2: fold(&b.conv2, Some(affine(frozen(&b.bn2)?)?))?,
        downsample: match &b.downsample {
            Some(d) => Some(fold(&d.conv, Some(affine(frozen(&d.norm)?)?))?),
            None => None,
        },
    })
}

impl FastResNet {
    /// Fold `net` (frozen batch norm everywhere), or explain why it cannot be.
    pub fn new(net: &ResNet18) -> Result<Self, InferError> {
        let stem = fold(&net.conv1, Some(affine(frozen(&net.bn1)?)?))?;
        let blocks = [&net.layer1, &net.layer2, &net.layer3, &net.layer4]
            .into_iter()
            .flatten()
            .map(block)
            .collect::<Result<_, _>>()?;
        Ok(Self { stem, blocks })
    }

    /// Normalized images (channels-last) → layer4 features (channels-last).
    pub fn forward(&self, images: &Nhwc) -> Nhwc {
        let stem = self.stem.forward(images, None, true);
        let mut x = max_pool_3x3_s2(&stem);
        recycle(stem.data);
        for b in &self.blocks {
            let skip = b.downsample.as_ref().map(|d| d.forward(&x, None, false));
            let y = b.conv1.forward(&x, None, true);
            let out = b
                .conv2
                .forward(&y, Some(&skip.as_ref().unwrap_or(&x).data), true);
            recycle(y.data);
            if let Some(s) = skip {
                recycle(s.data);
            }
            recycle(std::mem::replace(&mut x, out).data);
        }
        x
    }
}
