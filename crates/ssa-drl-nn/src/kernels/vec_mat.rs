//! The batch-1 product `y += x W` of `Mlp::forward_one` (a batch of one would pack whole weight
//! matrices for one row in the matrix multiply).

use super::Kernel;

/// `y += x W` for a row vector `x` and row-major `W` (`x.len() x outputs`), as a sum of scaled
/// rows (no reductions, so vector width does not change the result). With AVX-512F or AVX2 + FMA
/// every output is one FMA chain over the inputs in order (the same bits on both); the portable
/// loop rounds the product and the sum apart.
pub(crate) fn vec_mat_acc(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    vec_mat_acc_on(Kernel::detect(), x, w, outputs, y);
}

/// [`vec_mat_acc`] on a given kernel, which this CPU must support (panics otherwise).
pub(super) fn vec_mat_acc_on(kernel: Kernel, x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    assert!(
        kernel.is_supported(),
        "{kernel:?} needs instructions this CPU lacks"
    );
    match kernel {
        // SAFETY: the CPU supports the kernel's instructions (asserted above).
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { super::avx512::vec_mat_acc(x, w, outputs, y) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { super::avx2::vec_mat_acc(x, w, outputs, y) },
        _ => portable(x, w, outputs, y),
    }
}

#[inline(always)]
fn portable(x: &[f32], w: &[f32], outputs: usize, y: &mut [f32]) {
    for (xi, row) in x.iter().zip(w.chunks_exact(outputs)) {
        for (yj, wij) in y.iter_mut().zip(row) {
            *yj += xi * wij;
        }
    }
}
