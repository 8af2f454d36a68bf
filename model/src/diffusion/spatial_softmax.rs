//! SpatialSoftmax (Finn et al.; robomimic's port as in LeRobot): a 1×1 conv to K keypoint maps,
//! a softmax over each map's H·W positions, and the expected (x, y) under it.

use alloc::vec;
use alloc::vec::Vec;

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

/// `np.linspace(start, stop, num)` in f64 with numpy's rounding: `i · step + start`, the last
/// element forced to `stop`.
pub fn numpy_linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    if num <= 1 {
        return vec![start; num];
    }
    let div = (num - 1) as f64;
    let step = (stop - start) / div;
    let mut y: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    y[num - 1] = stop;
    y
}

/// LeRobot's `pos_grid` buffer, `[H·W, 2]` row-major: row `i·W + j` is
/// `(linspace(-1,1,W)[j], linspace(-1,1,H)[i])`, built in f64 then cast to f32 (as
/// `np.meshgrid` + `torch.from_numpy(..).float()`).
pub fn pos_grid_values(height: usize, width: usize) -> Vec<f32> {
    let xs = numpy_linspace(-1.0, 1.0, width);
    let ys = numpy_linspace(-1.0, 1.0, height);
    let mut out = Vec::with_capacity(height * width * 2);
    for y in &ys {
        for x in &xs {
            out.push(*x as f32);
            out.push(*y as f32);
        }
    }
    out
}

/// SpatialSoftmax over a `[B, C, H, W]` feature map of fixed `H × W`.
#[derive(Module, Debug)]
pub struct SpatialSoftmax {
    /// `pool.nets`: the 1×1 conv from C channels to K keypoint maps.
    pub nets: Conv2d,
    /// `pool.pos_grid`: `[H·W, 2]`, a fixed function of `H, W` (not a parameter).
    pub pos_grid: Tensor<2>,
    /// K.
    pub num_keypoints: usize,
    /// `[H, W]` of the feature map it was built for.
    pub feature_hw: [usize; 2],
}

impl SpatialSoftmax {
    /// A fresh layer for `channels × height × width` feature maps and `num_keypoints` outputs.
    pub fn new(
        channels: usize,
        [height, width]: [usize; 2],
        num_keypoints: usize,
        device: &Device,
    ) -> Self {
        let grid = pos_grid_values(height, width);
        Self {
            nets: Conv2dConfig::new([channels, num_keypoints], [1, 1]).init(device),
            pos_grid: Tensor::from_data(TensorData::new(grid, [height * width, 2]), device),
            num_keypoints,
            feature_hw: [height, width],
        }
    }

    /// `[B, C, H, W]` → keypoints `[B, K, 2]` in `[-1, 1]²`, columns (x, y).
    pub fn forward(&self, features: Tensor<4>) -> Tensor<3> {
        let [batch, _, h, w] = features.dims();
        let k = self.num_keypoints;
        let maps = self.nets.forward(features).reshape([batch * k, h * w]);
        let attention = softmax(maps, 1);
        attention
            .matmul(self.pos_grid.clone())
            .reshape([batch, k, 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_numpy_meshgrid_layout() {
        let g = pos_grid_values(2, 3);
        // rows: (x, y) for y = -1 then y = 1, x = -1, 0, 1.
        assert_eq!(g, vec![-1., -1., 0., -1., 1., -1., -1., 1., 0., 1., 1., 1.]);
        let lin = numpy_linspace(-1.0, 1.0, 15);
        assert_eq!(lin[0], -1.0);
        assert_eq!(lin[14], 1.0);
        assert!((lin[7]).abs() < 1e-15);
    }

    #[test]
    fn peaked_map_gives_its_coordinates() {
        let device = Device::flex();
        let mut layer = SpatialSoftmax::new(1, [2, 3], 1, &device);
        // Identity 1×1 conv without bias shift.
        layer.nets.weight = burn::module::Param::from_tensor(Tensor::ones([1, 1, 1, 1], &device));
        layer.nets.bias = Some(burn::module::Param::from_tensor(Tensor::zeros(
            [1],
            &device,
        )));
        let mut map = vec![-1e4f32; 6];
        map[5] = 0.0; // row 1, column 2: (x, y) = (1, 1)
        let x = Tensor::<4>::from_data(TensorData::new(map, [1, 1, 2, 3]), &device);
        let out = layer.forward(x).into_data().try_to_vec::<f32>().unwrap();
        assert!(
            (out[0] - 1.0).abs() < 1e-6 && (out[1] - 1.0).abs() < 1e-6,
            "{out:?}"
        );
    }
}
