//! The AVX-512F kernels: the register tiles, packing and narrow paths of the matrix multiply
//! (12 x 32 tiles, 24 accumulators) and the batch-1 product's blocks of up to 256 outputs.

use std::arch::x86_64::*;

use ndarray::{ArrayView2, ArrayViewMut2};

use super::tiled::{pack_b_by_columns, transpose_into, Rows, Tile, Tiles};

/// The AVX-512F kernel: 12 x 32 tiles, 24 accumulators.
pub(super) struct Avx512;

const MR: usize = 12;
const NR: usize = 32;

impl Tiles for Avx512 {
    const MR: usize = MR;
    const NR: usize = NR;

    #[target_feature(enable = "avx512f")]
    unsafe fn pack_b(b: ArrayView2<f32>, dst: *mut f32) {
        let (k, n) = b.dim();
        let (rs, cs) = (b.strides()[0], b.strides()[1]);
        if cs != 1 {
            pack_b_by_columns(b, NR, dst);
            return;
        }
        let src = b.as_ptr();
        for pj in 0..n.div_ceil(NR) {
            let j0 = pj * NR;
            let cols = NR.min(n - j0);
            let panel = dst.add(pj * k * NR);
            let mask0 = lane_mask(cols);
            let mask1 = lane_mask(cols.saturating_sub(16));
            for kk in 0..k {
                let row = src.offset(kk as isize * rs).add(j0);
                let out = panel.add(kk * NR);
                _mm512_store_ps(out, _mm512_maskz_loadu_ps(mask0, row));
                // The second half's address exists only where the row has columns there
                // (past the end of B otherwise).
                let hi = if mask1 == 0 {
                    _mm512_setzero_ps()
                } else {
                    _mm512_maskz_loadu_ps(mask1, row.add(16))
                };
                _mm512_store_ps(out.add(16), hi);
            }
        }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn tile(
        rows: usize,
        k: usize,
        a: Rows,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        t: Tile,
    ) {
        macro_rules! dispatch {
            ($($r:literal)*) => {
                match rows {
                    $($r => kernel::<$r>(k, a, b, c, ldc, cols, t),)*
                    _ => unreachable!("rows <= MR"),
                }
            };
        }
        dispatch!(1 2 3 4 5 6 7 8 9 10 11 12);
    }

    /// One dot product per entry, `B`'s columns copied contiguous first; four 16-lane
    /// partial sums per dot product, combined in a fixed order.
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

    /// `C^T[j] += B[kk, j] A[:, kk]` over `kk` in order, into a scratch `n x m` buffer, then
    /// transposed into `C`.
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
        transpose_into(ct, n, m, c);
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

/// [`Tiles::tile`] for `R` rows.
///
/// # Safety
/// As [`Tiles::tile`] with `rows = R`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn kernel<const R: usize>(
    k: usize,
    a: Rows,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    t: Tile,
) {
    let masks = [lane_mask(cols), lane_mask(cols.saturating_sub(16))];
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    if t.accumulate {
        for (i, acc) in acc.iter_mut().enumerate() {
            for h in 0..2 {
                acc[h] = _mm512_maskz_loadu_ps(masks[h], c.add(i * ldc + 16 * h));
            }
        }
    }
    for kk in 0..k {
        let b0 = _mm512_load_ps(b.add(kk * NR));
        let b1 = _mm512_load_ps(b.add(kk * NR + 16));
        let arow = a.ptr.add(kk * a.rk);
        for (i, acc) in acc.iter_mut().enumerate() {
            let ai = _mm512_set1_ps(*arow.add(i * a.ri));
            acc[0] = _mm512_fmadd_ps(ai, b0, acc[0]);
            acc[1] = _mm512_fmadd_ps(ai, b1, acc[1]);
        }
    }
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

/// `sum x[i] y[i]` over `k` elements: chunk `q` of 16 into partial sum `q % 4`, then
/// `(s0 + s1) + (s2 + s3)` and `_mm512_reduce_add_ps` (the tree `avx2::dot` reproduces).
///
/// # Safety
/// AVX-512F; `x` and `y` valid for `k` floats.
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

/// AVX-512 `y += x W`: up to 256 outputs at a time held in 16 accumulators over all of `x`, so
/// `y` is read and written once per block instead of once per input; inputs that are exactly zero
/// (ReLU outputs, about half of a hidden layer) are skipped, which changes nothing for finite
/// weights. Each output is one FMA chain over the inputs in order (deterministic).
///
/// # Safety
/// The CPU must support AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn vec_mat_acc(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    assert!(
        w.len() >= x.len() * outputs && y.len() >= outputs,
        "vec_mat_acc shapes"
    );
    const FULL: usize = 16;
    let mut j0 = 0;
    while outputs - j0 >= 16 * FULL {
        vec_mat_block::<FULL>(x, w, outputs, j0, y, 0xFFFF);
        j0 += 16 * FULL;
    }
    let rest = outputs - j0;
    if rest == 0 {
        return;
    }
    let last = match rest % 16 {
        0 => 0xFFFF,
        r => ((1u32 << r) - 1) as u16,
    };
    macro_rules! dispatch {
        ($($v:literal)*) => {
            match rest.div_ceil(16) {
                $($v => vec_mat_block::<$v>(x, w, outputs, j0, y, last),)*
                _ => unreachable!("fewer than 256 outputs remain"),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
}

/// Outputs `j0 .. j0 + 16 V` (the last vector masked by `last`) of `y += x W`.
///
/// # Safety
/// AVX-512F; `last` is non-zero, `j0 + 16 (V - 1) + (lanes of last) <= outputs <= y.len()` and
/// `w` holds `x.len()` rows of `outputs`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn vec_mat_block<const V: usize>(
    x: &[f32],
    w: &[f32],
    outputs: usize,
    j0: usize,
    y: &mut [f32],
    last: u16,
) {
    let mask = |v: usize| if v == V - 1 { last } else { 0xFFFF };
    let out = y.as_mut_ptr().add(j0);
    let mut acc = [_mm512_setzero_ps(); V];
    for (v, acc) in acc.iter_mut().enumerate() {
        *acc = _mm512_maskz_loadu_ps(mask(v), out.add(16 * v));
    }
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        let xv = _mm512_set1_ps(xi);
        let row = w.as_ptr().add(i * outputs + j0);
        for (v, acc) in acc.iter_mut().enumerate() {
            let wv = _mm512_maskz_loadu_ps(mask(v), row.add(16 * v));
            *acc = _mm512_fmadd_ps(xv, wv, *acc);
        }
    }
    for (v, acc) in acc.iter().enumerate() {
        _mm512_mask_storeu_ps(out.add(16 * v), mask(v), *acc);
    }
}
