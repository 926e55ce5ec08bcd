//! The driver both register-tiled kernels share: a tile's rows of `A` are read in place when
//! either of `A`'s strides is 1 and packed otherwise; `k` is cut into blocks of [`K_BLOCK`] so
//! that the packed block of `B` stays in L2 while every row block of `A` passes it (a weight
//! gradient over a batch of 2,080 rows packs 2 MB of `B`, which streamed from L3 once per row
//! block before); a tile stores its raw sums after a block and reloads them for the next, so an
//! entry is still one FMA chain over `k` in order and the bits do not depend on the blocking.
//! Narrow products (`n <= 4`: the output layers and their weight gradients) take dot-product or
//! axpy loops instead of padding `n` to a panel. The instruction-set parts are the [`Tiles`]
//! implementations of `avx512.rs` and `avx2.rs`.

use std::cell::RefCell;

use ndarray::{ArrayView2, ArrayViewMut2};

use super::gemm::{apply_epilogue, Epilogue};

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
pub(super) const NARROW: usize = 4;

/// Rows of `B` (entries of `k`) per packed block: 256 x 256 columns are 256 KB, within the L2 of
/// both machine kinds (512 KB on AMD Zen 3, 1-2 MB on recent Xeons).
pub const K_BLOCK: usize = 256;

/// The epilogue of one register tile with raw pointers: `bias` at the tile's first column,
/// `grad_of` at the tile's first entry with row stride `ld_grad` (null when absent); with
/// `accumulate` the sums start from the tile's stored entries (the previous `k` block's raw
/// sums) instead of zero.
#[derive(Clone, Copy)]
pub(super) struct Tile {
    pub(super) bias: *const f32,
    pub(super) relu: bool,
    pub(super) grad_of: *const f32,
    pub(super) ld_grad: usize,
    pub(super) accumulate: bool,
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
pub(super) struct Rows {
    pub(super) ptr: *const f32,
    pub(super) ri: usize,
    pub(super) rk: usize,
}

/// The instruction-set parts of a register-tiled kernel, driven by [`tiled`].
///
/// # Safety
/// Every method needs a CPU with the implementor's instruction set.
pub(super) trait Tiles {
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

/// [`gemm`](super::gemm) on the register-tiled kernel `T`.
///
/// # Safety
/// The CPU supports `T`'s instruction set; `b.nrows() == a.ncols()`, `c` is `a.nrows() x
/// b.ncols()` in standard layout, `epi.bias` (if any) has `b.ncols()` entries and
/// `epi.relu_grad_of` (if any) has `c`'s shape; `k` is cut into blocks of `k_block` entries.
pub(super) unsafe fn tiled<T: Tiles>(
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
pub(super) unsafe fn pack_b_by_columns(b: ArrayView2<f32>, nr: usize, dst: *mut f32) {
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

/// `C[i, j] = ct[j * m + i]`: the narrow axpy paths' scratch, transposed into `C` (`m x n`).
///
/// # Safety
/// `ct` is valid for `n * m` floats and `c` is `m x n` in standard layout.
pub(super) unsafe fn transpose_into(
    ct: *const f32,
    n: usize,
    m: usize,
    c: &mut ArrayViewMut2<f32>,
) {
    let cptr = c.as_mut_ptr();
    for i in 0..m {
        for j in 0..n {
            *cptr.add(i * n + j) = *ct.add(j * m + i);
        }
    }
}
