//! Small statistics used by the figures: the paper's moving average (window 8), mean and sample
//! standard deviation, quartiles for box plots, and the Pearson correlation coefficient (PCC) of
//! the robustness experiment.

/// The paper smooths reward curves with a moving average of window 8.
pub const REWARD_WINDOW: usize = 8;

/// Trailing moving average: element i is the mean of the last `window` values up to i (fewer at
/// the start, so the curve starts at the first episode instead of the eighth).
pub fn moving_average(values: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    (0..values.len())
        .map(|i| {
            let from = (i + 1).saturating_sub(window);
            let part = &values[from..=i];
            part.iter().sum::<f64>() / part.len() as f64
        })
        .collect()
}

/// Mean and sample standard deviation (ddof 1; 0 for a single value). None for no values.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() == 1 {
        return Some((mean, 0.0));
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Some((mean, var.sqrt()))
}

/// Minimum, first quartile, median, third quartile, maximum (linear interpolation between
/// order statistics). None for no values.
pub fn five_numbers(values: &[f64]) -> Option<[f64; 5]> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let pos = p * (sorted.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
    };
    Some([
        sorted[0],
        q(0.25),
        q(0.5),
        q(0.75),
        sorted[sorted.len() - 1],
    ])
}

/// Pearson correlation coefficient of two sequences over their common length. None when fewer
/// than two points or either is constant (the PCC is undefined then).
pub fn pcc(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let (a, b) = (&a[..n], &b[..n]);
    let ma = a.iter().sum::<f64>() / n as f64;
    let mb = b.iter().sum::<f64>() / n as f64;
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 {
        return None;
    }
    Some(cov / (va * vb).sqrt())
}

/// The decline of protect times from Shield-DRL to SSA-DRL, (|Sh| - |SSA|) / |Sh| x 100 (%),
/// signed: negative where SSA-DRL protects more. The paper's comparison (`tablecompare`) is its
/// absolute value, which hides that case. None when the Shield-DRL count is 0.
pub fn decline_percent(ssa: f64, shield: f64) -> Option<f64> {
    if shield == 0.0 {
        return None;
    }
    Some((shield.abs() - ssa.abs()) / shield.abs() * 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_is_trailing_with_a_short_start() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0];
        let m = moving_average(&v, 8);
        assert_eq!(m[0], 1.0);
        assert_eq!(m[1], 1.5);
        assert_eq!(m[7], 4.5);
        assert_eq!(m[9], (3..=10).sum::<i32>() as f64 / 8.0);
    }

    #[test]
    fn mean_std_five_numbers_pcc_and_decline() {
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert_eq!(m, 5.0);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[3.0]), Some((3.0, 0.0)));
        assert_eq!(mean_std(&[]), None);
        assert_eq!(
            five_numbers(&[5.0, 1.0, 3.0, 2.0, 4.0]),
            Some([1.0, 2.0, 3.0, 4.0, 5.0])
        );
        assert!((pcc(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]).unwrap() - 0.99795).abs() < 1e-4);
        assert_eq!(pcc(&[1.0, 2.0], &[3.0, -1.0]), Some(-1.0));
        assert_eq!(pcc(&[1.0, 1.0], &[1.0, 2.0]), None);
        // The paper's Table tablecompare, section 1 up, SAC training: 24.18 vs 24.69 -> 2.06 %.
        assert!((decline_percent(24.18, 24.69).unwrap() - 2.07).abs() < 0.01);
        // SSA-DRL protecting more is a negative decline, not the paper's positive |...|.
        assert_eq!(decline_percent(15.0, 10.0), Some(-50.0));
        assert_eq!(decline_percent(1.0, 0.0), None);
    }
}
