//! Adam's update and the soft target update: element-wise, so the vector width never changes a
//! result; the scalar loops are compiled once more for each SIMD [`Kernel`] so that LLVM
//! vectorises them with its wider registers.

use super::Kernel;

/// One Adam step's constants (`AdamConfig` with the step's bias corrections folded in).
#[derive(Clone, Copy)]
pub(crate) struct AdamCoefficients {
    pub(crate) beta1: f32,
    pub(crate) beta2: f32,
    pub(crate) step_size: f32,
    pub(crate) inv_sqrt_bc2: f32,
    pub(crate) eps: f32,
}

/// Adam's update of one parameter tensor `p` from its gradient `g` and moments `m`, `v`.
pub(crate) fn adam_update(
    c: AdamCoefficients,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    match Kernel::detect() {
        // SAFETY: `detect` returns only kernels this CPU supports.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { adam_avx512(c, p, g, m, v) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { adam_avx2(c, p, g, m, v) },
        _ => adam_portable(c, p, g, m, v),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn adam_avx2(c: AdamCoefficients, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    adam_portable(c, p, g, m, v);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn adam_avx512(c: AdamCoefficients, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    adam_portable(c, p, g, m, v);
}

#[inline(always)]
fn adam_portable(c: AdamCoefficients, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = c.beta1 * *m + (1.0 - c.beta1) * g;
        *v = c.beta2 * *v + (1.0 - c.beta2) * g * g;
        let denom = v.sqrt() * c.inv_sqrt_bc2 + c.eps;
        *p -= c.step_size * *m / denom;
    }
}

/// `t <- tau o + (1 - tau) t`, element by element.
pub(crate) fn soft_update(t: &mut [f32], o: &[f32], tau: f32) {
    match Kernel::detect() {
        // SAFETY: `detect` returns only kernels this CPU supports.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { soft_update_avx512(t, o, tau) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { soft_update_avx2(t, o, tau) },
        _ => soft_update_portable(t, o, tau),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn soft_update_avx2(t: &mut [f32], o: &[f32], tau: f32) {
    soft_update_portable(t, o, tau);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn soft_update_avx512(t: &mut [f32], o: &[f32], tau: f32) {
    soft_update_portable(t, o, tau);
}

#[inline(always)]
fn soft_update_portable(t: &mut [f32], o: &[f32], tau: f32) {
    for (t, &o) in t.iter_mut().zip(o) {
        *t = tau * o + (1.0 - tau) * *t;
    }
}
