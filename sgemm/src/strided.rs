//! The `gemm` crate's calling convention on top of [`crate::gemm`], so that burn's CPU backend
//! (which calls `gemm::gemm` for every matmul and convolution, forward and backward) runs on
//! this product through the project's patched `gemm` (`vendor/gemm`).

use crate::{Epilogue, Lhs, PackedRhs, Run, gemm, gemm_on_this_thread};

/// Below this many multiply-adds the `gemm` crate keeps the product: packing `B` per call
/// costs more than it saves.
const MIN_MACS: usize = 1 << 15;

/// A strided single-precision product in the `gemm` crate's terms:
/// `dst = alpha·dst + beta·lhs·rhs` (`dst = beta·lhs·rhs` unless `read_dst`), `m × n` from
/// `m × k` and `k × n`, every matrix given by its start and its column and row strides.
#[derive(Debug, Clone, Copy)]
pub struct Strided {
    /// Rows of `dst`.
    pub m: usize,
    /// Columns of `dst`.
    pub n: usize,
    /// The shared dimension.
    pub k: usize,
    /// `dst` and its column and row strides.
    pub dst: (*mut f32, isize, isize),
    /// Whether `dst`'s contents are read (scaled by `alpha`).
    pub read_dst: bool,
    /// `lhs` and its column and row strides.
    pub lhs: (*const f32, isize, isize),
    /// `rhs` and its column and row strides.
    pub rhs: (*const f32, isize, isize),
    /// Weight of `dst`'s old contents.
    pub alpha: f32,
    /// Weight of the product.
    pub beta: f32,
    /// Whether the product may be split across rayon's threads.
    pub parallel: bool,
}

/// Run `p` here when this CPU and these strides suit the packed product; `false` leaves it
/// to the caller (no AVX-512, a small product, negative or overlapping strides).
///
/// # Safety
/// As `gemm::gemm`: every element the strides reach is valid, and `dst` aliases neither
/// operand.
pub unsafe fn gemm_strided(p: Strided) -> bool {
    let Strided {
        mut m,
        mut n,
        k,
        dst: (dst, mut dst_cs, mut dst_rs),
        read_dst,
        lhs: (mut lhs, mut lhs_cs, mut lhs_rs),
        rhs: (mut rhs, mut rhs_cs, mut rhs_rs),
        alpha,
        beta,
        parallel,
    } = p;
    if m == 0 || n == 0 || k == 0 || m.saturating_mul(n).saturating_mul(k) < MIN_MACS {
        return false;
    }
    if dst_cs != 1 {
        // dstᵀ = rhsᵀ·lhsᵀ: the kernel writes rows, so a column-major `dst` is transposed.
        if dst_rs != 1 {
            return false;
        }
        std::mem::swap(&mut m, &mut n);
        std::mem::swap(&mut dst_cs, &mut dst_rs);
        std::mem::swap(&mut lhs, &mut rhs);
        (lhs_cs, lhs_rs, rhs_cs, rhs_rs) = (rhs_rs, rhs_cs, lhs_rs, lhs_cs);
    }
    let (Ok(dst_rs), Ok(lhs_rs), Ok(lhs_cs), Ok(rhs_rs), Ok(rhs_cs)) = (
        usize::try_from(dst_rs),
        usize::try_from(lhs_rs),
        usize::try_from(lhs_cs),
        usize::try_from(rhs_rs),
        usize::try_from(rhs_cs),
    ) else {
        return false;
    };
    if dst_rs < n || m < 2 {
        return false;
    }
    // SAFETY (all reads below): the caller's contract, for the elements the strides reach.
    let Some(packed) = PackedRhs::from_fn(k, n, |p, j| {
        beta * unsafe { *rhs.add(p * rhs_rs + j * rhs_cs) }
    }) else {
        return false;
    };
    let rows: Vec<f32>;
    let (data, lda) = if lhs_cs == 1 {
        let len = (m - 1) * lhs_rs + k;
        (unsafe { std::slice::from_raw_parts(lhs, len) }, lhs_rs)
    } else {
        rows = (0..m * k)
            .map(|i| unsafe { *lhs.add((i / k) * lhs_rs + (i % k) * lhs_cs) })
            .collect();
        (&rows[..], k)
    };
    let offsets = Lhs::dense_offsets(m, lda);
    let runs = [Run {
        offset: 0,
        rhs_row: 0,
    }];
    let lhs = Lhs {
        data,
        row_offsets: &offsets,
        runs: &runs,
        run_len: k,
    };
    // SAFETY: `dst` holds `m` rows of `n` at stride `dst_rs` (the caller's contract).
    let out = unsafe { std::slice::from_raw_parts_mut(dst, (m - 1) * dst_rs + n) };
    let zeros;
    let epilogue = if read_dst && alpha != 0.0 {
        if alpha != 1.0 {
            for row in 0..m {
                out[row * dst_rs..row * dst_rs + n]
                    .iter_mut()
                    .for_each(|v| *v *= alpha);
            }
        }
        Epilogue::default()
    } else {
        zeros = vec![0.0; n];
        Epilogue {
            bias: Some(&zeros),
            ..Epilogue::default()
        }
    };
    if parallel {
        gemm(&lhs, &packed, out, dst_rs, epilogue);
    } else {
        gemm_on_this_thread(&lhs, &packed, out, dst_rs, epilogue);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 7919 + salt * 104_729) % 1013) as f32 / 1013.0 - 0.5)
            .collect()
    }

    /// Every layout burn's matmuls use: row- and column-major `dst`, transposed operands,
    /// accumulation with `alpha`, and a product scaled by `beta`.
    #[test]
    fn strided_layouts_match_the_naive_sum() {
        let (m, n, k) = (37, 70, 45);
        let (a, b) = (values(m * k, 1), values(k * n, 2));
        let want = |i: usize, j: usize| (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum::<f32>();
        for dst_row_major in [true, false] {
            for lhs_t in [false, true] {
                for rhs_t in [false, true] {
                    // Operands stored transposed when asked, read through swapped strides.
                    let lhs_store: Vec<f32> = if lhs_t {
                        (0..m * k).map(|i| a[(i % m) * k + i / m]).collect()
                    } else {
                        a.clone()
                    };
                    let rhs_store: Vec<f32> = if rhs_t {
                        (0..k * n).map(|i| b[(i % k) * n + i / k]).collect()
                    } else {
                        b.clone()
                    };
                    let (lhs_cs, lhs_rs) = if lhs_t {
                        (m as isize, 1)
                    } else {
                        (1, k as isize)
                    };
                    let (rhs_cs, rhs_rs) = if rhs_t {
                        (k as isize, 1)
                    } else {
                        (1, n as isize)
                    };
                    let (dst_cs, dst_rs) = if dst_row_major {
                        (1, n as isize)
                    } else {
                        (m as isize, 1)
                    };
                    let mut dst = vec![2.0f32; m * n];
                    let done = unsafe {
                        gemm_strided(Strided {
                            m,
                            n,
                            k,
                            dst: (dst.as_mut_ptr(), dst_cs, dst_rs),
                            read_dst: true,
                            lhs: (lhs_store.as_ptr(), lhs_cs, lhs_rs),
                            rhs: (rhs_store.as_ptr(), rhs_cs, rhs_rs),
                            alpha: 0.5,
                            beta: 3.0,
                            parallel: true,
                        })
                    };
                    if !done {
                        eprintln!("no AVX-512 here: the gemm crate keeps every product");
                        return;
                    }
                    for i in 0..m {
                        for j in 0..n {
                            let got = dst[i * dst_rs as usize + j * dst_cs as usize];
                            let expect = 1.0 + 3.0 * want(i, j);
                            assert!((got - expect).abs() < 1e-4, "{i},{j}: {got} vs {expect}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn write_only_products_ignore_stale_contents_and_small_ones_are_declined() {
        let (m, n, k) = (40, 64, 30);
        let (a, b) = (values(m * k, 3), values(k * n, 4));
        let mut dst = vec![f32::NAN; m * n];
        let call = |dst: &mut [f32], m: usize| unsafe {
            gemm_strided(Strided {
                m,
                n,
                k,
                dst: (dst.as_mut_ptr(), 1, n as isize),
                read_dst: false,
                lhs: (a.as_ptr(), 1, k as isize),
                rhs: (b.as_ptr(), 1, n as isize),
                alpha: 0.0,
                beta: 1.0,
                parallel: false,
            })
        };
        if !call(&mut dst, m) {
            return;
        }
        assert!(dst.iter().all(|v| v.is_finite()));
        assert!(!call(&mut dst, 1), "a 1-row product is the gemm crate's");
    }
}
