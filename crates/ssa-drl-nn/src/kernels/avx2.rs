//! The AVX2 + FMA kernels: the register tiles, packing and narrow paths of the matrix multiply
//! (6 x 16 tiles, 12 accumulators) and the batch-1 product's blocks, each summing in the order of
//! its AVX-512 counterpart so that both instruction sets give the same bits.

use std::arch::x86_64::*;

use ndarray::{ArrayView2, ArrayViewMut2};

use super::tiled::{pack_b_by_columns, transpose_into, Rows, Tile, Tiles};

/// The AVX2 + FMA kernel: 6 x 16 tiles, 12 accumulators, the two `B` vectors and the
/// broadcast `A` element in the 16 ymm registers.
pub(super) struct Avx2;

const MR: usize = 6;
const NR: usize = 16;

/// A `_mm256_maskload_ps` / `_mm256_maskstore_ps` mask of the first `lanes` (<= 8) lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn lane_mask(lanes: usize) -> __m256i {
    let index = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes as i32), index)
}

/// Loads the first `lanes` (<= 8) floats at `p`, zeros in the other lanes; `p` is not
/// dereferenced (nor offset) when `lanes` is 0.
///
/// # Safety
/// AVX2; `p` valid for `lanes` floats.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn load_first(p: *const f32, lanes: usize) -> __m256 {
    match lanes {
        0 => _mm256_setzero_ps(),
        8.. => _mm256_loadu_ps(p),
        _ => _mm256_maskload_ps(p, lane_mask(lanes)),
    }
}

/// Stores the first `lanes` (1..=8) lanes of `v` at `p`.
///
/// # Safety
/// AVX2; `p` valid for writes of `lanes` floats.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn store_first(p: *mut f32, lanes: usize, v: __m256) {
    if lanes >= 8 {
        _mm256_storeu_ps(p, v);
    } else {
        _mm256_maskstore_ps(p, lane_mask(lanes), v);
    }
}

impl Tiles for Avx2 {
    const MR: usize = MR;
    const NR: usize = NR;

    #[target_feature(enable = "avx2,fma")]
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
            let (lo, hi) = (cols.min(8), cols.saturating_sub(8));
            for kk in 0..k {
                let row = src.offset(kk as isize * rs).add(j0);
                let out = panel.add(kk * NR);
                _mm256_store_ps(out, load_first(row, lo));
                let upper = if hi == 0 {
                    _mm256_setzero_ps()
                } else {
                    load_first(row.add(8), hi)
                };
                _mm256_store_ps(out.add(8), upper);
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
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
        dispatch!(1 2 3 4 5 6);
    }

    /// The AVX-512 kernel's dot products, bit for bit: each 16-lane vector is two 8-lane
    /// halves.
    #[target_feature(enable = "avx2,fma")]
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

    /// As the AVX-512 kernel's: every entry one FMA chain over `kk` in order.
    #[target_feature(enable = "avx2,fma")]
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
        let full = m / 8;
        let tail = m - 8 * full;
        for kk in 0..k {
            let col = a.as_ptr().offset(kk as isize * cs);
            for j in 0..n {
                let s = _mm256_set1_ps(b[[kk, j]]);
                let out = ct.add(j * m);
                for q in 0..full {
                    let o = out.add(8 * q);
                    let v = _mm256_fmadd_ps(s, _mm256_loadu_ps(col.add(8 * q)), _mm256_loadu_ps(o));
                    _mm256_storeu_ps(o, v);
                }
                if tail != 0 {
                    let o = out.add(8 * full);
                    let x = load_first(col.add(8 * full), tail);
                    let v = _mm256_fmadd_ps(s, x, load_first(o, tail));
                    store_first(o, tail, v);
                }
            }
        }
        transpose_into(ct, n, m, c);
    }
}

/// [`Tiles::tile`] for `R` rows: every entry of the tile is one FMA chain over `k` in order,
/// from zero or the stored sums (as in the AVX-512 kernel, so both give the same bits).
///
/// # Safety
/// As [`Tiles::tile`] with `rows = R`.
#[target_feature(enable = "avx2,fma")]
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
    let lanes = [cols.min(8), cols.saturating_sub(8)];
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    if t.accumulate {
        for (i, acc) in acc.iter_mut().enumerate() {
            for h in 0..2 {
                acc[h] = load_first(c.add(i * ldc + 8 * h), lanes[h]);
            }
        }
    }
    for kk in 0..k {
        let b0 = _mm256_load_ps(b.add(kk * NR));
        let b1 = _mm256_load_ps(b.add(kk * NR + 8));
        let arow = a.ptr.add(kk * a.rk);
        for (i, acc) in acc.iter_mut().enumerate() {
            let ai = _mm256_broadcast_ss(&*arow.add(i * a.ri));
            acc[0] = _mm256_fmadd_ps(ai, b0, acc[0]);
            acc[1] = _mm256_fmadd_ps(ai, b1, acc[1]);
        }
    }
    let zero = _mm256_setzero_ps();
    for (i, acc) in acc.iter().enumerate() {
        let row = c.add(i * ldc);
        for h in 0..2 {
            let n = lanes[h];
            if n == 0 {
                continue;
            }
            let mut v = acc[h];
            if !t.bias.is_null() {
                v = _mm256_add_ps(v, load_first(t.bias.add(8 * h), n));
            }
            if t.relu {
                v = _mm256_max_ps(v, zero);
            }
            if !t.grad_of.is_null() {
                let g = load_first(t.grad_of.add(i * t.ld_grad + 8 * h), n);
                let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(g, zero);
                v = _mm256_and_ps(positive, v);
            }
            store_first(row.add(8 * h), n, v);
        }
    }
}

/// `avx512::dot` bit for bit: chunk `q` of 16 into partial sum `q % 4` (each a pair of 8-lane
/// halves, the masked tail included with zeros in both halves), `(s0 + s1) + (s2 + s3)`, then
/// `_mm512_reduce_add_ps`'s tree: halves added, then the 128-bit halves, then lanes
/// `(0 + 2) + (1 + 3)`.
///
/// # Safety
/// AVX2 and FMA; `x` and `y` valid for `k` floats.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn dot(x: *const f32, y: *const f32, k: usize) -> f32 {
    let mut acc = [[_mm256_setzero_ps(); 2]; 4];
    let full = k / 16;
    for q in 0..full {
        for (h, s) in acc[q % 4].iter_mut().enumerate() {
            let (xv, yv) = (
                _mm256_loadu_ps(x.add(16 * q + 8 * h)),
                _mm256_loadu_ps(y.add(16 * q + 8 * h)),
            );
            *s = _mm256_fmadd_ps(xv, yv, *s);
        }
    }
    let rest = k - 16 * full;
    if rest > 0 {
        let (x, y) = (x.add(16 * full), y.add(16 * full));
        let lo = (load_first(x, rest.min(8)), load_first(y, rest.min(8)));
        let hi_lanes = rest.saturating_sub(8);
        let hi = if hi_lanes == 0 {
            (_mm256_setzero_ps(), _mm256_setzero_ps())
        } else {
            (
                load_first(x.add(8), hi_lanes),
                load_first(y.add(8), hi_lanes),
            )
        };
        let s = &mut acc[full % 4];
        s[0] = _mm256_fmadd_ps(lo.0, lo.1, s[0]);
        s[1] = _mm256_fmadd_ps(hi.0, hi.1, s[1]);
    }
    let [lo, hi] = [0, 1].map(|h| {
        _mm256_add_ps(
            _mm256_add_ps(acc[0][h], acc[1][h]),
            _mm256_add_ps(acc[2][h], acc[3][h]),
        )
    });
    let v8 = _mm256_add_ps(lo, hi);
    let v4 = _mm_add_ps(_mm256_castps256_ps128(v8), _mm256_extractf128_ps::<1>(v8));
    let v2 = _mm_add_ps(v4, _mm_movehl_ps(v4, v4));
    _mm_cvtss_f32(v2) + _mm_cvtss_f32(_mm_shuffle_ps::<1>(v2, v2))
}

/// Accumulators of [`vec_mat_acc`]: with the broadcast input and a weight vector they fit
/// the 16 ymm registers without spilling.
const VEC_MAT_BLOCK: usize = 12;

/// AVX2 + FMA `y += x W`, [`avx512::vec_mat_acc`](super::avx512::vec_mat_acc) with 8-lane vectors: up to `8 VEC_MAT_BLOCK`
/// outputs at a time in registers over all of `x`, zero inputs skipped, each output one FMA chain
/// over the inputs in order.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn vec_mat_acc(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    assert!(
        w.len() >= x.len() * outputs && y.len() >= outputs,
        "vec_mat_acc shapes"
    );
    let mut j0 = 0;
    while outputs - j0 >= 8 * VEC_MAT_BLOCK {
        vec_mat_block::<VEC_MAT_BLOCK>(x, w, outputs, j0, y, 8);
        j0 += 8 * VEC_MAT_BLOCK;
    }
    let rest = outputs - j0;
    if rest == 0 {
        return;
    }
    let last = match rest % 8 {
        0 => 8,
        r => r,
    };
    macro_rules! dispatch {
        ($($v:literal)*) => {
            match rest.div_ceil(8) {
                $($v => vec_mat_block::<$v>(x, w, outputs, j0, y, last),)*
                _ => unreachable!("fewer than 8 VEC_MAT_BLOCK outputs remain"),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9 10 11);
}

/// Outputs `j0 .. j0 + 8 V` (the last vector's first `last` lanes) of `y += x W`.
///
/// # Safety
/// AVX2 and FMA; `1 <= last <= 8`, `j0 + 8 (V - 1) + last <= outputs <= y.len()` and `w` holds
/// `x.len()` rows of `outputs`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn vec_mat_block<const V: usize>(
    x: &[f32],
    w: &[f32],
    outputs: usize,
    j0: usize,
    y: &mut [f32],
    last: usize,
) {
    let tail = lane_mask(last);
    let masked = |v: usize| v == V - 1 && last < 8;
    let out = y.as_mut_ptr().add(j0);
    let mut acc = [_mm256_setzero_ps(); V];
    for (v, acc) in acc.iter_mut().enumerate() {
        *acc = if masked(v) {
            _mm256_maskload_ps(out.add(8 * v), tail)
        } else {
            _mm256_loadu_ps(out.add(8 * v))
        };
    }
    for (i, &xi) in x.iter().enumerate() {
        if xi == 0.0 {
            continue;
        }
        let xv = _mm256_set1_ps(xi);
        let row = w.as_ptr().add(i * outputs + j0);
        for (v, acc) in acc.iter_mut().enumerate() {
            let wv = if masked(v) {
                _mm256_maskload_ps(row.add(8 * v), tail)
            } else {
                _mm256_loadu_ps(row.add(8 * v))
            };
            *acc = _mm256_fmadd_ps(xv, wv, *acc);
        }
    }
    for (v, acc) in acc.iter().enumerate() {
        if masked(v) {
            _mm256_maskstore_ps(out.add(8 * v), tail, *acc);
        } else {
            _mm256_storeu_ps(out.add(8 * v), *acc);
        }
    }
}
