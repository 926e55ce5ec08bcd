//! Every way a line file can be wrong gets a clear error naming the file, the section, the key and
//! the problem. Each case mutates the shipped file in one place.

use crate::common;

use std::path::Path;

use common::{shipped_with, SHIPPED};
use ssa_drl::sim::line::Line;

fn rejection(text: &str) -> String {
    match Line::parse(text, Path::new("bad-line.toml")) {
        Ok(_) => panic!("the line was accepted"),
        Err(e) => e.to_string(),
    }
}

fn assert_rejected(text: &str, fragments: &[&str]) {
    let message = rejection(text);
    assert!(message.starts_with("bad-line.toml: "), "{message}");
    for fragment in fragments {
        assert!(
            message.contains(fragment),
            "`{fragment}` missing from: {message}"
        );
    }
}

#[test]
fn the_shipped_line_is_valid() {
    Line::parse(SHIPPED, Path::new("shipped")).unwrap();
}

#[test]
fn the_published_up7_gradient_defect_is_rejected() {
    // As published: [..., [1508, 3.25], [2808, 29], [2788, 0]].
    let text = shipped_with(
        "[1508, 3.25], [1808, 29], [2788, 0]",
        "[1508, 3.25], [2808, 29], [2788, 0]",
    );
    assert_eq!(
        rejection(&text),
        "bad-line.toml: section up-7: gradient_permille: breakpoint 2788 after 2808: breakpoints must increase"
    );
}

#[test]
fn repeated_breakpoints_are_rejected() {
    let text = shipped_with("[[0, 80], [240, 120]", "[[0, 80], [0, 120]");
    assert_rejected(
        &text,
        &["section up-1", "speed_limit_kmh", "breakpoint 0 after 0"],
    );
}

#[test]
fn a_breakpoint_outside_the_section_is_rejected() {
    let text = shipped_with("[1234, 0]]", "[1500, 0]]");
    assert_rejected(
        &text,
        &[
            "section up-1",
            "gradient_permille",
            "outside the section [0, 1470]",
        ],
    );
}

#[test]
fn the_first_breakpoint_must_be_at_zero() {
    let text = shipped_with(
        "curve_radius_m = [[0, 0], [850, 2500]",
        "curve_radius_m = [[5, 0], [850, 2500]",
    );
    assert_rejected(
        &text,
        &[
            "section up-1",
            "curve_radius_m",
            "first breakpoint 5 must be at 0 m",
        ],
    );
}

#[test]
fn the_speed_limit_must_end_with_a_stop_at_the_section_length() {
    let text = shipped_with("[1025, 80], [1470, 0]]", "[1025, 80], [1470, 60]]");
    assert_rejected(
        &text,
        &["section up-1", "speed_limit_kmh", "must be [1470, 0]"],
    );
    let short = shipped_with("[1025, 80], [1470, 0]]", "[1025, 80], [1400, 0]]");
    assert_rejected(
        &short,
        &["section up-1", "speed_limit_kmh", "must be [1470, 0]"],
    );
}

#[test]
fn a_zero_limit_before_the_stop_is_rejected() {
    let text = shipped_with("[1025, 80], [1470, 0]]", "[1025, 0], [1470, 0]]");
    assert_rejected(
        &text,
        &["speed_limit_kmh", "limit 0 km/h at 1025 m must be positive"],
    );
}

#[test]
fn a_limit_above_the_line_speed_is_rejected() {
    let text = shipped_with("[[0, 80], [240, 120]", "[[0, 80], [240, 160]");
    assert_rejected(
        &text,
        &[
            "speed_limit_kmh",
            "exceeds the vehicle's max_line_speed_kmh",
        ],
    );
}

#[test]
fn profiles_end_before_the_stopping_point() {
    let text = shipped_with("[959, 26], [1234, 0]]", "[959, 26], [1470, 0]]");
    assert_rejected(
        &text,
        &["gradient_permille", "at or beyond the stopping point"],
    );
}

#[test]
fn negative_curve_radius_is_rejected() {
    let text = shipped_with("[850, 2500], [1065, 0]", "[850, -2500], [1065, 0]");
    assert_rejected(
        &text,
        &["curve_radius_m", "radius -2500 at 850 m is negative"],
    );
}

#[test]
fn empty_profiles_are_rejected() {
    let text = shipped_with(
        "curve_radius_m = [[0, 0], [850, 2500], [1065, 0], [1107, 1500], [1303, 0]]",
        "curve_radius_m = []",
    );
    assert_rejected(
        &text,
        &["section up-1", "curve_radius_m", "has no breakpoints"],
    );
}

#[test]
fn non_positive_lengths_and_times_are_rejected() {
    assert_rejected(
        &shipped_with(
            "length_m = 1470\nscheduled_time_s = 86.0",
            "length_m = -1470\nscheduled_time_s = 86.0",
        ),
        &["section up-1", "length_m", "-1470 must be a positive"],
    );
    assert_rejected(
        &shipped_with("scheduled_time_s = 86.0", "scheduled_time_s = 0.0"),
        &["section up-1", "scheduled_time_s", "must be a positive"],
    );
    assert_rejected(
        &shipped_with(
            "alternative_scheduled_time_s = 138.319",
            "alternative_scheduled_time_s = -1.0",
        ),
        &["section up-7", "alternative_scheduled_time_s"],
    );
}

#[test]
fn non_finite_numbers_are_rejected() {
    assert_rejected(
        &shipped_with("mass_t = 337.8", "mass_t = nan"),
        &["vehicle.mass_t", "not a finite number"],
    );
    assert_rejected(
        &shipped_with(
            "recorded_traction_kwh = 51.56",
            "recorded_traction_kwh = inf",
        ),
        &[
            "section up-1",
            "recorded_traction_kwh",
            "not a finite number",
        ],
    );
    assert_rejected(
        &shipped_with("[209, -22]", "[209, nan]"),
        &[
            "section up-1",
            "gradient_permille",
            "not made of finite numbers",
        ],
    );
}

#[test]
fn a_non_positive_mass_is_rejected() {
    assert_rejected(
        &shipped_with("mass_t = 337.8", "mass_t = 0.0"),
        &["vehicle.mass_t", "must be positive"],
    );
}

#[test]
fn efficiencies_must_lie_in_the_unit_interval() {
    assert_rejected(
        &shipped_with("eta3 = 0.96", "eta3 = 1.2"),
        &["vehicle.eta3", "must lie in (0, 1]"],
    );
}

#[test]
fn a_traction_curve_that_goes_negative_is_rejected() {
    let text = shipped_with("[0.02893, -8.417, 785.8]", "[0.02893, -8.417, 185.8]");
    assert_rejected(&text, &["vehicle.traction_quadratic_kn", "not positive"]);
}

#[test]
fn unknown_keys_are_rejected() {
    let text = shipped_with(
        "paper_section = 1\ndirection = \"up\"",
        "paper_section = 1\ndirection = \"up\"\nspeed_limt = 3",
    );
    assert_rejected(&text, &["unknown field `speed_limt`"]);
    let vehicle = shipped_with("mass_t = 337.8", "mass_t = 337.8\nmas_t = 1.0");
    assert_rejected(&vehicle, &["unknown field `mas_t`"]);
}

#[test]
fn missing_keys_are_rejected() {
    let text = shipped_with(
        "length_m = 1470\nscheduled_time_s = 86.0",
        "scheduled_time_s = 86.0",
    );
    assert_rejected(&text, &["missing field `length_m`"]);
}

#[test]
fn ids_must_match_direction_and_section_and_be_unique() {
    assert_rejected(
        &shipped_with("id = \"up-1\"", "id = \"up-9\""),
        &["section up-9", "id", "must be `up-1`"],
    );
    assert_rejected(
        &shipped_with(
            "id = \"up-2\"\npaper_section = 2",
            "id = \"up-1\"\npaper_section = 1",
        ),
        &["section up-1", "id", "appears twice"],
    );
    assert_rejected(
        &shipped_with(
            "id = \"up-1\"\npaper_section = 1\ndirection = \"up\"",
            "id = \"up-1\"\npaper_section = 1\ndirection = \"north\"",
        ),
        &["direction", "`north` is neither"],
    );
}

#[test]
fn zero_steps_and_zero_default_dx_are_rejected() {
    assert_rejected(
        &shipped_with("paper_max_steps = 146\n", "paper_max_steps = 0\n"),
        &["paper_max_steps", "at least 1"],
    );
    assert_rejected(
        &shipped_with("default_dx_m = 40.0", "default_dx_m = 0.0"),
        &["default_dx_m", "positive"],
    );
}

#[test]
fn toml_syntax_errors_name_the_file() {
    assert_rejected(
        &shipped_with("mass_t = 337.8", "mass_t = = 337.8"),
        &["mass_t"],
    );
}

#[test]
fn a_missing_file_names_the_path() {
    let e = Line::load(Path::new("/nonexistent/line.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/line.toml: cannot read"), "{e}");
}
