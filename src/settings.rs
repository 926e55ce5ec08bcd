//! What the settings sections of the user's files share: a problem named by its full dotted key
//! (`sac.actor_lr: -1 must be a positive learning rate`), and the checks that turn a written
//! number into a config value. Each section's settings type lives beside the config it
//! validates into (`agents::settings`, `ssa::settings`, `shield::ShieldConfig`); the pipeline
//! composes them.

/// A problem with one key: the full dotted key and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub key: String,
    pub problem: String,
}

pub fn problem(key: &str, problem: impl Into<String>) -> Problem {
    Problem {
        key: key.to_string(),
        problem: problem.into(),
    }
}

pub type Checked<T> = Result<T, Problem>;

/// An f32 default as the f64 its decimal text means (`1e-5`, not `9.99999974e-6`), so defaults
/// read in the canonical TOML as the paper writes them and round-trip to the same f32.
pub fn widen(x: f32) -> f64 {
    x.to_string().parse().expect("an f32 prints as a number")
}

pub fn positive(key: &str, x: f64) -> Checked<f64> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must be positive")))
    }
}

/// A positive learning rate that is still positive as f32.
pub fn learning_rate(key: &str, x: f64) -> Checked<f32> {
    let lr = x as f32;
    if x.is_finite() && lr.is_finite() && lr > 0.0 {
        Ok(lr)
    } else {
        Err(problem(
            key,
            format!("{x} must be a positive learning rate"),
        ))
    }
}

pub fn non_negative(key: &str, x: f64) -> Checked<f64> {
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must be finite and non-negative")))
    }
}

pub fn unit_interval(key: &str, x: f64) -> Checked<f64> {
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must lie in [0, 1]")))
    }
}

pub fn count(key: &str, n: i64, at_least: i64) -> Checked<u32> {
    if n < at_least {
        return Err(problem(key, format!("{n} must be at least {at_least}")));
    }
    u32::try_from(n).map_err(|_| problem(key, format!("{n} is too large")))
}

pub fn layers(key: &str, sizes: &[i64]) -> Checked<Vec<usize>> {
    sizes
        .iter()
        .enumerate()
        .map(|(i, &n)| count(&format!("{key}[{i}]"), n, 1).map(|n| n as usize))
        .collect()
}

pub fn soft_update(key: &str, tau: f64) -> Checked<f32> {
    if tau > 0.0 && tau <= 1.0 {
        Ok(tau as f32)
    } else {
        Err(problem(key, format!("{tau} must lie in (0, 1]")))
    }
}
