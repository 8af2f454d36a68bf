//! ResNet's stem max-pool on channels-last activations, and its gradient.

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

/// The gradient of [`max_pool_3x3_s2`]: each output's gradient goes to the first cell of its
/// window (row by row) that holds the window's maximum, `x` being the pool's input and `y` its
/// output.
pub fn max_pool_3x3_s2_grad<D, E, G>(x: &Nhwc<D>, y: &Nhwc<E>, dy: &Nhwc<G>) -> Nhwc
where
    D: std::ops::Deref<Target = [f32]>,
    E: std::ops::Deref<Target = [f32]>,
    G: std::ops::Deref<Target = [f32]>,
{
    let (x, y, dy) = (&x.view(), &y.view(), &dy.view());
    let pooled = |side: usize| (side + 2 - 3) / 2 + 1;
    assert_eq!(
        (y.n, y.h, y.w, y.c),
        (x.n, pooled(x.h), pooled(x.w), x.c),
        "pool input and output sizes"
    );
    assert_eq!(
        y.data.len(),
        dy.data.len(),
        "pool output and gradient sizes"
    );
    let c = x.c;
    let mut dx = take(x.data.len());
    // One image per task: windows overlap across output rows, never across images.
    dx.par_chunks_mut(x.h * x.w * c)
        .enumerate()
        .for_each(|(img, dst)| {
            dst.fill(0.0);
            let image = &x.data[img * x.h * x.w * c..][..x.h * x.w * c];
            // Per channel, whether this window's maximum is still to be found.
            let mut pending = vec![false; c];
            for oy in 0..y.h {
                for ox in 0..y.w {
                    let at = ((img * y.h + oy) * y.w + ox) * c;
                    let (max, grad) = (&y.data[at..at + c], &dy.data[at..at + c]);
                    pending.fill(true);
                    for (iy, ix) in window(oy, ox, (x.h, x.w)) {
                        let cell = (iy * x.w + ix) * c;
                        let (values, sink) = (&image[cell..cell + c], &mut dst[cell..cell + c]);
                        // Branch-free over the channels, so that the loop vectorizes.
                        for ((((s, &v), &m), &g), p) in sink
                            .iter_mut()
                            .zip(values)
                            .zip(max)
                            .zip(grad)
                            .zip(&mut pending)
                        {
                            let hit = *p & (v == m);
                            *s += if hit { g } else { 0.0 };
                            *p &= !hit;
                        }
                    }
                }
            }
        });
    x.with_data(dx)
}

/// The input cells of output `(oy, ox)`'s 3×3 stride-2 padding-1 window inside an `h × w`
/// image, row by row.
fn window(oy: usize, ox: usize, (h, w): (usize, usize)) -> impl Iterator<Item = (usize, usize)> {
    let rows = (2 * oy).saturating_sub(1)..(2 * oy + 2).min(h);
    rows.flat_map(move |iy| {
        ((2 * ox).saturating_sub(1)..(2 * ox + 2).min(w)).map(move |ix| (iy, ix))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gradient_goes_to_each_window_maximum() {
        let (n, h, w, c) = (2, 7, 6, 3);
        // Distinct values, so every window has one maximum.
        let data: Vec<f32> = (0..n * h * w * c)
            .map(|i| ((i * 7919) % 1009) as f32)
            .collect();
        let x = Nhwc { data, n, h, w, c };
        let y = max_pool_3x3_s2(&x);
        let dy = y.with_data(
            (0..y.data.len())
                .map(|i| 1.0 + i as f32)
                .collect::<Vec<_>>(),
        );
        let dx = max_pool_3x3_s2_grad(&x, &y, &dy);
        // Σ dx·x = Σ dy·y when each gradient lands on its window's maximum.
        let lhs: f64 = dx
            .data
            .iter()
            .zip(&x.data)
            .map(|(a, b)| f64::from(a * b))
            .sum();
        let rhs: f64 = dy
            .data
            .iter()
            .zip(&y.data)
            .map(|(a, b)| f64::from(a * b))
            .sum();
        assert_eq!(lhs, rhs);
        let total: f32 = dy.data.iter().sum();
        assert_eq!(dx.data.iter().sum::<f32>(), total);
    }
}
