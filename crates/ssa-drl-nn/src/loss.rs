//! Losses: mean squared error and its gradient.

use ndarray::{Array2, ArrayView2, Zip};

/// Mean squared error `mean((y - t)^2)` over all entries and its gradient with respect to `y`,
/// `2 (y - t) / n`.
pub fn mse(y: ArrayView2<f32>, target: ArrayView2<f32>) -> (f32, Array2<f32>) {
    assert_eq!(y.dim(), target.dim(), "shapes");
    let n = y.len() as f32;
    let mut grad = Array2::zeros(y.dim());
    let mut sum = 0.0_f64;
    Zip::from(&mut grad)
        .and(&y)
        .and(&target)
        .for_each(|g, &y, &t| {
            let d = y - t;
            sum += (d as f64) * (d as f64);
            *g = 2.0 * d / n;
        });
    ((sum / n as f64) as f32, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn mse_value_and_gradient_match_finite_differences() {
        let y = array![[0.5_f32, -1.0], [2.0, 0.25]];
        let t = array![[0.0_f32, 1.0], [1.5, 0.25]];
        let (l, g) = mse(y.view(), t.view());
        assert!((l - (0.25 + 4.0 + 0.25) / 4.0).abs() < 1e-6);
        let h = 1e-3_f32;
        for (r, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let mut yp = y.clone();
            yp[[r, c]] += h;
            let up = mse(yp.view(), t.view()).0;
            yp[[r, c]] -= 2.0 * h;
            let down = mse(yp.view(), t.view()).0;
            let fd = (up - down) / (2.0 * h);
            assert!(
                (fd - g[[r, c]]).abs() < 1e-3,
                "[{r},{c}] {fd} vs {}",
                g[[r, c]]
            );
        }
    }
}
