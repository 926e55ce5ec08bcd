//! `C = A B` with the layer's epilogue (bias, ReLU, or the ReLU derivative of a stored
//! activation) fused into the store, so that a layer is one pass over its output instead of
//! three (bias broadcast, multiply, activation): the entry points, the dispatch to a [`Kernel`]
//! and the portable path.
//!
//! Three kernels, picked at run time ([`Kernel::detect`]), one binary:
//! - AVX-512F: `B` packed into 32-column panels (zero padded), 12 x 32 register tiles (24
//!   accumulators);
//! - AVX2 + FMA: 16-column panels, 6 x 16 register tiles (12 accumulators of the 16 registers);
//! - elsewhere `matrixmultiply` (through `ndarray::linalg::general_mat_mul`) and a scalar
//!   epilogue.
//!
//! Both SIMD kernels share one driver (`tiled.rs`). Every path sums in a fixed order that
//! depends only on the shapes, so results are bit-identical from run to run and independent of
//! other threads. The two SIMD kernels also sum in the *same* order: a tiled entry is one FMA
//! chain over `k` in order, an axpy entry likewise, and the AVX2 dot product reproduces the
//! AVX-512 one's 16-lane partial sums and reduction tree. `matrixmultiply` sums differently.

use ndarray::{ArrayView2, ArrayViewMut2};

use super::tiled::{tiled, K_BLOCK};
use super::Kernel;
#[cfg(target_arch = "x86_64")]
use super::{avx2::Avx2, avx512::Avx512};

/// What the store does with the product `P = A B` (in this order).
#[derive(Debug, Clone, Copy, Default)]
pub struct Epilogue<'a> {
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
pub fn gemm(a: ArrayView2<f32>, b: ArrayView2<f32>, c: &mut ArrayViewMut2<f32>, epi: Epilogue) {
    gemm_on(Kernel::detect(), a, b, c, epi);
}

/// [`gemm`] on a given kernel, which this CPU must support (panics otherwise).
pub fn gemm_on(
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
pub fn gemm_in_blocks(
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
        Kernel::Avx512 => unsafe { tiled::<Avx512>(a, b, c, epi, k_block) },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { tiled::<Avx2>(a, b, c, epi, k_block) },
        _ => {
            ndarray::linalg::general_mat_mul(1.0, &a, &b, 0.0, c);
            apply_epilogue(c, epi);
        }
    }
}

/// The epilogue as a separate pass (the portable path and the narrow SIMD paths).
pub(super) fn apply_epilogue(c: &mut ArrayViewMut2<f32>, epi: Epilogue) {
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
