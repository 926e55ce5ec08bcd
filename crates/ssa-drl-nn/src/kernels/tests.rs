//! The kernels against a naive loop and against one scalar model of their summation order.

use ndarray::{Array2, ArrayView2};

use super::gemm::apply_epilogue;
use super::tiled::NARROW;
use super::vec_mat::vec_mat_acc_on;
use super::*;

fn matrix(rows: usize, cols: usize, seed: u32) -> Array2<f32> {
    let mut x = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    Array2::from_shape_fn((rows, cols), |_| {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        (x >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    })
}

/// The kernels this CPU runs.
fn kernels() -> Vec<Kernel> {
    Kernel::ALL
        .into_iter()
        .filter(|k| k.is_supported())
        .collect()
}

/// The SIMD kernels this CPU runs.
fn simd_kernels() -> Vec<Kernel> {
    kernels()
        .into_iter()
        .filter(|&k| k != Kernel::Portable)
        .collect()
}

/// Shapes `(m, k, n)` with full and ragged tiles, panels, dot-product tails (`k % 16` below
/// and above 8) and every narrow width; Miri gets a few small ones.
fn shapes() -> &'static [(usize, usize, usize)] {
    if cfg!(miri) {
        &[(1, 1, 1), (7, 3, 5), (13, 17, 33), (3, 9, 2), (5, 0, 7)]
    } else {
        &[
            (1, 1, 1),
            (7, 3, 5),
            (12, 16, 32),
            (13, 17, 33),
            (25, 4, 64),
            (64, 64, 1),
            (30, 50, 2),
            (19, 23, 3),
            (11, 40, 4),
            (3, 70, 40),
            (40, 1, 37),
            (5, 0, 7),
            (13, 129, 40),
            (29, 300, 45),
        ]
    }
}

/// `A` (`m x k`) and `B` (`k x n`), each as it is or as a transposed view of its transpose.
fn operands(
    m: usize,
    k: usize,
    n: usize,
    transpose_a: bool,
    transpose_b: bool,
) -> (Array2<f32>, Array2<f32>) {
    let a = if transpose_a {
        matrix(k, m, 1)
    } else {
        matrix(m, k, 1)
    };
    let b = if transpose_b {
        matrix(n, k, 2)
    } else {
        matrix(k, n, 2)
    };
    (a, b)
}

fn view(x: &Array2<f32>, transposed: bool) -> ArrayView2<'_, f32> {
    if transposed {
        x.t()
    } else {
        x.view()
    }
}

/// The naive triple loop in f64 with the epilogue.
fn reference(a: &ArrayView2<f32>, b: &ArrayView2<f32>, epi: Epilogue) -> Array2<f32> {
    let (m, k) = a.dim();
    let n = b.ncols();
    Array2::from_shape_fn((m, n), |(i, j)| {
        let mut s: f64 = (0..k).map(|kk| a[[i, kk]] as f64 * b[[kk, j]] as f64).sum();
        if let Some(bias) = epi.bias {
            s += bias[j] as f64;
        }
        if epi.relu {
            s = s.max(0.0);
        }
        if let Some(g) = epi.relu_grad_of {
            if g[[i, j]].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                s = 0.0;
            }
        }
        s as f32
    })
}

/// The AVX-512 dot product's order in scalar code: 16-lane chunks (the last one zero padded)
/// into four partial sums by chunk index mod 4, lane-wise `(s0 + s1) + (s2 + s3)`, then
/// `_mm512_reduce_add_ps`'s tree.
fn model_dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [[0f32; 16]; 4];
    for q in 0..x.len().div_ceil(16) {
        for (l, s) in acc[q % 4].iter_mut().enumerate() {
            let i = 16 * q + l;
            let (xv, yv) = if i < x.len() {
                (x[i], y[i])
            } else {
                (0.0, 0.0)
            };
            *s = xv.mul_add(yv, *s);
        }
    }
    let s: Vec<f32> = (0..16)
        .map(|l| (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]))
        .collect();
    let v8: Vec<f32> = (0..8).map(|l| s[l] + s[l + 8]).collect();
    let v4: Vec<f32> = (0..4).map(|l| v8[l] + v8[l + 4]).collect();
    (v4[0] + v4[2]) + (v4[1] + v4[3])
}

/// What both SIMD kernels compute, bit for bit, in scalar code: `tiled`'s dispatch, each
/// path's summation order (one FMA chain over `k` per tiled or axpy entry, [`model_dot`]
/// for narrow dot products) and the epilogue's instructions (`max(v, 0)` keeps `v` only if
/// `v > 0`).
fn model(a: &ArrayView2<f32>, b: &ArrayView2<f32>, epi: Epilogue) -> Array2<f32> {
    let (m, k) = a.dim();
    let n = b.ncols();
    let (ars, acs) = (a.strides()[0], a.strides()[1]);
    let narrow = k > 0 && n <= NARROW && (acs == 1 || ars == 1);
    let mut c = Array2::from_shape_fn((m, n), |(i, j)| {
        if narrow && acs == 1 {
            let x: Vec<f32> = a.row(i).to_vec();
            let y: Vec<f32> = b.column(j).to_vec();
            model_dot(&x, &y)
        } else {
            (0..k).fold(0f32, |s, kk| a[[i, kk]].mul_add(b[[kk, j]], s))
        }
    });
    if narrow || k == 0 {
        apply_epilogue(&mut c.view_mut(), epi);
        return c;
    }
    let positive = |x: f32| x.partial_cmp(&0.0) == Some(std::cmp::Ordering::Greater);
    for ((i, j), v) in c.indexed_iter_mut() {
        if let Some(bias) = epi.bias {
            *v += bias[j];
        }
        if epi.relu && !positive(*v) {
            *v = 0.0;
        }
        if epi.relu_grad_of.is_some_and(|g| !positive(g[[i, j]])) {
            *v = 0.0;
        }
    }
    c
}

/// Every epilogue: none, bias + ReLU, the ReLU derivative of a standard-layout matrix and
/// of a transposed view (the separate-pass path).
fn for_each_epilogue(m: usize, n: usize, mut f: impl FnMut(Epilogue)) {
    let bias = matrix(1, n, 3).into_raw_vec_and_offset().0;
    let mask = matrix(m, n, 4);
    let mask_t = matrix(n, m, 5);
    for epi in [
        Epilogue::default(),
        Epilogue {
            bias: Some(&bias),
            relu: true,
            relu_grad_of: None,
        },
        Epilogue {
            bias: None,
            relu: false,
            relu_grad_of: Some(mask.view()),
        },
        Epilogue {
            bias: Some(&bias),
            relu: false,
            relu_grad_of: Some(mask_t.t()),
        },
    ] {
        f(epi);
    }
}

fn check(kernel: Kernel, m: usize, k: usize, n: usize, ta: bool, tb: bool) {
    let (a_store, b_store) = operands(m, k, n, ta, tb);
    let (a, b) = (view(&a_store, ta), view(&b_store, tb));
    for_each_epilogue(m, n, |epi| {
        let mut c = Array2::from_elem((m, n), f32::NAN);
        gemm_on(kernel, a, b, &mut c.view_mut(), epi);
        let want = reference(&a, &b, epi);
        let tol = 1e-4 * (k as f32).sqrt().max(1.0);
        for ((i, j), &got) in c.indexed_iter() {
            let w = want[[i, j]];
            assert!(
                (got - w).abs() <= tol,
                "{kernel:?} {m}x{k}x{n} tA={ta} tB={tb} [{i},{j}]: {got} vs {w}"
            );
        }
        let mut again = Array2::zeros((m, n));
        gemm_on(kernel, a, b, &mut again.view_mut(), epi);
        assert_eq!(c, again, "{kernel:?}: bit-identical on repeat");
    });
}

#[test]
fn products_match_the_naive_loop_for_every_layout_and_edge() {
    for kernel in kernels() {
        for &(m, k, n) in shapes() {
            for ta in [false, true] {
                for tb in [false, true] {
                    check(kernel, m, k, n, ta, tb);
                }
            }
        }
    }
}

/// Both SIMD kernels compute exactly the scalar model, so an AVX2 machine and an AVX-512
/// machine give the same bits (each machine checks the kernels it has).
#[test]
fn simd_kernels_match_one_scalar_model_bit_for_bit() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        assert!(simd_kernels().contains(&Kernel::Avx2));
    }
    for kernel in simd_kernels() {
        for &(m, k, n) in shapes() {
            for ta in [false, true] {
                for tb in [false, true] {
                    let (a_store, b_store) = operands(m, k, n, ta, tb);
                    let (a, b) = (view(&a_store, ta), view(&b_store, tb));
                    for_each_epilogue(m, n, |epi| {
                        let mut c = Array2::from_elem((m, n), f32::NAN);
                        gemm_on(kernel, a, b, &mut c.view_mut(), epi);
                        let want = model(&a, &b, epi);
                        for ((i, j), &got) in c.indexed_iter() {
                            assert_eq!(
                                got.to_bits(),
                                want[[i, j]].to_bits(),
                                "{kernel:?} {m}x{k}x{n} tA={ta} tB={tb} [{i},{j}]"
                            );
                        }
                    });
                }
            }
        }
    }
}

/// The register-tiled paths sum every entry as one FMA chain over `k` in order, whatever the
/// tiling: exactly `fold(0, |s, kk| a[i,kk].mul_add(b[kk,j], s))`.
#[test]
fn tiled_products_are_one_fma_chain_per_entry() {
    let sizes: &[(usize, usize, usize)] = if cfg!(miri) {
        &[(7, 19, 21)]
    } else {
        &[(13, 129, 40), (29, 300, 45), (256, 256, 256)]
    };
    for kernel in simd_kernels() {
        for &(m, k, n) in sizes {
            // A as it is (read in place), as a transposed view (read in place) and with
            // neither stride 1 (packed).
            let (a_t, b) = (matrix(k, m, 5), matrix(k, n, 6));
            let a_owned = a_t.t().to_owned();
            let a_wide = matrix(m, 2 * k, 7);
            let a_strided = a_wide.slice(ndarray::s![.., ..;2]);
            for a in [a_owned.view(), a_t.t(), a_strided] {
                let mut c = Array2::zeros((m, n));
                gemm_on(kernel, a, b.view(), &mut c.view_mut(), Epilogue::default());
                for ((i, j), &got) in c.indexed_iter() {
                    let chain = (0..k).fold(0f32, |s, kk| a[[i, kk]].mul_add(b[[kk, j]], s));
                    assert_eq!(
                        got.to_bits(),
                        chain.to_bits(),
                        "{kernel:?} {m}x{k}x{n} [{i},{j}]"
                    );
                }
            }
        }
    }
}

/// Cutting `k` into blocks changes no bit: a tile's raw sums are stored after a block and
/// reloaded for the next, with the epilogue only after the last.
#[test]
fn the_k_blocking_leaves_every_bit_as_one_block_gives_it() {
    for kernel in simd_kernels() {
        for &(m, k, n) in &[(13, 40, 21), (7, 33, 40), (19, 600, 17)] {
            for ta in [false, true] {
                for tb in [false, true] {
                    let (a_store, b_store) = operands(m, k, n, ta, tb);
                    let (a, b) = (view(&a_store, ta), view(&b_store, tb));
                    for_each_epilogue(m, n, |epi| {
                        let mut whole = Array2::from_elem((m, n), f32::NAN);
                        gemm_in_blocks(kernel, a, b, &mut whole.view_mut(), epi, usize::MAX);
                        for k_block in [1, 5, 16, K_BLOCK] {
                            let mut c = Array2::from_elem((m, n), f32::NAN);
                            gemm_in_blocks(kernel, a, b, &mut c.view_mut(), epi, k_block);
                            let bits = |x: &Array2<f32>| x.mapv(f32::to_bits);
                            assert_eq!(
                                bits(&c),
                                bits(&whole),
                                "{kernel:?} {m}x{k}x{n} tA={ta} tB={tb} k_block={k_block}"
                            );
                        }
                    });
                }
            }
        }
    }
}

#[test]
fn detect_picks_the_first_supported_kernel() {
    let k = Kernel::detect();
    assert!(k.is_supported());
    assert_eq!(Some(k), kernels().first().copied());
}

/// Every output of the batch-1 product on a SIMD kernel is one FMA chain from the bias over the
/// non-zero inputs in order (so both instruction sets give the same bits), for widths with full
/// blocks, ragged tails and zero inputs.
#[test]
fn batch_one_products_are_one_fma_chain_per_output() {
    for kernel in simd_kernels() {
        for (inputs, outputs) in [(3, 256), (256, 256), (17, 300), (40, 5), (9, 97)] {
            let mut x = matrix(1, inputs, 1).into_raw_vec_and_offset().0;
            for v in x.iter_mut().step_by(3) {
                *v = 0.0;
            }
            let w = matrix(inputs, outputs, 2).into_raw_vec_and_offset().0;
            let bias = matrix(1, outputs, 3).into_raw_vec_and_offset().0;
            let mut y = bias.clone();
            vec_mat_acc_on(kernel, &x, &w, outputs, &mut y);
            for (j, &got) in y.iter().enumerate() {
                let chain = x
                    .iter()
                    .enumerate()
                    .filter(|(_, &xi)| xi != 0.0)
                    .fold(bias[j], |s, (i, &xi)| xi.mul_add(w[i * outputs + j], s));
                assert_eq!(
                    got.to_bits(),
                    chain.to_bits(),
                    "{kernel:?} {inputs}x{outputs} [{j}]"
                );
            }
        }
    }
}
