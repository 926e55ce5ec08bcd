//! The line: sections (speed limits, gradients, curves, schedules) and the vehicle, loaded from a
//! TOML line file and validated into types that cannot hold bad values.
//!
//! Loading goes raw serde structs (`deny_unknown_fields`) -> validated [`Line`]. Every rejection
//! names the file, the section, the key and the problem, e.g.
//! `line.toml: section up-7: gradient_permille: breakpoint 2788 after 2808: breakpoints must increase`.
//! Nothing here knows about stepping, rewards or learning.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::units::kmh_to_mps;
use crate::vehicle::{RawVehicle, Vehicle};

/// The line file shipped with the tool, compiled into the binary so it runs from any directory.
pub(crate) const SHIPPED_LINE_PATH: &str = "pipelines/lines/chengdu-line17.toml";
const SHIPPED_LINE_TOML: &str = include_str!("../../../pipelines/lines/chengdu-line17.toml");

#[derive(Debug, thiserror::Error)]
pub enum LineError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: {}{key}: {problem}", section_prefix(.section))]
    Invalid {
        file: PathBuf,
        section: Option<String>,
        key: String,
        problem: String,
    },
    #[error("{file}: unknown section `{id}` (known: {known})")]
    UnknownSection {
        file: PathBuf,
        id: String,
        known: String,
    },
}

fn section_prefix(section: &Option<String>) -> String {
    section
        .as_ref()
        .map(|id| format!("section {id}: "))
        .unwrap_or_default()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLine {
    default_dx_m: f64,
    vehicle: RawVehicle,
    section: Vec<RawSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSection {
    id: String,
    paper_section: u32,
    direction: String,
    from: String,
    to: String,
    length_m: f64,
    scheduled_time_s: f64,
    alternative_scheduled_time_s: Option<f64>,
    paper_max_steps: Option<u32>,
    speed_limit_kmh: Vec<[f64; 2]>,
    gradient_permille: Vec<[f64; 2]>,
    curve_radius_m: Vec<[f64; 2]>,
    recorded_traction_kwh: Option<f64>,
    recorded_regen_kwh: Option<f64>,
    recorded_net_kwh: Option<f64>,
}

/// Running direction of a section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Direction {
    Up,
    Down,
}

impl Direction {
    pub fn as_str(self) -> &'static str {
        match self {
            Direction::Up => "up",
            Direction::Down => "down",
        }
    }
}

/// A piecewise-constant profile over a section: `value_at(x)` is the value of the last breakpoint
/// at or before `x`. Validated: first breakpoint at 0, positions strictly increasing, all finite.
#[derive(Debug, Clone, PartialEq)]
pub struct StepFunction {
    positions_m: Vec<f64>,
    values: Vec<f64>,
}

impl StepFunction {
    pub fn breakpoints(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.positions_m
            .iter()
            .copied()
            .zip(self.values.iter().copied())
    }

    /// Value in force at position `x_m` (the first value before 0).
    #[inline]
    pub fn value_at(&self, x_m: f64) -> f64 {
        let i = self.positions_m.partition_point(|&p| p <= x_m);
        self.values[i.saturating_sub(1)]
    }

    /// The pieces of the profile over `[from_m, to_m)`: `(start_m, end_m, value)`, in order.
    pub fn pieces(&self, from_m: f64, to_m: f64) -> Vec<(f64, f64, f64)> {
        let mut pieces = Vec::new();
        let mut start = from_m;
        let mut value = self.value_at(from_m);
        for (p, v) in self.breakpoints() {
            if p > from_m && p < to_m {
                pieces.push((start, p, value));
                start = p;
                value = v;
            }
        }
        pieces.push((start, to_m, value));
        pieces
    }

    /// Mean of `f(value)` over `[from_m, to_m]` weighted by length (exact for a step function).
    pub(crate) fn mean_of(&self, from_m: f64, to_m: f64, f: impl Fn(f64) -> f64) -> f64 {
        let total: f64 = self
            .pieces(from_m, to_m)
            .into_iter()
            .map(|(a, b, v)| (b - a) * f(v))
            .sum();
        total / (to_m - from_m)
    }
}

/// Energies of the real recorded run of a section (kWh), where published.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecordedEnergy {
    pub traction_kwh: Option<f64>,
    pub regen_kwh: Option<f64>,
    pub net_kwh: Option<f64>,
}

/// One validated section-direction, addressed as `up-1` ... `down-8`.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    pub id: String,
    pub paper_section: u32,
    pub direction: Direction,
    pub from: String,
    pub to: String,
    pub length_m: f64,
    pub scheduled_time_s: f64,
    pub alternative_scheduled_time_s: Option<f64>,
    pub paper_max_steps: Option<u32>,
    /// Static speed limit (km/h); its last breakpoint is `(length_m, 0)`, the stopping point.
    pub speed_limit_kmh: StepFunction,
    pub gradient_permille: StepFunction,
    /// Curve radius (m), 0 = straight.
    pub curve_radius_m: StepFunction,
    pub recorded: RecordedEnergy,
    /// Distance step (m) reproducing the paper's step count: length / `paper_max_steps`, or the
    /// line's `default_dx_m` where the paper gives none.
    pub default_dx_m: f64,
}

impl Section {
    /// Static speed limit (m/s) at `x_m`; 0 at and beyond the stopping point.
    #[inline]
    pub fn speed_limit_mps(&self, x_m: f64) -> f64 {
        kmh_to_mps(self.speed_limit_kmh.value_at(x_m))
    }
}

/// A validated line file: a vehicle and its sections.
#[derive(Debug, Clone)]
pub struct Line {
    source: PathBuf,
    vehicle: Vehicle,
    sections: Vec<Section>,
}

impl Line {
    /// Reads and validates a line file.
    pub fn load(path: &Path) -> Result<Line, LineError> {
        let text = std::fs::read_to_string(path).map_err(|source| LineError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Line::parse(&text, path)
    }

    /// The text of the line file compiled into the binary.
    pub fn shipped_text() -> &'static str {
        SHIPPED_LINE_TOML
    }

    /// The line file compiled into the binary (a copy of [`SHIPPED_LINE_PATH`]).
    pub fn shipped() -> Line {
        Line::parse(SHIPPED_LINE_TOML, Path::new(SHIPPED_LINE_PATH))
            .expect("the shipped line file is validated by the test suite")
    }

    /// Parses and validates line-file text; `source` names it in errors.
    pub fn parse(text: &str, source: &Path) -> Result<Line, LineError> {
        let raw: RawLine = toml::from_str(text).map_err(|e| parse_error(text, source, &e))?;
        validate_line(raw, source)
    }

    pub fn source(&self) -> &Path {
        &self.source
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    /// The section with this id, or an error listing the known ids.
    pub fn section(&self, id: &str) -> Result<&Section, LineError> {
        self.sections
            .iter()
            .find(|s| s.id == id)
            .ok_or_else(|| LineError::UnknownSection {
                file: self.source.clone(),
                id: id.to_string(),
                known: self
                    .sections
                    .iter()
                    .map(|s| s.id.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}

/// A deserialization error, named by its key (a `[[section]]`'s by its id, like the validation's
/// errors); `toml`'s own message where the text is not TOML or the key cannot be found.
fn parse_error(text: &str, source: &Path, e: &toml::de::Error) -> LineError {
    use crate::toml_path::{locate, string_at, unlocated_message, KeyPath, Segment};
    let file = source.to_path_buf();
    let Some(at) = locate(text, e) else {
        return LineError::Parse {
            file,
            message: unlocated_message(e),
        };
    };
    if let [Segment::Key(s), Segment::Index(i), rest @ ..] = at.path.0.as_slice() {
        if s == "section" {
            let id_path = [
                Segment::Key("section".into()),
                Segment::Index(*i),
                Segment::Key("id".into()),
            ];
            let id = string_at(text, &id_path).unwrap_or_else(|| format!("#{}", i + 1));
            let key = if rest.is_empty() {
                "[[section]]".to_string()
            } else {
                KeyPath(rest.to_vec()).to_string()
            };
            return LineError::Invalid {
                file,
                section: Some(id),
                key,
                problem: at.problem,
            };
        }
    }
    LineError::Invalid {
        file,
        section: None,
        key: at.path.to_string(),
        problem: at.problem,
    }
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

fn validate_line(raw: RawLine, source: &Path) -> Result<Line, LineError> {
    let file = source.to_path_buf();
    let line_err = |key: &str, problem: String| LineError::Invalid {
        file: file.clone(),
        section: None,
        key: key.to_string(),
        problem,
    };
    if !(raw.default_dx_m.is_finite() && raw.default_dx_m > 0.0) {
        return Err(line_err(
            "default_dx_m",
            format!("{} must be a positive number of metres", raw.default_dx_m),
        ));
    }
    let vehicle = Vehicle::validate(raw.vehicle, |key, problem| {
        line_err(&format!("vehicle.{key}"), problem)
    })?;
    if raw.section.is_empty() {
        return Err(line_err("section", "the line has no [[section]]".into()));
    }
    let mut seen = HashSet::new();
    let mut sections = Vec::with_capacity(raw.section.len());
    for raw_section in raw.section {
        let section = validate_section(raw_section, &file, raw.default_dx_m, &vehicle)?;
        if !seen.insert(section.id.clone()) {
            return Err(LineError::Invalid {
                file: file.clone(),
                section: Some(section.id.clone()),
                key: "id".into(),
                problem: "the id appears twice".into(),
            });
        }
        sections.push(section);
    }
    Ok(Line {
        source: file,
        vehicle,
        sections,
    })
}

fn validate_section(
    raw: RawSection,
    file: &Path,
    default_dx_m: f64,
    vehicle: &Vehicle,
) -> Result<Section, LineError> {
    let err = |key: &str, problem: String| LineError::Invalid {
        file: file.to_path_buf(),
        section: Some(raw.id.clone()),
        key: key.to_string(),
        problem,
    };
    let direction = match raw.direction.as_str() {
        "up" => Direction::Up,
        "down" => Direction::Down,
        other => {
            return Err(err(
                "direction",
                format!("`{other}` is neither \"up\" nor \"down\""),
            ))
        }
    };
    if raw.paper_section == 0 {
        return Err(err("paper_section", "sections are numbered from 1".into()));
    }
    let expected_id = format!("{}-{}", direction.as_str(), raw.paper_section);
    if raw.id != expected_id {
        return Err(err(
            "id",
            format!("must be `{expected_id}` (direction-paper_section)"),
        ));
    }
    for (key, value) in [
        ("length_m", Some(raw.length_m)),
        ("scheduled_time_s", Some(raw.scheduled_time_s)),
        (
            "alternative_scheduled_time_s",
            raw.alternative_scheduled_time_s,
        ),
    ] {
        if let Some(value) = value {
            if !(value.is_finite() && value > 0.0) {
                return Err(err(
                    key,
                    format!("{value} must be a positive finite number"),
                ));
            }
        }
    }
    for (key, value) in [
        ("recorded_traction_kwh", raw.recorded_traction_kwh),
        ("recorded_regen_kwh", raw.recorded_regen_kwh),
        ("recorded_net_kwh", raw.recorded_net_kwh),
    ] {
        if let Some(value) = value {
            if !value.is_finite() {
                return Err(err(key, format!("{value} is not a finite number")));
            }
        }
    }
    if raw.paper_max_steps == Some(0) {
        return Err(err("paper_max_steps", "must be at least 1".into()));
    }
    let length = raw.length_m;
    let speed_limit_kmh = step_function("speed_limit_kmh", &raw.speed_limit_kmh, length, &err)?;
    check_speed_limits(&speed_limit_kmh, length, vehicle, &err)?;
    let gradient_permille =
        step_function("gradient_permille", &raw.gradient_permille, length, &err)?;
    check_profile_inside("gradient_permille", &gradient_permille, length, &err)?;
    let curve_radius_m = step_function("curve_radius_m", &raw.curve_radius_m, length, &err)?;
    check_profile_inside("curve_radius_m", &curve_radius_m, length, &err)?;
    if let Some((p, r)) = curve_radius_m.breakpoints().find(|&(_, r)| r < 0.0) {
        return Err(err(
            "curve_radius_m",
            format!("radius {r} at {p} m is negative (0 means straight)"),
        ));
    }
    let default_dx_m = match raw.paper_max_steps {
        Some(steps) => length / f64::from(steps),
        None => default_dx_m.min(length),
    };
    Ok(Section {
        paper_section: raw.paper_section,
        direction,
        from: raw.from,
        to: raw.to,
        length_m: length,
        scheduled_time_s: raw.scheduled_time_s,
        alternative_scheduled_time_s: raw.alternative_scheduled_time_s,
        paper_max_steps: raw.paper_max_steps,
        speed_limit_kmh,
        gradient_permille,
        curve_radius_m,
        recorded: RecordedEnergy {
            traction_kwh: raw.recorded_traction_kwh,
            regen_kwh: raw.recorded_regen_kwh,
            net_kwh: raw.recorded_net_kwh,
        },
        default_dx_m,
        id: raw.id,
    })
}

/// Breakpoints must be finite, start at 0, strictly increase and lie inside `[0, length]`.
fn step_function(
    key: &str,
    points: &[[f64; 2]],
    length_m: f64,
    err: &impl Fn(&str, String) -> LineError,
) -> Result<StepFunction, LineError> {
    let Some(first) = points.first() else {
        return Err(err(key, "has no breakpoints".into()));
    };
    for [p, v] in points {
        if !p.is_finite() || !v.is_finite() {
            return Err(err(
                key,
                format!("breakpoint [{p}, {v}] is not made of finite numbers"),
            ));
        }
        if *p < 0.0 || *p > length_m {
            return Err(err(
                key,
                format!("breakpoint {p} lies outside the section [0, {length_m}] m"),
            ));
        }
    }
    if first[0] != 0.0 {
        return Err(err(
            key,
            format!("first breakpoint {} must be at 0 m", first[0]),
        ));
    }
    for pair in points.windows(2) {
        let (before, after) = (pair[0][0], pair[1][0]);
        if after <= before {
            return Err(err(
                key,
                format!("breakpoint {after} after {before}: breakpoints must increase"),
            ));
        }
    }
    Ok(StepFunction {
        positions_m: points.iter().map(|p| p[0]).collect(),
        values: points.iter().map(|p| p[1]).collect(),
    })
}

/// The last speed-limit breakpoint is `[length_m, 0]` (the stopping point); every other limit is
/// positive and within the vehicle's maximum line speed.
fn check_speed_limits(
    limits: &StepFunction,
    length_m: f64,
    vehicle: &Vehicle,
    err: &impl Fn(&str, String) -> LineError,
) -> Result<(), LineError> {
    let key = "speed_limit_kmh";
    let points: Vec<(f64, f64)> = limits.breakpoints().collect();
    let (last_p, last_v) = *points.last().expect("validated non-empty");
    if last_p != length_m || last_v != 0.0 {
        return Err(err(
            key,
            format!(
                "last breakpoint [{last_p}, {last_v}] must be [{length_m}, 0]: the stopping point at length_m"
            ),
        ));
    }
    if points.len() < 2 {
        return Err(err(key, "needs a limit before the stopping point".into()));
    }
    let top_kmh = crate::units::mps_to_kmh(vehicle.max_line_speed_mps());
    for &(p, v) in &points[..points.len() - 1] {
        if v <= 0.0 {
            return Err(err(
                key,
                format!("limit {v} km/h at {p} m must be positive before the stopping point"),
            ));
        }
        if v > top_kmh + 1e-9 {
            return Err(err(
                key,
                format!(
                    "limit {v} km/h at {p} m exceeds the vehicle's max_line_speed_kmh {top_kmh}"
                ),
            ));
        }
    }
    Ok(())
}

/// Gradient and curve profiles describe the track before the stopping point.
fn check_profile_inside(
    key: &str,
    profile: &StepFunction,
    length_m: f64,
    err: &impl Fn(&str, String) -> LineError,
) -> Result<(), LineError> {
    match profile.breakpoints().find(|&(p, _)| p >= length_m) {
        Some((p, _)) => Err(err(
            key,
            format!("breakpoint {p} is at or beyond the stopping point {length_m} m"),
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_line_has_sixteen_sections() {
        let line = Line::shipped();
        let ids: Vec<&str> = line.sections().iter().map(|s| s.id.as_str()).collect();
        let expected: Vec<String> = ["up", "down"]
            .iter()
            .flat_map(|d| (1..=8).map(move |k| format!("{d}-{k}")))
            .collect();
        assert_eq!(ids, expected);
    }

    #[test]
    fn default_steps_reproduce_the_papers_step_counts() {
        let line = Line::shipped();
        for section in line.sections() {
            if let Some(steps) = section.paper_max_steps {
                let n = (section.length_m / section.default_dx_m).round() as u32;
                assert_eq!(n, steps, "{}", section.id);
            }
        }
        assert_eq!(line.section("up-8").unwrap().default_dx_m, 40.0);
    }

    #[test]
    fn step_function_lookup_and_pieces() {
        let s = Line::shipped();
        let up1 = s.section("up-1").unwrap();
        assert_eq!(up1.speed_limit_kmh.value_at(0.0), 80.0);
        assert_eq!(up1.speed_limit_kmh.value_at(240.0), 120.0);
        assert_eq!(up1.speed_limit_kmh.value_at(1469.9), 80.0);
        assert_eq!(up1.speed_limit_mps(1470.0), 0.0);
        let pieces = up1.gradient_permille.pieces(200.0, 220.0);
        assert_eq!(pieces, vec![(200.0, 209.0, 0.0), (209.0, 220.0, -22.0)]);
        let mean = up1.gradient_permille.mean_of(200.0, 220.0, |g| g);
        assert!((mean - (-22.0 * 11.0 / 20.0)).abs() < 1e-12);
    }

    #[test]
    fn unknown_section_lists_the_known_ids() {
        let e = Line::shipped().section("up-9").unwrap_err().to_string();
        assert!(
            e.contains("unknown section `up-9`") && e.contains("down-8"),
            "{e}"
        );
    }
}
