//! [`ActNetwork`]: the ACT module plus, when its trunk uses frozen batch norm, the folded
//! channels-last trunk and image projection that replace burn's convolutions at inference,
//! and, under a packed ISA (AVX-512, AVX2, NEON), the packed transformer and action head
//! ([`super::transformer`]). Whatever cannot be replaced runs the module's own code.

use std::ops::Deref;

use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use zm_model::act::Act;
use zm_model::act::position::sinusoid_2d_tensor;
use zm_model::act::transformer::DecoderContext;

use super::conv::{FoldedConv, Nhwc, fold, recycle};
use super::transformer::{FastTransformer, TransformerInputs};
use super::trunk::FastResNet;
use crate::error::InferError;

#[derive(Debug, Clone)]
struct FastTokens {
    trunk: FastResNet,
    /// `encoder_img_feat_input_proj` (1×1, 512 → d, with bias).
    proj: FoldedConv,
}

/// An ACT network for inference.
#[derive(Debug, Clone)]
pub struct ActNetwork {
    model: Act,
    fast: Option<FastTokens>,
    transformer: Option<FastTransformer>,
}

impl Deref for ActNetwork {
    type Target = Act;

    fn deref(&self) -> &Act {
        &self.model
    }
}

impl ActNetwork {
    /// Wrap `model`, folding its trunk when it can be (frozen batch norm); otherwise the
    /// module's own forward runs.
    pub fn new(model: Act) -> Self {
        // The folded kernels are CPU code on host memory: a network on a GPU keeps burn's ops.
        let on_cpu = model.devices().first().is_some_and(zm_model::ops::on_flex);
        if !on_cpu {
            return Self::reference(model);
        }
        let fast = FastResNet::new(&model.backbone).ok().and_then(|trunk| {
            let proj = fold(&model.encoder_img_feat_input_proj, None).ok()?;
            Some(FastTokens { trunk, proj })
        });
        let transformer = FastTransformer::new(&model);
        Self {
            model,
            fast,
            transformer,
        }
    }

    /// Wrap `model` without folding: burn's own convolutions (the reference the fast trunk is
    /// checked and timed against).
    pub fn reference(model: Act) -> Self {
        Self {
            model,
            fast: None,
            transformer: None,
        }
    }

    /// The burn module.
    pub fn model(&self) -> &Act {
        &self.model
    }

    /// Whether the folded trunk is in use.
    pub fn is_fast(&self) -> bool {
        self.fast.is_some()
    }

    /// Whether the packed transformer is in use (post-norm ReLU ACT under a packed ISA).
    pub fn has_fast_transformer(&self) -> bool {
        self.transformer.is_some()
    }

    /// Inference with z = 0: `[B, chunk, action_dim]`, through the folded trunk when there is
    /// one (the caller has checked the shapes, see `Network::check`).
    pub fn forward_inference(
        &self,
        images: Tensor<5>,
        state: Option<Tensor<2>>,
    ) -> Result<Tensor<3>, InferError> {
        let Some(fast) = &self.fast else {
            return Ok(self
                .model
                .forward_inference(zm_model::act::ActObservation { state, images }));
        };
        let [b, n_cam, c, h, w] = images.dims();
        let device = images.device();
        let host = images
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| InferError::Usage(format!("images are not f32: {e:?}")))?;
        let input = Nhwc::from_nchw(&host, b * n_cam, c, h, w);
        let feats = fast.trunk.forward(&input);
        recycle(input.data);
        let tokens = fast.proj.forward(&feats, None, false);
        recycle(feats.data);
        let (fh, fw, d) = (tokens.h, tokens.w, tokens.c);
        // Channels-last rows are (image, y, x): exactly ACT's camera-major pixel-token order.
        let pixels = Tensor::<3>::from_data(
            TensorData::new(tokens.data, [b, n_cam * fh * fw, d]),
            &device,
        );
        let pixel_pos = sinusoid_2d_tensor(fh, fw, d, &device).repeat_dim(1, n_cam);
        Ok(self.decode_tokens(pixels, pixel_pos, state))
    }

    /// ACT's `encoder_inputs` → encoder → decoder → head, from the pixel tokens on.
    fn decode_tokens(
        &self,
        pixels: Tensor<3>,
        pixel_pos: Tensor<3>,
        state: Option<Tensor<2>>,
    ) -> Tensor<3> {
        let m = &self.model;
        let c = m.config();
        let b = pixels.dims()[0];
        let device = pixels.device();
        let d = c.dim_model;
        let latent = Tensor::<2>::zeros([b, c.latent_dim], &device);
        let mut tokens: Vec<Tensor<3>> =
            vec![m.encoder_latent_input_proj.forward(latent).unsqueeze_dim(1)];
        if let (Some(proj), Some(state)) = (&m.encoder_robot_state_input_proj, state) {
            tokens.push(proj.forward(state).unsqueeze_dim(1));
        }
        let n_1d = tokens.len();
        tokens.push(pixels);
        let pos_1d = m
            .encoder_1d_feature_pos_embed
            .weight
            .val()
            .reshape([1, n_1d, d]);
        let pos = Tensor::cat(vec![pos_1d, pixel_pos], 1);
        let query_pos = m
            .decoder_pos_embed
            .weight
            .val()
            .reshape([1, c.chunk_size, d]);
        if let Some(fast) = &self.transformer {
            let host = |t: Tensor<3>| t.into_data().try_into_vec::<f32>().ok();
            if let (Some(tokens), Some(positions), Some(query_positions)) = (
                host(Tensor::cat(tokens.clone(), 1)),
                host(pos.clone()),
                host(query_pos.clone()),
            ) {
                let actions = fast.forward(TransformerInputs {
                    tokens,
                    positions: &positions,
                    query_positions: &query_positions,
                    batch: b,
                });
                return Tensor::from_data(
                    TensorData::new(actions, [b, c.chunk_size, c.action_dim]),
                    &device,
                );
            }
        }
        let memory = m.encoder.forward(Tensor::cat(tokens, 1), Some(&pos), None);
        let ctx = DecoderContext {
            memory: &memory,
            memory_pos: &pos,
            query_pos: &query_pos,
        };
        let queries = Tensor::zeros([b, c.chunk_size, d], &device);
        m.action_head.forward(m.decoder.forward(queries, &ctx))
    }
}
