//! `ssa_drl._core`: the distance-stepped simulator of a line's section and its post-posed shield
//! for Python. One [`Simulator`] is one episode's state; the Gymnasium classes around it
//! (`ssa_drl.TrainEnv`, `ssa_drl.ShieldWrapper`) are Python. Every error of the Rust library
//! (unknown section, bad settings or spec, a NaN or out-of-range action) is a `ValueError` with
//! the library's message.

use std::path::Path;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use ssa_drl::observation::ObsNormalizer;
use ssa_drl::shield::{CheckedStep, Shield, ShieldConfig, ShieldState};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;

/// Gymnasium's step result: `(observation, reward, terminated, truncated, info)`.
type StepResult<'py> = (Vec<f32>, f64, bool, bool, Bound<'py, PyDict>);

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// One section of a line with its shield: reset, then step with raw or shielded actions.
#[pyclass(module = "ssa_drl._core")]
struct Simulator {
    shield: Shield,
    norm: ObsNormalizer,
    state: ShieldState,
}

#[pymethods]
impl Simulator {
    /// `line_toml`: a line file's text (`None`: the compiled-in Chengdu Line 17); `env_json`:
    /// the pipeline's `[env]` settings as JSON (`{"dx_m": 40, "reward": {...}}`); `spec`: the
    /// shield's LTL text (`None`: the paper's).
    #[new]
    #[pyo3(signature = (section, line_toml=None, env_json="{}", spec=None))]
    fn new(
        section: &str,
        line_toml: Option<&str>,
        env_json: &str,
        spec: Option<String>,
    ) -> PyResult<Simulator> {
        let line = match line_toml {
            Some(text) => Line::parse(text, Path::new("<line>")).map_err(value_error)?,
            None => Line::shipped(),
        };
        let section = line.section(section).map_err(value_error)?;
        let config: EnvConfig = serde_json::from_str(env_json)
            .map_err(|e| value_error(format!("env settings: {e}")))?;
        let env = TrainEnv::new(section, line.vehicle(), &config).map_err(value_error)?;
        let shield_config = ShieldConfig {
            spec: spec.unwrap_or_else(|| ShieldConfig::default().spec),
            ..ShieldConfig::default()
        };
        let shield = Shield::new(&env, &shield_config).map_err(value_error)?;
        let norm = ObsNormalizer::new(&env);
        let state = shield.initial_state();
        Ok(Simulator {
            shield,
            norm,
            state,
        })
    }

    /// Back to the section's start at rest: `(observation, info)`.
    fn reset<'py>(&mut self, py: Python<'py>) -> PyResult<(Vec<f32>, Bound<'py, PyDict>)> {
        self.state = self.shield.initial_state();
        let info = PyDict::new(py);
        state_info(&info, &self.state)?;
        Ok((self.observation(), info))
    }

    /// One step with `action` as given (`shielded = False`) or behind the shield: `(observation,
    /// reward, terminated, truncated, info)`; `info["intervention"]` says why an action was
    /// replaced (`None` if it was not).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: f64,
        shielded: bool,
    ) -> PyResult<StepResult<'py>> {
        if self.state.env.done {
            return Err(PyRuntimeError::new_err(
                "the episode has ended: call reset() first",
            ));
        }
        let info = PyDict::new(py);
        let executed = if shielded {
            let decision = self
                .shield
                .decide(&self.state, action)
                .map_err(value_error)?;
            match &decision.intervention {
                Some(i) => {
                    let d = PyDict::new(py);
                    d.set_item("reason", i.reason())?;
                    d.set_item("clause", &i.clause_text)?;
                    d.set_item("proposed_action", i.original_action)?;
                    d.set_item("executed_action", i.chosen_action)?;
                    d.set_item("safe_actions", i.n_safe)?;
                    d.set_item("step", i.step)?;
                    info.set_item("intervention", d)?;
                }
                None => info.set_item("intervention", py.None())?,
            }
            decision.action
        } else {
            action
        };
        let checked = self
            .shield
            .check(&self.state, executed)
            .map_err(value_error)?;
        step_info(&info, &checked, executed)?;
        self.state = checked.next;
        state_info(&info, &self.state)?;
        let s = &checked.step;
        Ok((
            self.observation(),
            s.reward.total,
            s.terminal,
            s.truncated && !s.terminal,
            info,
        ))
    }

    /// The section's scheduled running time (s).
    #[getter]
    fn scheduled_time_s(&self) -> f64 {
        self.shield.env().scheduled_time_s()
    }

    /// Steps in an episode.
    #[getter]
    fn n_steps(&self) -> u32 {
        self.shield.env().n_steps()
    }
}

impl Simulator {
    fn observation(&self) -> Vec<f32> {
        self.norm.observe(&self.state.env).to_vec()
    }
}

fn state_info(info: &Bound<'_, PyDict>, s: &ShieldState) -> PyResult<()> {
    info.set_item("step", s.env.step)?;
    info.set_item("loc_m", s.env.loc_m)?;
    info.set_item("vel_mps", s.env.vel_mps)?;
    info.set_item("time_s", s.env.time_s)?;
    info.set_item("monitor_state", s.q.0)
}

fn step_info(info: &Bound<'_, PyDict>, c: &CheckedStep, executed: f64) -> PyResult<()> {
    let s = &c.step;
    info.set_item("action", executed)?;
    info.set_item("mode", s.mode.as_str())?;
    info.set_item("energy_traction_kwh", s.energy_traction_kwh)?;
    info.set_item("energy_regen_kwh", s.energy_regen_kwh)?;
    info.set_item("overspeed", s.overspeed)?;
    info.set_item("limit_kmh", s.limit_mps * 3.6)?;
    info.set_item("dt_s", s.dt_s)?;
    info.set_item("reward_energy", s.reward.energy)?;
    info.set_item("reward_time", s.reward.time)?;
    info.set_item("reward_comfort", s.reward.comfort)?;
    info.set_item("labels", c.labels.to_string())?;
    info.set_item("safe", c.verdict.is_safe())
}

/// The section ids of the compiled-in line, in file order.
#[pyfunction]
fn sections() -> Vec<String> {
    Line::shipped()
        .sections()
        .iter()
        .map(|s| s.id.clone())
        .collect()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Simulator>()?;
    m.add_function(wrap_pyfunction!(sections, m)?)?;
    Ok(())
}
