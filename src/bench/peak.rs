//! The f32 multiply-add peak of this core, measured by chains of vector FMAs in registers: the
//! ceiling the `nn` and `action` topics report their GFLOP/s against.

use std::hint::black_box;
use std::time::Instant;

use super::{quantile, Measurement};

/// The f32 multiply-add peak of this core, measured (not looked up) by [`fma_peak`].
#[derive(Debug, Clone, PartialEq)]
pub struct FmaPeak {
    /// The best run, GFLOP/s.
    pub gflops: f64,
    /// Every run's GFLOP/s, ascending.
    pub runs: Vec<f64>,
    /// The instruction set that ran (`AVX-512F` or `AVX2+FMA`).
    pub isa: &'static str,
    /// Independent FMA chains per loop iteration.
    pub chains: usize,
}

impl FmaPeak {
    /// The probe as a bench line: the runs' median and best (the p99 of 20 runs is the best).
    pub fn measurement(&self) -> Measurement {
        Measurement {
            name: format!("FMA peak ({}, {} chains)", self.isa, self.chains),
            unit: "GFLOP/s",
            median: quantile(&self.runs, 0.5),
            p99: quantile(&self.runs, 0.99),
            batches: self.runs.len(),
            calls_per_batch: 1,
            note: format!("; the peak is the best run, {:.1} GFLOP/s", self.gflops),
        }
    }
}

/// Runs of the probe; the best counts, so a run interrupted by other work on a shared machine does
/// not lower the peak.
const PEAK_RUNS: usize = 20;
/// Chains of the AVX2 probe: at least FMA latency x FMA ports on either vendor (Zen 3: 4 x 2,
/// Haswell: 5 x 2), and with the two constants within the 16 ymm registers (16 chains spill).
const AVX2_CHAINS: usize = 12;
/// Chains of the AVX-512 probe: twice latency 4 x 2 ports (Skylake-SP to Sapphire Rapids). Not
/// more: with 24, LLVM kept 9 of the accumulators on the stack (a load and a store per FMA), and
/// the probe read 87-95 GFLOP/s on a Xeon whose updates ran at 116-126 (benches/README.md); with
/// 16 all stay in registers (check with `objdump -d` on `fma_chains_avx512`).
const AVX512_CHAINS: usize = 16;

/// The f32 multiply-add peak of this core: the best of [`PEAK_RUNS`] runs of independent chains
/// of vector FMAs in registers (AVX-512F where present, else AVX2 + FMA), each chain with its own
/// initial value so that the compiler cannot merge chains. `None` without FMA units.
pub fn fma_peak() -> Option<FmaPeak> {
    #[cfg(target_arch = "x86_64")]
    {
        let measure = |run: &dyn Fn(u64) -> f32, flops_per_iter: f64, isa, chains| {
            const ITERS: u64 = 400_000;
            let mut runs: Vec<f64> = (0..PEAK_RUNS)
                .map(|_| {
                    let start = Instant::now();
                    black_box(run(black_box(ITERS)));
                    flops_per_iter * ITERS as f64 / start.elapsed().as_nanos() as f64
                })
                .collect();
            runs.sort_by(f64::total_cmp);
            FmaPeak {
                gflops: *runs.last().expect("PEAK_RUNS > 0"),
                runs,
                isa,
                chains,
            }
        };
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            let run = |n| unsafe { fma_chains_avx512::<AVX512_CHAINS>(n) };
            let flops = (AVX512_CHAINS * 16 * 2) as f64;
            return Some(measure(&run, flops, "AVX-512F", AVX512_CHAINS));
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            let run = |n| unsafe { fma_chains_avx2::<AVX2_CHAINS>(n) };
            let flops = (AVX2_CHAINS * 8 * 2) as f64;
            return Some(measure(&run, flops, "AVX2+FMA", AVX2_CHAINS));
        }
    }
    None
}

/// [`fma_peak`]'s best run in GFLOP/s.
pub fn fma_peak_gflops() -> Option<f64> {
    fma_peak().map(|p| p.gflops)
}

/// `iters` rounds of `N` independent 16-lane chains `acc = acc x + y`, chain `i` starting at
/// `1 + i / 64` (distinct, so no two chains are the same value; `acc` converges to `y / (1 - x)`,
/// never denormal). Returns the sum of the chains so that none is dead.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_chains_avx512<const N: usize>(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let mut acc: [__m512; N] = std::array::from_fn(|i| _mm512_set1_ps(1.0 + i as f32 / 64.0));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, x, y);
        }
    }
    acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
}

/// [`fma_chains_avx512`] with 8-lane AVX2 vectors.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains_avx2<const N: usize>(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut acc: [__m256; N] = std::array::from_fn(|i| _mm256_set1_ps(1.0 + i as f32 / 64.0));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm256_fmadd_ps(*a, x, y);
        }
    }
    let mut lanes = [0.0_f32; 8];
    acc.iter()
        .map(|&a| {
            _mm256_storeu_ps(lanes.as_mut_ptr(), a);
            lanes.iter().sum::<f32>()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The probe computes what it claims: `iters` steps of `acc x + y` on every chain.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fma_probe_chains_are_independent_recurrences() {
        let chain = |i: usize, iters: u64| {
            (0..iters).fold(1.0 + i as f32 / 64.0, |a, _| a.mul_add(0.999_999, 1e-7))
        };
        let want = |n: usize, lanes: f32| (0..n).map(|i| lanes * chain(i, 50)).sum::<f32>();
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: AVX2 and FMA checked above.
            let got = unsafe { fma_chains_avx2::<AVX2_CHAINS>(50) };
            assert!((got - want(AVX2_CHAINS, 8.0)).abs() < 1e-3, "{got}");
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F checked above.
            let got = unsafe { fma_chains_avx512::<AVX512_CHAINS>(50) };
            assert!((got - want(AVX512_CHAINS, 16.0)).abs() < 1e-3, "{got}");
        }
    }

    #[test]
    fn fma_peak_line_names_the_isa_and_reports_the_best_run() {
        let p = FmaPeak {
            gflops: 90.0,
            runs: (71..=90).map(f64::from).collect(),
            isa: "AVX2+FMA",
            chains: 12,
        };
        let line = p.measurement().to_string();
        assert!(
            line.starts_with("FMA peak (AVX2+FMA, 12 chains) median 80.0 GFLOP/s p99 90.0 GFLOP/s"),
            "{line}"
        );
        assert!(line.contains("best run, 90.0 GFLOP/s"), "{line}");
    }
}
