//! Single-threaded f32 matrix multiply `C = A B` for the MLP's shapes, with the layer's epilogue
//! (bias, ReLU, or the ReLU derivative of a stored activation) fused into the store, so that a
//! layer is one pass over its output instead of three (bias broadcast, multiply, activation).
//!
//! On x86_64 with AVX-512F: `B` is packed into 32-column panels (zero padded), `A` into blocks of
//! 12 rows, and a 12 x 32 register-blocked kernel (24 accumulators, FMA) computes each tile over
//! the whole `k`. Narrow products (`n <= 4`: the output layers and their weight gradients) use
//! dot-product or axpy loops instead of padding `n` to 32. Anywhere else the product falls back to
//! `matrixmultiply` (through `ndarray::linalg::general_mat_mul`) and a scalar epilogue.
//!
//! Every path sums in a fixed order that depends only on the shapes, so results are bit-identical
//! from run to run and independent of other threads.

// The AVX-512 intrinsics are stable since Rust 1.89: the crate's `rust-version`.

use std::cell::RefCell;

use ndarray::{ArrayView2, ArrayViewMut2};

/// What the store does with the product `P = A B` (in this order).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Epilogue<'a> {
    /// Added to every row (a layer's bias, `n` entries).
    pub bias: Option<&'a [f32]>,
    /// `max(0, .)` after the bias.
    pub relu: bool,
    /// Zero wherever this matrix (same shape as `C`, a ReLU layer's output) is not positive:
    /// the ReLU derivative applied to a gradient.
    pub relu_grad_of: Option<ArrayView2<'a, f32>>,
}

/// `C = A B` followed by `epi`; `A` and `B` may have any strides (transposed views), `C` must be
/// in standard (row-major, contiguous) layout.
pub(crate) fn gemm(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    c: &mut ArrayViewMut2<f32>,
    epi: Epilogue,
) {
    let (m, k) = a.dim();
    let n = b.ncols();
    assert_eq!(b.nrows(), k, "inner dimensions");
    assert_eq!(c.dim(), (m, n), "output shape");
    assert!(c.is_standard_layout(), "C must be row-major and contiguous");
    if let Some(bias) = epi.bias {
        assert_eq!(bias.len(), n, "bias length");
    }
    if let Some(g) = epi.relu_grad_of {
        assert_eq!(g.dim(), (m, n), "relu_grad_of shape");
    }
    if m == 0 || n == 0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above); shapes checked above.
            unsafe { avx512::gemm(a, b, c, epi) };
            return;
        }
    }
    ndarray::linalg::general_mat_mul(1.0, &a, &b, 0.0, c);
    apply_epilogue(c, epi);
}

/// The epilogue as a separate pass (the fallback path and the narrow AVX-512 paths).
fn apply_epilogue(c: &mut ArrayViewMut2<f32>, epi: Epilogue) {
    if epi.bias.is_none() && !epi.relu && epi.relu_grad_of.is_none() {
        return;
    }
    for (r, mut row) in c.rows_mut().into_iter().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            let mut x = *v;
            if let Some(b) = epi.bias {
                x += b[j];
            }
            if epi.relu {
                x = x.max(0.0);
            }
            if let Some(g) = epi.relu_grad_of {
                if g[[r, j]].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    x = 0.0;
                }
            }
            *v = x;
        }
    }
}

/// 64-byte aligned storage for packed panels (aligned full-vector loads).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; 16]);

#[derive(Default)]
struct Packs {
    a: Vec<Line>,
    b: Vec<Line>,
    narrow: Vec<f32>,
}

/// Grows `buf` to at least `floats` floats and returns it as a float pointer.
fn floats(buf: &mut Vec<Line>, floats: usize) -> *mut f32 {
    let lines = floats.div_ceil(16);
    if buf.len() < lines {
        buf.resize(lines, Line([0.0; 16]));
    }
    buf.as_mut_ptr().cast::<f32>()
}

thread_local! {
    /// Packing buffers, reused by every product on this thread (no allocation once warm).
    static PACKS: RefCell<Packs> = RefCell::new(Packs::default());
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::*;
    use std::arch::x86_64::*;

    /// Rows of `A` per register tile.
    const MR: usize = 12;
    /// Columns of `B` per register tile (two 16-float vectors).
    const NR: usize = 32;
    /// Products with at most this many columns take the narrow paths.
    const NARROW: usize = 4;

    /// The epilogue with raw pointers, offset per tile.
    #[derive(Clone, Copy)]
    struct Tile {
        bias: *const f32,
        relu: bool,
        grad_of: *const f32,
        ld_grad: usize,
    }

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm(
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        c: &mut ArrayViewMut2<f32>,
        epi: Epilogue,
    ) {
        let (m, k) = a.dim();
        let n = b.ncols();
        let (ars, acs) = (a.strides()[0], a.strides()[1]);
        if n <= NARROW && (acs == 1 || ars == 1) {
            PACKS.with_borrow_mut(|p| {
                if acs == 1 {
                    narrow_dot(a, b, c, &mut p.narrow);
                } else {
                    narrow_axpy(a, b, c, &mut p.narrow);
                }
            });
            apply_epilogue(c, epi);
            return;
        }
        let (grad_of, ld_grad) = match epi.relu_grad_of {
            Some(g) if g.is_standard_layout() => (g.as_ptr(), n),
            Some(_) => {
                // Not a cache matrix: do the product, then the epilogue as a pass.
                let plain = Epilogue {
                    relu_grad_of: None,
                    ..epi
                };
                gemm(a, b, c, plain);
                let only_grad = Epilogue {
                    bias: None,
                    relu: false,
                    relu_grad_of: epi.relu_grad_of,
                };
                apply_epilogue(c, only_grad);
                return;
            }
            None => (std::ptr::null(), 0),
        };
        let panels = n.div_ceil(NR);
        let cptr = c.as_mut_ptr();
        PACKS.with_borrow_mut(|p| {
            let bp = floats(&mut p.b, panels * k * NR);
            pack_b(b, bp);
            let ap = floats(&mut p.a, MR * k);
            for i0 in (0..m).step_by(MR) {
                let rows = MR.min(m - i0);
                // A tile's rows at one k must be adjacent floats: true of a transposed row-major
                // matrix as it is (X^T of a weight gradient), otherwise packed.
                let (ablock, ak) = if ars == 1 && acs > 0 {
                    (a.as_ptr().add(i0), acs as usize)
                } else {
                    pack_a(a, i0, rows, ap);
                    (ap.cast_const(), rows)
                };
                for pj in 0..panels {
                    let j0 = pj * NR;
                    let cols = NR.min(n - j0);
                    let tile = Tile {
                        bias: epi.bias.map_or(std::ptr::null(), |b| b.as_ptr().add(j0)),
                        relu: epi.relu,
                        grad_of: if grad_of.is_null() {
                            grad_of
                        } else {
                            grad_of.add(i0 * ld_grad + j0)
                        },
                        ld_grad,
                    };
                    let bpanel = bp.add(pj * k * NR);
                    let ctile = cptr.add(i0 * n + j0);
                    macro_rules! dispatch {
                        ($($r:literal)*) => {
                            match rows {
                                $($r => kernel::<$r>(k, ablock, ak, bpanel, ctile, n, cols, tile),)*
                                _ => unreachable!("rows <= MR"),
                            }
                        };
                    }
                    dispatch!(1 2 3 4 5 6 7 8 9 10 11 12);
                }
            }
        });
    }

    /// Packs `B` (`k x n`) into `ceil(n / NR)` panels of `k x NR` floats, zero padded.
    #[target_feature(enable = "avx512f")]
    unsafe fn pack_b(b: ArrayView2<f32>, dst: *mut f32) {
        let (k, n) = b.dim();
        let (rs, cs) = (b.strides()[0], b.strides()[1]);
        let src = b.as_ptr();
        for pj in 0..n.div_ceil(NR) {
            let j0 = pj * NR;
            let cols = NR.min(n - j0);
            let panel = dst.add(pj * k * NR);
            if cs == 1 {
                let mask0 = lane_mask(cols);
                let mask1 = lane_mask(cols.saturating_sub(16));
                for kk in 0..k {
                    let row = src.offset(kk as isize * rs).add(j0);
                    let out = panel.add(kk * NR);
                    _mm512_store_ps(out, _mm512_maskz_loadu_ps(mask0, row));
                    _mm512_store_ps(out.add(16), _mm512_maskz_loadu_ps(mask1, row.add(16)));
                }
            } else {
                // Columns of B are contiguous (a transposed row-major matrix): read along them.
                if cols < NR {
                    std::ptr::write_bytes(panel, 0, k * NR);
                }
                for j in 0..cols {
                    let col = src.offset((j0 + j) as isize * cs);
                    for kk in 0..k {
                        *panel.add(kk * NR + j) = *col.offset(kk as isize * rs);
                    }
                }
            }
        }
    }

    /// Packs rows `i0..i0 + rows` of `A` as `k` groups of `rows` floats (`dst[kk * rows + i]`).
    #[target_feature(enable = "avx512f")]
    unsafe fn pack_a(a: ArrayView2<f32>, i0: usize, rows: usize, dst: *mut f32) {
        let k = a.ncols();
        let (rs, cs) = (a.strides()[0], a.strides()[1]);
        let src = a.as_ptr().offset(i0 as isize * rs);
        if cs == 1 {
            for i in 0..rows {
                let row = src.offset(i as isize * rs);
                for kk in 0..k {
                    *dst.add(kk * rows + i) = *row.add(kk);
                }
            }
        } else {
            for kk in 0..k {
                let col = src.offset(kk as isize * cs);
                for i in 0..rows {
                    *dst.add(kk * rows + i) = *col.offset(i as isize * rs);
                }
            }
        }
    }

    /// A mask of the first `lanes` (clamped to 16) lanes.
    #[inline]
    fn lane_mask(lanes: usize) -> __mmask16 {
        if lanes >= 16 {
            0xFFFF
        } else {
            ((1u32 << lanes) - 1) as __mmask16
        }
    }

    /// One `R x NR` tile of `C` over the whole `k`: `a` is the row block with element `(i, kk)`
    /// at `a[kk * ak + i]`, `b` the packed panel (`k x NR`), `c` the tile's first element with row
    /// stride `ldc`; only the first `cols` columns are stored.
    #[target_feature(enable = "avx512f")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn kernel<const R: usize>(
        k: usize,
        a: *const f32,
        ak: usize,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        t: Tile,
    ) {
        let mut acc = [[_mm512_setzero_ps(); 2]; R];
        for kk in 0..k {
            let b0 = _mm512_load_ps(b.add(kk * NR));
            let b1 = _mm512_load_ps(b.add(kk * NR + 16));
            let arow = a.add(kk * ak);
            for (i, acc) in acc.iter_mut().enumerate() {
                let ai = _mm512_set1_ps(*arow.add(i));
                acc[0] = _mm512_fmadd_ps(ai, b0, acc[0]);
                acc[1] = _mm512_fmadd_ps(ai, b1, acc[1]);
            }
        }
        let masks = [lane_mask(cols), lane_mask(cols.saturating_sub(16))];
        let zero = _mm512_setzero_ps();
        for (i, acc) in acc.iter().enumerate() {
            let row = c.add(i * ldc);
            for h in 0..2 {
                let mask = masks[h];
                if mask == 0 {
                    continue;
                }
                let mut v = acc[h];
                if !t.bias.is_null() {
                    v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, t.bias.add(16 * h)));
                }
                if t.relu {
                    v = _mm512_max_ps(v, zero);
                }
                if !t.grad_of.is_null() {
                    let g = _mm512_maskz_loadu_ps(mask, t.grad_of.add(i * t.ld_grad + 16 * h));
                    let positive = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(g, zero);
                    v = _mm512_maskz_mov_ps(positive, v);
                }
                _mm512_mask_storeu_ps(row.add(16 * h), mask, v);
            }
        }
    }

    /// `C = A B` for row-contiguous `A` and `n <= NARROW`: one dot product per entry, `B`'s
    /// columns copied contiguous first. Four partial sums per dot product, combined in a fixed
    /// order.
    #[target_feature(enable = "avx512f")]
    unsafe fn narrow_dot(
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        c: &mut ArrayViewMut2<f32>,
        scratch: &mut Vec<f32>,
    ) {
        let (m, k) = a.dim();
        let n = b.ncols();
        scratch.clear();
        for j in 0..n {
            scratch.extend(b.column(j).iter());
        }
        let rs = a.strides()[0];
        let cptr = c.as_mut_ptr();
        for i in 0..m {
            let row = a.as_ptr().offset(i as isize * rs);
            for j in 0..n {
                let col = scratch.as_ptr().add(j * k);
                *cptr.add(i * n + j) = dot(row, col, k);
            }
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn dot(x: *const f32, y: *const f32, k: usize) -> f32 {
        let mut acc = [_mm512_setzero_ps(); 4];
        let full = k / 16;
        for q in 0..full {
            let (xv, yv) = (
                _mm512_loadu_ps(x.add(16 * q)),
                _mm512_loadu_ps(y.add(16 * q)),
            );
            acc[q % 4] = _mm512_fmadd_ps(xv, yv, acc[q % 4]);
        }
        let rest = k - 16 * full;
        if rest > 0 {
            let mask = lane_mask(rest);
            let xv = _mm512_maskz_loadu_ps(mask, x.add(16 * full));
            let yv = _mm512_maskz_loadu_ps(mask, y.add(16 * full));
            acc[full % 4] = _mm512_fmadd_ps(xv, yv, acc[full % 4]);
        }
        let sum = _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]));
        _mm512_reduce_add_ps(sum)
    }

    /// `C = A B` for column-contiguous `A` (a transposed row-major matrix, e.g. `X^T` of a weight
    /// gradient) and `n <= NARROW`: `C^T[j] += B[kk, j] A[:, kk]` over `kk` in order, into a
    /// scratch `n x m` buffer, then transposed into `C`.
    #[target_feature(enable = "avx512f")]
    unsafe fn narrow_axpy(
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        c: &mut ArrayViewMut2<f32>,
        scratch: &mut Vec<f32>,
    ) {
        let (m, k) = a.dim();
        let n = b.ncols();
        scratch.clear();
        scratch.resize(n * m, 0.0);
        let cs = a.strides()[1];
        let ct = scratch.as_mut_ptr();
        let full = m / 16;
        let tail = lane_mask(m - 16 * full);
        for kk in 0..k {
            let col = a.as_ptr().offset(kk as isize * cs);
            for j in 0..n {
                let s = _mm512_set1_ps(b[[kk, j]]);
                let out = ct.add(j * m);
                for q in 0..full {
                    let o = out.add(16 * q);
                    let v =
                        _mm512_fmadd_ps(s, _mm512_loadu_ps(col.add(16 * q)), _mm512_loadu_ps(o));
                    _mm512_storeu_ps(o, v);
                }
                if tail != 0 {
                    let o = out.add(16 * full);
                    let x = _mm512_maskz_loadu_ps(tail, col.add(16 * full));
                    let v = _mm512_fmadd_ps(s, x, _mm512_maskz_loadu_ps(tail, o));
                    _mm512_mask_storeu_ps(o, tail, v);
                }
            }
        }
        let cptr = c.as_mut_ptr();
        for i in 0..m {
            for j in 0..n {
                *cptr.add(i * n + j) = *ct.add(j * m + i);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn matrix(rows: usize, cols: usize, seed: u32) -> Array2<f32> {
        let mut x = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        Array2::from_shape_fn((rows, cols), |_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x >> 8) as f32 / (1u32 << 23) as f32 - 1.0
        })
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

    fn check(m: usize, k: usize, n: usize, transpose_a: bool, transpose_b: bool) {
        let a_store = if transpose_a {
            matrix(k, m, 1)
        } else {
            matrix(m, k, 1)
        };
        let b_store = if transpose_b {
            matrix(n, k, 2)
        } else {
            matrix(k, n, 2)
        };
        let a = if transpose_a {
            a_store.t()
        } else {
            a_store.view()
        };
        let b = if transpose_b {
            b_store.t()
        } else {
            b_store.view()
        };
        let bias = matrix(1, n, 3).into_raw_vec_and_offset().0;
        let mask = matrix(m, n, 4);
        let epilogues = [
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
        ];
        for epi in epilogues {
            let mut c = Array2::from_elem((m, n), f32::NAN);
            gemm(a, b, &mut c.view_mut(), epi);
            let want = reference(&a, &b, epi);
            let tol = 1e-4 * (k as f32).sqrt().max(1.0);
            for ((i, j), &got) in c.indexed_iter() {
                let w = want[[i, j]];
                assert!(
                    (got - w).abs() <= tol,
                    "{m}x{k}x{n} tA={transpose_a} tB={transpose_b} [{i},{j}]: {got} vs {w}"
                );
            }
            let mut again = Array2::zeros((m, n));
            gemm(a, b, &mut again.view_mut(), epi);
            assert_eq!(c, again, "bit-identical on repeat");
        }
    }

    #[test]
    fn products_match_the_naive_loop_for_every_layout_and_edge() {
        for &(m, k, n) in &[
            (1, 1, 1),
            (7, 3, 5),
            (12, 16, 32),
            (13, 17, 33),
            (25, 4, 64),
            (64, 64, 1),
            (30, 50, 2),
            (3, 70, 40),
            (40, 1, 37),
            (5, 0, 7),
            (13, 129, 40),
            (29, 300, 45),
        ] {
            for ta in [false, true] {
                for tb in [false, true] {
                    check(m, k, n, ta, tb);
                }
            }
        }
    }

    /// The register-tiled path sums every entry as one FMA chain over `k` in order, whatever the
    /// tiling and the passes over `k`: exactly `fold(0, |s, kk| a[i,kk].mul_add(b[kk,j], s))`.
    #[test]
    fn tiled_products_are_one_fma_chain_per_entry() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            for &(m, k, n) in &[(13, 129, 40), (29, 300, 45), (256, 256, 256)] {
                // A as it is (packed) and as a transposed view (read in place).
                let (a_t, b) = (matrix(k, m, 5), matrix(k, n, 6));
                let a_owned = a_t.t().to_owned();
                for a in [a_owned.view(), a_t.t()] {
                    let mut c = Array2::zeros((m, n));
                    gemm(a, b.view(), &mut c.view_mut(), Epilogue::default());
                    for ((i, j), &got) in c.indexed_iter() {
                        let chain = (0..k).fold(0f32, |s, kk| a[[i, kk]].mul_add(b[[kk, j]], s));
                        assert_eq!(got.to_bits(), chain.to_bits(), "{m}x{k}x{n} [{i},{j}]");
                    }
                }
            }
        }
    }
}
