//! Single-threaded f32 matrix multiply `C = A B` for the MLP's shapes, with the layer's epilogue
//! (bias, ReLU, or the ReLU derivative of a stored activation) fused into the store, so that a
//! layer is one pass over its output instead of three (bias broadcast, multiply, activation).
//!
//! Three kernels, picked at run time from what the CPU supports ([`Kernel::detect`]), one binary:
//! - AVX-512F: `B` packed into 32-column panels (zero padded), 12 x 32 register tiles (24
//!   accumulators);
//! - AVX2 + FMA: 16-column panels, 6 x 16 register tiles (12 accumulators of the 16 registers);
//! - elsewhere `matrixmultiply` (through `ndarray::linalg::general_mat_mul`) and a scalar
//!   epilogue.
//!
//! Both SIMD kernels share one driver ([`tiled`]): a tile's rows of `A` are read in place when
//! either of `A`'s strides is 1 and packed otherwise. `k` is cut into blocks of [`K_BLOCK`] so
//! that the packed block of `B` stays in L2 while every row block of `A` passes it (a weight
//! gradient over a batch of 2,080 rows packs 2 MB of `B`, which streamed from L3 once per row
//! block before); a tile stores its raw sums after a block and reloads them for the next, so an
//! entry is still one FMA chain over `k` in order and the bits do not depend on the blocking.
//! Narrow products (`n <= 4`: the output layers and their weight gradients) take dot-product or
//! axpy loops instead of padding `n` to a panel.
//!
//! Every path sums in a fixed order that depends only on the shapes, so results are bit-identical
//! from run to run and independent of other threads. The two SIMD kernels also sum in the *same*
//! order: a tiled entry is one FMA chain over `k` in order, an axpy entry likewise, and the AVX2
//! dot product reproduces the AVX-512 one's 16-lane partial sums and reduction tree; so AVX2 and
//! AVX-512 machines give bit-identical products (the tests check both against one scalar model).
//! `matrixmultiply` sums differently.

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

/// An implementation of [`gemm`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// 12 x 32 register tiles (x86_64 with AVX-512F).
    Avx512,
    /// 6 x 16 register tiles (x86_64 with AVX2 and FMA); sums like [`Kernel::Avx512`].
    Avx2,
    /// `matrixmultiply` and a scalar epilogue (any CPU).
    Portable,
}

impl Kernel {
    /// Fastest first.
    pub(crate) const ALL: [Kernel; 3] = [Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    /// The fastest kernel this CPU runs.
    pub(crate) fn detect() -> Kernel {
        Kernel::ALL
            .into_iter()
            .find(|k| k.is_supported())
            .unwrap_or(Kernel::Portable)
    }

    /// Whether this CPU has the instructions the kernel needs.
    pub(crate) fn is_supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            Kernel::Portable => true,
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// `C = A B` followed by `epi`; `A` and `B` may have any strides (transposed views), `C` must be
/// in standard (row-major, contiguous) layout.
pub(crate) fn gemm(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    c: &mut ArrayViewMut2<f32>,
    epi: Epilogue,
) {
    gemm_on(Kernel::detect(), a, b, c, epi);
}

/// [`gemm`] on a given kernel, which this CPU must support (panics otherwise).
pub(crate) fn gemm_on(
    kernel: Kernel,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    c: &mut ArrayViewMut2<f32>,
    epi: Epilogue,
) {
    gemm_in_blocks(kernel, a, b, c, epi, K_BLOCK);
}

/// [`gemm_on`] with the SIMD kernels' `k` cut into blocks of `k_block` entries (`usize::MAX`:
/// one block; `bench nn` compares both). The result does not depend on `k_block`.
pub(crate) fn gemm_in_blocks(
    kernel: Kernel,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    c: &mut ArrayViewMut2<f32>,
    epi: Epilogue,
    k_block: usize,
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
    assert!(
        kernel.is_supported(),
        "{kernel:?} needs instructions this CPU lacks"
    );
    if m == 0 || n == 0 {
        return;
    }
    match kernel {
        // SAFETY (both arms): the CPU supports the kernel's instructions (asserted above), the
        // shapes agree and `C` is standard layout (asserted above): `tiled`'s contract.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { tiled::<avx512::Avx512>(a, b, c, epi, k_block) },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { tiled::<avx2::Avx2>(a, b, c, epi, k_block) },
        _ => {
            ndarray::linalg::general_mat_mul(1.0, &a, &b, 0.0, c);
            apply_epilogue(c, epi);
        }
    }
}

/// The epilogue as a separate pass (the portable path and the narrow SIMD paths).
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

/// Products with at most this many columns take the narrow paths.
const NARROW: usize = 4;

/// Rows of `B` (entries of `k`) per packed block: 256 x 256 columns are 256 KB, within the L2 of
/// both machine kinds (512 KB on AMD Zen 3, 1-2 MB on recent Xeons).
pub(crate) const K_BLOCK: usize = 256;

/// The epilogue of one register tile with raw pointers: `bias` at the tile's first column,
/// `grad_of` at the tile's first entry with row stride `ld_grad` (null when absent); with
/// `accumulate` the sums start from the tile's stored entries (the previous `k` block's raw
/// sums) instead of zero.
#[derive(Clone, Copy)]
struct Tile {
    bias: *const f32,
    relu: bool,
    grad_of: *const f32,
    ld_grad: usize,
    accumulate: bool,
}

impl Tile {
    /// A tile of a block that is not the last: raw sums, no epilogue.
    const RAW: Tile = Tile {
        bias: std::ptr::null(),
        relu: false,
        grad_of: std::ptr::null(),
        ld_grad: 0,
        accumulate: false,
    };
}

/// A tile's rows of `A`: element `(i, kk)` at `ptr[i * ri + kk * rk]`.
#[derive(Clone, Copy)]
struct Rows {
    ptr: *const f32,
    ri: usize,
    rk: usize,
}

/// The instruction-set parts of a register-tiled kernel, driven by [`tiled`].
///
/// # Safety
/// Every method needs a CPU with the implementor's instruction set.
trait Tiles {
    /// Rows of `A` per register tile.
    const MR: usize;
    /// Columns of `B` per register tile and per packed panel.
    const NR: usize;

    /// Packs `B` (`k x n`) into `ceil(n / NR)` panels of `k x NR` floats, zero padded.
    ///
    /// # Safety
    /// The CPU supports the instruction set; `dst` is 64-byte aligned and valid for
    /// `ceil(n / NR) * k * NR` floats; `NR` floats are a multiple of 64 bytes or `NR` is 16.
    unsafe fn pack_b(b: ArrayView2<f32>, dst: *mut f32);

    /// One `rows x NR` tile of `C` over `k` (a block's): `b` is the packed panel (`k x NR`),
    /// `c` the tile's first entry with row stride `ldc` (read first with `t.accumulate`); only
    /// the first `cols` columns are stored, with the epilogue `t`.
    ///
    /// # Safety
    /// The CPU supports the instruction set; `1 <= rows <= MR`, `1 <= cols <= NR`; `a` is valid
    /// for reads of `rows x k` elements, `b` (aligned as `pack_b` leaves it) for `k x NR`
    /// floats, `c` for reads and writes of `rows` rows of `cols` floats at stride `ldc`; `t`'s pointers
    /// are null or valid for `cols` floats (bias) and `rows` rows of `cols` floats at stride
    /// `ld_grad` (grad_of).
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile(
        rows: usize,
        k: usize,
        a: Rows,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        cols: usize,
        t: Tile,
    );

    /// `C = A B` for `A` with unit column stride and `n <= NARROW`, no epilogue.
    ///
    /// # Safety
    /// The CPU supports the instruction set; `A`'s column stride is 1; shapes agree and `C` is
    /// standard layout.
    unsafe fn narrow_dot(
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        c: &mut ArrayViewMut2<f32>,
        scratch: &mut Vec<f32>,
    );

    /// `C = A B` for `A` with unit row stride and `n <= NARROW`, no epilogue.
    ///
    /// # Safety
    /// The CPU supports the instruction set; `A`'s row stride is 1; shapes agree and `C` is
    /// standard layout.
    unsafe fn narrow_axpy(
        a: ArrayView2<f32>,
        b: ArrayView2<f32>,
        c: &mut ArrayViewMut2<f32>,
        scratch: &mut Vec<f32>,
    );
}

/// [`gemm`] on the register-tiled kernel `T`.
///
/// # Safety
/// The CPU supports `T`'s instruction set; `b.nrows() == a.ncols()`, `c` is `a.nrows() x
/// b.ncols()` in standard layout, `epi.bias` (if any) has `b.ncols()` entries and
/// `epi.relu_grad_of` (if any) has `c`'s shape; `k` is cut into blocks of `k_block` entries.
unsafe fn tiled<T: Tiles>(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    c: &mut ArrayViewMut2<f32>,
    epi: Epilogue,
    k_block: usize,
) {
    let (m, k) = a.dim();
    let n = b.ncols();
    let (ars, acs) = (a.strides()[0], a.strides()[1]);
    if k == 0 {
        // An empty sum: the tile kernels would store `epi` applied to zeros.
        c.fill(0.0);
        apply_epilogue(c, epi);
        return;
    }
    if n <= NARROW && (acs == 1 || ars == 1) {
        PACKS.with_borrow_mut(|p| {
            if acs == 1 {
                T::narrow_dot(a, b, c, &mut p.narrow);
            } else {
                T::narrow_axpy(a, b, c, &mut p.narrow);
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
            tiled::<T>(a, b, c, plain, k_block);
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
    let panels = n.div_ceil(T::NR);
    let kc = k_block.clamp(1, k);
    let cptr = c.as_mut_ptr();
    PACKS.with_borrow_mut(|p| {
        let bp = floats(&mut p.b, panels * kc * T::NR);
        let ap = floats(&mut p.a, T::MR * kc);
        for k0 in (0..k).step_by(kc) {
            let kb = kc.min(k - k0);
            let last = k0 + kb == k;
            T::pack_b(b.slice(ndarray::s![k0..k0 + kb, ..]), bp);
            let a = a.slice(ndarray::s![.., k0..k0 + kb]);
            for i0 in (0..m).step_by(T::MR) {
                let rows = T::MR.min(m - i0);
                // The kernels broadcast one element of A at a time: rows strided in memory are
                // as good as packed ones, so only A with neither stride 1 is packed. The row
                // block stays in L1 while the panels of B's block (in L2) pass it.
                let block = if acs == 1 && ars > 0 {
                    Rows {
                        ptr: a.as_ptr().offset(i0 as isize * ars),
                        ri: ars as usize,
                        rk: 1,
                    }
                } else if ars == 1 && acs > 0 {
                    Rows {
                        ptr: a.as_ptr().add(i0),
                        ri: 1,
                        rk: acs as usize,
                    }
                } else {
                    pack_a(a, i0, rows, ap);
                    Rows {
                        ptr: ap,
                        ri: 1,
                        rk: rows,
                    }
                };
                for pj in 0..panels {
                    let j0 = pj * T::NR;
                    let cols = T::NR.min(n - j0);
                    let epilogue = Tile {
                        bias: epi.bias.map_or(std::ptr::null(), |b| b.as_ptr().add(j0)),
                        relu: epi.relu,
                        grad_of: if grad_of.is_null() {
                            grad_of
                        } else {
                            grad_of.add(i0 * ld_grad + j0)
                        },
                        ld_grad,
                        accumulate: false,
                    };
                    let tile = Tile {
                        accumulate: k0 > 0,
                        ..if last { epilogue } else { Tile::RAW }
                    };
                    let bpanel = bp.add(pj * kb * T::NR);
                    T::tile(
                        rows,
                        kb,
                        block,
                        bpanel,
                        cptr.add(i0 * n + j0),
                        n,
                        cols,
                        tile,
                    );
                }
            }
        }
    });
}

/// Packs rows `i0..i0 + rows` of `A` as `k` groups of `rows` floats (`dst[kk * rows + i]`).
///
/// # Safety
/// `i0 + rows <= a.nrows()` and `dst` is valid for writes of `rows * a.ncols()` floats.
unsafe fn pack_a(a: ArrayView2<f32>, i0: usize, rows: usize, dst: *mut f32) {
    let block = a.slice(ndarray::s![i0..i0 + rows, ..]);
    if a.strides()[0] == 1 {
        // Columns contiguous (a transposed row-major matrix): read along them.
        for (kk, col) in block.columns().into_iter().enumerate() {
            for (i, &x) in col.iter().enumerate() {
                *dst.add(kk * rows + i) = x;
            }
        }
    } else {
        for (i, row) in block.rows().into_iter().enumerate() {
            for (kk, &x) in row.iter().enumerate() {
                *dst.add(kk * rows + i) = x;
            }
        }
    }
}

/// Packs the panels of a `B` whose rows are not contiguous (a transposed row-major matrix: its
/// columns are) by reading along its columns, zero padding the last panel.
///
/// # Safety
/// `dst` is valid for writes of `ceil(n / nr) * k * nr` floats.
unsafe fn pack_b_by_columns(b: ArrayView2<f32>, nr: usize, dst: *mut f32) {
    let (k, n) = b.dim();
    for pj in 0..n.div_ceil(nr) {
        let j0 = pj * nr;
        let cols = nr.min(n - j0);
        let panel = dst.add(pj * k * nr);
        if cols < nr {
            std::ptr::write_bytes(panel, 0, k * nr);
        }
        for j in 0..cols {
            for (kk, &x) in b.column(j0 + j).iter().enumerate() {
                *panel.add(kk * nr + j) = x;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::*;
    use std::arch::x86_64::*;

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
                        let v = _mm512_fmadd_ps(
                            s,
                            _mm512_loadu_ps(col.add(16 * q)),
                            _mm512_loadu_ps(o),
                        );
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
}

/// `C[i, j] = ct[j * m + i]`: the narrow axpy paths' scratch, transposed into `C` (`m x n`).
///
/// # Safety
/// `ct` is valid for `n * m` floats and `c` is `m x n` in standard layout.
unsafe fn transpose_into(ct: *const f32, n: usize, m: usize, c: &mut ArrayViewMut2<f32>) {
    let cptr = c.as_mut_ptr();
    for i in 0..m {
        for j in 0..n {
            *cptr.add(i * n + j) = *ct.add(j * m + i);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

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
                        let v =
                            _mm256_fmadd_ps(s, _mm256_loadu_ps(col.add(8 * q)), _mm256_loadu_ps(o));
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
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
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
}
