//! Shared test fixtures: the shipped line text and synthetic lines for analytic checks.
#![allow(dead_code)]

use std::path::Path;

use ssa_drl::sim::line::Line;

pub const SHIPPED: &str = include_str!("../../../pipelines/lines/chengdu-line17.toml");

/// The shipped file with `from` replaced by `to` exactly once (panics if `from` is not unique, so
/// a fixture never silently tests nothing).
pub fn shipped_with(from: &str, to: &str) -> String {
    assert_eq!(
        SHIPPED.matches(from).count(),
        1,
        "fixture `{from}` is not unique"
    );
    SHIPPED.replacen(from, to, 1)
}

/// A vehicle with a constant traction force of 409 kN and braking force of 379.75 kN at every
/// speed, no running resistance, and speed-independent efficiencies: the textbook point mass.
pub const IDEAL_VEHICLE: &str = r#"
[vehicle]
name = "ideal point mass"
mass_t = 337.8
max_acceleration_mps2 = 5.0
max_deceleration_mps2 = 5.0
davis_a = 0.0
davis_b = 0.0
davis_c = 0.0
traction_constant_until_kmh = 200.0
traction_constant_kn = 409.0
traction_quadratic_kn = [0.0, 0.0, 409.0]
braking_linear_until_kmh = 0.001
braking_linear_kn_per_kmh = 379750.0
braking_constant_until_kmh = 200.0
braking_constant_kn = 379.75
braking_high_speed_kn = [0.0, 379.75]
eta2 = 0.9702
eta3 = 0.96
eta4 = 0.97
motor_eta_until_kmh = 0.0
motor_eta_exp = [-0.802, -0.1467, 0.8904]
motor_eta_high = 0.927
regen_eta_until_kmh = 0.0
regen_eta_exp = [-0.09175, 17.0, 1.048]
regen_eta_speed_offset_mps = 1.93886
regen_eta_high = 0.97
max_line_speed_kmh = 200.0
"#;

/// One flat, straight section `flat-1` ("up-1") of `length_m` with a single speed limit.
pub fn flat_line(length_m: f64, limit_kmh: f64, dx_m: f64) -> Line {
    let text = format!(
        r#"default_dx_m = {dx_m}
{IDEAL_VEHICLE}
[[section]]
id = "up-1"
paper_section = 1
direction = "up"
from = "A"
to = "B"
length_m = {length_m}
scheduled_time_s = 1000.0
speed_limit_kmh = [[0, {limit_kmh}], [{length_m}, 0]]
gradient_permille = [[0, 0]]
curve_radius_m = [[0, 0]]
"#
    );
    Line::parse(&text, Path::new("flat.toml")).expect("the flat fixture is valid")
}
