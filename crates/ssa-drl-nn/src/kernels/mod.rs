//! The SIMD kernels of the networks and the one CPU-feature detection that picks them: every
//! hot loop of [`crate`] runs on the [`Kernel`] that [`Kernel::detect`] probes once per process.
//!
//! - [`gemm`](fn@gemm): the single-threaded f32 matrix multiply of a batched layer with its
//!   epilogue (bias, ReLU, ReLU derivative) fused into the store; the portable path and the
//!   dispatch live in `gemm.rs`, the blocking and packing driver in `tiled.rs`;
//! - `vec_mat_acc`: the batch-1 product `y += x W` of `Mlp::forward_one`;
//! - `elementwise`: Adam's update and the soft target update, the scalar loops compiled for
//!   the wider vector units;
//! - `avx512.rs` and `avx2.rs`: the instruction-set parts (register tiles, dot products, the
//!   batch-1 blocks).
//!
//! Every kernel sums in an order fixed by the shapes alone, and the AVX2 kernels reproduce the
//! AVX-512 ones' order, so AVX2 and AVX-512 machines give bit-identical results (the tests check
//! both against one scalar model). Only the portable path (`matrixmultiply`, separate multiply
//! and add) rounds differently.

// The AVX-512 intrinsics are stable since Rust 1.89: the crate's `rust-version`.

use std::sync::OnceLock;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod elementwise;
mod gemm;
mod tiled;
mod vec_mat;

pub(crate) use elementwise::{adam_update, soft_update, AdamCoefficients};
pub use gemm::{gemm, gemm_in_blocks, gemm_on, Epilogue};
pub use tiled::K_BLOCK;
pub(crate) use vec_mat::vec_mat_acc;

/// An instruction set the kernels are written for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// 12 x 32 register tiles (x86_64 with AVX-512F).
    Avx512 = 0,
    /// 6 x 16 register tiles (x86_64 with AVX2 and FMA); sums like [`Kernel::Avx512`].
    Avx2 = 1,
    /// `matrixmultiply` and scalar loops (any CPU).
    Portable = 2,
}

impl Kernel {
    /// Fastest first.
    pub const ALL: [Kernel; 3] = [Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    /// The fastest kernel this CPU runs.
    pub fn detect() -> Kernel {
        Kernel::ALL
            .into_iter()
            .find(|k| k.is_supported())
            .unwrap_or(Kernel::Portable)
    }

    /// Whether this CPU has the instructions the kernel needs (probed on the first call, then
    /// cached for the process).
    pub fn is_supported(self) -> bool {
        static SUPPORTED: OnceLock<[bool; 3]> = OnceLock::new();
        SUPPORTED.get_or_init(|| Kernel::ALL.map(Kernel::probe))[self as usize]
    }

    /// Asks the CPU.
    fn probe(self) -> bool {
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

#[cfg(test)]
mod tests;
