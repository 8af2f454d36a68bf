//! ResNet's stem max-pool on channels-last activations.

use rayon::prelude::*;

use crate::buffers::take;
use crate::nhwc::Nhwc;

/// 3×3 stride-2 max-pool with padding 1 (padding never wins), as ResNet's.
pub fn max_pool_3x3_s2<D: std::ops::Deref<Target = [f32]>>(x: &Nhwc<D>) -> Nhwc {
    let x = &x.view();
    let (ho, wo, c) = ((x.h + 2 - 3) / 2 + 1, (x.w + 2 - 3) / 2 + 1, x.c);
    let mut out = take(x.n * ho * wo * c);
    out.fill(f32::NEG_INFINITY);
    out.par_chunks_mut(wo * c)
        .enumerate()
        .for_each(|(row, dst)| {
            let (img, oy) = (row / ho, row % ho);
            for ky in 0..3 {
                let iy = (2 * oy + ky) as isize - 1;
                if iy < 0 || iy >= x.h as isize {
                    continue;
                }
                let src_row = &x.data[(img * x.h + iy as usize) * x.w * c..][..x.w * c];
                for ox in 0..wo {
                    let d = &mut dst[ox * c..(ox + 1) * c];
                    for kx in 0..3 {
                        let ix = (2 * ox + kx) as isize - 1;
                        if ix < 0 || ix >= x.w as isize {
                            continue;
                        }
                        let s = &src_row[ix as usize * c..(ix as usize + 1) * c];
                        for (o, v) in d.iter_mut().zip(s) {
                            *o = o.max(*v);
                        }
                    }
                }
            }
        });
    Nhwc {
        data: out,
        n: x.n,
        h: ho,
        w: wo,
        c,
    }
}
