//! GFLOP/s of the packed product under each ISA this CPU has, on the deploy path's and
//! training's shapes, beside the `gemm` crate (burn flex's product, at its own best ISA) on
//! the same operands.
//!
//! `cargo run --release -p zm-sgemm --example gflops [-- REPS]`. Rayon's threads
//! (`RAYON_NUM_THREADS`); each shape prints one line per ISA and one for the `gemm` crate.

use std::time::Instant;

use zm_sgemm::{Epilogue, Isa, Lhs, PackedRhs, Run, gemm, on_each_isa};

fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .map(|r| r.parse().expect("REPS is a count"))
        .unwrap_or(20);
    // (m, k, n): ACT's transformer projections and feed-forward at batch 1 (rows = tokens),
    // a ResNet-18 layer-1 3×3 convolution as im2col (rows = output pixels), and a batch-1
    // temporal convolution of DP's U-Net (its 84 MB weight as the rows, 16 steps as columns).
    let shapes = [
        (2048, 2048 * 5, 16),
        (2048, 2048 * 5, 4),
        (1024, 1024 * 5, 8),
        (402, 512, 512),
        (402, 512, 3200),
        (402, 3200, 512),
        (3648, 576, 64),
        // ACT's training batch of 8 (3216 token rows).
        (3216, 512, 512),
        (3216, 512, 3200),
        (3216, 3200, 512),
    ];
    for (m, k, n) in shapes {
        let a: Vec<f32> = (0..m * k).map(|i| (i % 97) as f32 / 97.0 - 0.5).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 89) as f32 / 89.0 - 0.5).collect();
        let offsets = Lhs::dense_offsets(m, k);
        let runs = [Run {
            offset: 0,
            rhs_row: 0,
        }];
        let lhs = Lhs {
            data: &a,
            row_offsets: &offsets,
            runs: &runs,
            run_len: k,
        };
        on_each_isa(|isa| {
            if isa == Isa::Scalar {
                return;
            }
            let rhs = PackedRhs::new(&b, k, n).expect("a packed ISA");
            let mut c = vec![0.0; m * n];
            let secs = time(reps, || gemm(&lhs, &rhs, &mut c, n, Epilogue::default()));
            let gflops = 2.0 * (m * k * n) as f64 / secs / 1e9;
            println!(
                "{m}×{k}×{n} {isa}: {:.2} ms, {gflops:.1} GFLOP/s",
                secs * 1e3
            );
        });
        let mut c = vec![0.0; m * n];
        let secs = time(reps, || gemm_crate(&a, &b, &mut c, (m, k, n)));
        let gflops = 2.0 * (m * k * n) as f64 / secs / 1e9;
        println!(
            "{m}×{k}×{n} gemm crate: {:.2} ms, {gflops:.1} GFLOP/s",
            secs * 1e3
        );
    }
}

/// Seconds per call of `f`, after one untimed call.
fn time(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    for _ in 0..reps {
        f();
    }
    start.elapsed().as_secs_f64() / reps as f64
}

/// `c = a·b` (row-major) on the `gemm` crate, on rayon's threads.
fn gemm_crate(a: &[f32], b: &[f32], c: &mut [f32], (m, k, n): (usize, usize, usize)) {
    // SAFETY: `a` is m × k, `b` k × n and `c` m × n, dense row-major, as the strides say.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::Rayon(0),
        );
    }
}
