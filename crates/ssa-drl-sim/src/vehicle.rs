//! The train: traction and braking force envelopes, Davis running resistance, gradient and curve
//! resistance, and the efficiencies that turn wheel work into line energy (kWh).
//!
//! Every formula is the one written in the comments of the line data file
//! (`pipelines/lines/chengdu-line17.toml`, `[vehicle]`), including its published discontinuities
//! (traction at 57 km/h, braking at 100 km/h, motor efficiency at 55 km/h). The vehicle knows
//! nothing about sections, steps or rewards: it maps a speed to forces and efficiencies.

use serde::Deserialize;

use crate::units::{kmh_to_mps, mps_to_kmh, GRAVITY_MPS2, KJ_PER_KWH};

/// `[vehicle]` exactly as written in the line file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawVehicle {
    pub name: String,
    pub mass_t: f64,
    pub max_acceleration_mps2: f64,
    pub max_deceleration_mps2: f64,
    pub davis_a: f64,
    pub davis_b: f64,
    pub davis_c: f64,
    pub traction_constant_until_kmh: f64,
    pub traction_constant_kn: f64,
    pub traction_quadratic_kn: [f64; 3],
    pub braking_linear_until_kmh: f64,
    pub braking_linear_kn_per_kmh: f64,
    pub braking_constant_until_kmh: f64,
    pub braking_constant_kn: f64,
    pub braking_high_speed_kn: [f64; 2],
    pub eta2: f64,
    pub eta3: f64,
    pub eta4: f64,
    pub motor_eta_until_kmh: f64,
    pub motor_eta_exp: [f64; 3],
    pub motor_eta_high: f64,
    pub regen_eta_until_kmh: f64,
    pub regen_eta_exp: [f64; 3],
    pub regen_eta_speed_offset_mps: f64,
    pub regen_eta_high: f64,
    pub max_line_speed_kmh: f64,
}

/// A validated vehicle: positive mass and limits, efficiencies in (0, 1], force envelopes that are
/// non-negative over the whole speed range `[0, max_line_speed]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    raw: RawVehicle,
    /// eta2 * eta3 * eta4, shared by traction and regeneration.
    eta_chain: f64,
}

impl Vehicle {
    /// Checks a raw `[vehicle]` table; `err(key, problem)` builds the error naming the file.
    pub(crate) fn validate<E>(
        raw: RawVehicle,
        err: impl Fn(&str, String) -> E,
    ) -> Result<Vehicle, E> {
        let positive = [
            ("mass_t", raw.mass_t),
            ("max_acceleration_mps2", raw.max_acceleration_mps2),
            ("max_deceleration_mps2", raw.max_deceleration_mps2),
            (
                "traction_constant_until_kmh",
                raw.traction_constant_until_kmh,
            ),
            ("traction_constant_kn", raw.traction_constant_kn),
            ("braking_linear_until_kmh", raw.braking_linear_until_kmh),
            ("braking_linear_kn_per_kmh", raw.braking_linear_kn_per_kmh),
            ("braking_constant_until_kmh", raw.braking_constant_until_kmh),
            ("braking_constant_kn", raw.braking_constant_kn),
            ("max_line_speed_kmh", raw.max_line_speed_kmh),
        ];
        for (key, value) in positive {
            require_finite(key, value, &err)?;
            if value <= 0.0 {
                return Err(err(key, format!("{value} must be positive")));
            }
        }
        let finite = [
            ("davis_a", raw.davis_a),
            ("davis_b", raw.davis_b),
            ("davis_c", raw.davis_c),
            ("motor_eta_until_kmh", raw.motor_eta_until_kmh),
            ("regen_eta_until_kmh", raw.regen_eta_until_kmh),
            ("regen_eta_speed_offset_mps", raw.regen_eta_speed_offset_mps),
        ];
        for (key, value) in finite {
            require_finite(key, value, &err)?;
            if value < 0.0 {
                return Err(err(key, format!("{value} must not be negative")));
            }
        }
        let arrays: [(&str, &[f64]); 4] = [
            ("traction_quadratic_kn", &raw.traction_quadratic_kn),
            ("braking_high_speed_kn", &raw.braking_high_speed_kn),
            ("motor_eta_exp", &raw.motor_eta_exp),
            ("regen_eta_exp", &raw.regen_eta_exp),
        ];
        for (key, values) in arrays {
            for value in values {
                require_finite(key, *value, &err)?;
            }
        }
        for (key, value) in [
            ("eta2", raw.eta2),
            ("eta3", raw.eta3),
            ("eta4", raw.eta4),
            ("motor_eta_high", raw.motor_eta_high),
            ("regen_eta_high", raw.regen_eta_high),
        ] {
            require_finite(key, value, &err)?;
            if !(value > 0.0 && value <= 1.0) {
                return Err(err(key, format!("efficiency {value} must lie in (0, 1]")));
            }
        }
        if raw.braking_linear_until_kmh > raw.braking_constant_until_kmh {
            return Err(err(
                "braking_linear_until_kmh",
                format!(
                    "{} km/h lies above braking_constant_until_kmh = {} km/h",
                    raw.braking_linear_until_kmh, raw.braking_constant_until_kmh
                ),
            ));
        }
        let vehicle = Vehicle {
            eta_chain: raw.eta2 * raw.eta3 * raw.eta4,
            raw,
        };
        vehicle.check_envelopes(&err)?;
        Ok(vehicle)
    }

    /// Forces and efficiencies must stay physical over the whole speed range the line allows.
    fn check_envelopes<E>(&self, err: &impl Fn(&str, String) -> E) -> Result<(), E> {
        let top_kmh = self.raw.max_line_speed_kmh;
        let top = kmh_to_mps(top_kmh);
        for i in 0..=1400 {
            let v = top * i as f64 / 1400.0;
            let v_kmh = mps_to_kmh(v);
            if self.max_traction_kn(v) <= 0.0 {
                return Err(err(
                    "traction_quadratic_kn",
                    format!("maximum traction force is not positive at {v_kmh:.1} km/h (the speed range is max_line_speed_kmh = {top_kmh})"),
                ));
            }
            if self.max_braking_kn(v) <= 0.0 {
                return Err(err(
                    "braking_high_speed_kn",
                    format!("maximum braking force is not positive at {v_kmh:.1} km/h (the speed range is max_line_speed_kmh = {top_kmh})"),
                ));
            }
            let eta = self.motor_efficiency(v);
            if !(eta > 0.0 && eta <= 1.0) {
                return Err(err(
                    "motor_eta_exp",
                    format!("motor efficiency {eta:.4} at {v_kmh:.1} km/h is outside (0, 1] (the speed range is max_line_speed_kmh = {top_kmh})"),
                ));
            }
            let eta_b = self.regen_efficiency(v);
            if !(0.0..=1.0).contains(&eta_b) {
                return Err(err(
                    "regen_eta_exp",
                    format!(
                        "regenerative efficiency {eta_b:.4} at {v_kmh:.1} km/h is outside [0, 1] (the speed range is max_line_speed_kmh = {top_kmh})"
                    ),
                ));
            }
        }
        Ok(())
    }

    #[inline]
    pub fn name(&self) -> &str {
        &self.raw.name
    }

    /// Train mass (t). A force in kN divided by the mass in t is an acceleration in m/s^2.
    #[inline]
    pub fn mass_t(&self) -> f64 {
        self.raw.mass_t
    }

    /// Bound on the train's resulting acceleration (m/s^2, positive).
    #[inline]
    pub fn max_acceleration_mps2(&self) -> f64 {
        self.raw.max_acceleration_mps2
    }

    /// Bound on the train's resulting deceleration (m/s^2, positive).
    #[inline]
    pub fn max_deceleration_mps2(&self) -> f64 {
        self.raw.max_deceleration_mps2
    }

    /// Highest speed any line may allow (m/s).
    #[inline]
    pub fn max_line_speed_mps(&self) -> f64 {
        kmh_to_mps(self.raw.max_line_speed_kmh)
    }

    /// Maximum traction force F_t(v) (kN) at speed `v_mps`.
    #[inline]
    pub fn max_traction_kn(&self, v_mps: f64) -> f64 {
        let v = mps_to_kmh(v_mps);
        if v <= self.raw.traction_constant_until_kmh {
            self.raw.traction_constant_kn
        } else {
            let [c2, c1, c0] = self.raw.traction_quadratic_kn;
            (c2 * v + c1) * v + c0
        }
    }

    /// Maximum electric braking force F_b(v) (kN, positive) at speed `v_mps`: the published curve,
    /// which fades linearly to 0 below `braking_linear_until_kmh`.
    #[inline]
    pub(crate) fn electric_braking_kn(&self, v_mps: f64) -> f64 {
        let v = mps_to_kmh(v_mps);
        if v <= self.raw.braking_linear_until_kmh {
            self.raw.braking_linear_kn_per_kmh * v
        } else if v <= self.raw.braking_constant_until_kmh {
            self.raw.braking_constant_kn
        } else {
            let [c1, c0] = self.raw.braking_high_speed_kn;
            c1 * v + c0
        }
    }

    /// Maximum total braking force (kN, positive) at speed `v_mps`. Above
    /// `braking_linear_until_kmh` it is the electric curve; below, the friction (pneumatic) brake
    /// blends in to hold the force the electric brake had at that speed, as on the real train
    /// (the data file notes low-speed braking is pneumatic). Taken literally, the fading electric
    /// curve alone would make v fall linearly with distance near a stop, so stopping would take
    /// infinite time.
    #[inline]
    pub fn max_braking_kn(&self, v_mps: f64) -> f64 {
        let blend_from = kmh_to_mps(self.raw.braking_linear_until_kmh);
        self.electric_braking_kn(v_mps.max(blend_from))
    }

    /// Lowest maximum braking force (kN) over all speeds in `[0, v_max_mps]`, computed from the
    /// curve's pieces (held below the blend speed, constant, then linear in km/h), so the value is
    /// exact rather than sampled. The shield's envelope uses it as the braking capability the
    /// train can always count on below `v_max_mps` (the curve jumps up above 100 km/h and falls
    /// again towards the line speed, so neither end of the range is the minimum in general).
    #[inline]
    pub fn min_braking_kn(&self, v_max_mps: f64) -> f64 {
        let r = &self.raw;
        let v_max = mps_to_kmh(v_max_mps.max(0.0));
        // Held piece: the electric value at the blend speed, for every speed up to it.
        let mut lowest = r.braking_linear_kn_per_kmh * r.braking_linear_until_kmh;
        if v_max > r.braking_linear_until_kmh {
            lowest = lowest.min(r.braking_constant_kn);
        }
        if v_max > r.braking_constant_until_kmh {
            // Linear piece on (constant_until, v_max]: its minimum is at one of the ends.
            let [c1, c0] = r.braking_high_speed_kn;
            lowest = lowest
                .min(c1 * r.braking_constant_until_kmh + c0)
                .min(c1 * v_max + c0);
        }
        lowest
    }

    /// Davis running resistance as a deceleration (m/s^2, positive): (a + b v + c v^2) / 1000
    /// with v in km/h, the coefficients being N per tonne.
    #[inline]
    pub fn davis_resistance_mps2(&self, v_mps: f64) -> f64 {
        let v = mps_to_kmh(v_mps);
        (self.raw.davis_a + (self.raw.davis_b + self.raw.davis_c * v) * v) / 1000.0
    }

    /// Motor efficiency eta1(v) in (0, 1].
    #[inline]
    pub(crate) fn motor_efficiency(&self, v_mps: f64) -> f64 {
        let v = mps_to_kmh(v_mps);
        if v <= self.raw.motor_eta_until_kmh {
            let [a, b, c] = self.raw.motor_eta_exp;
            a * (b * v).exp() + c
        } else {
            self.raw.motor_eta_high
        }
    }

    /// Regenerative efficiency eta1b(v) in [0, 1]; the speed is shifted by
    /// `regen_eta_speed_offset_mps` as the research group does (low-speed braking is pneumatic in
    /// reality but the model treats all braking as electric).
    #[inline]
    pub(crate) fn regen_efficiency(&self, v_mps: f64) -> f64 {
        if mps_to_kmh(v_mps) <= self.raw.regen_eta_until_kmh {
            let [a, b, c] = self.raw.regen_eta_exp;
            let v_eff_kmh = mps_to_kmh(v_mps + self.raw.regen_eta_speed_offset_mps);
            (a * (b / v_eff_kmh).exp() + c).max(0.0)
        } else {
            self.raw.regen_eta_high
        }
    }

    /// Energy drawn from the line (kWh) to exert `force_kn` of traction over `distance_m` at speed
    /// `v_mps`: F * d / 3600 / (eta1 eta2 eta3 eta4).
    #[inline]
    pub(crate) fn traction_energy_kwh(&self, force_kn: f64, distance_m: f64, v_mps: f64) -> f64 {
        force_kn * distance_m / KJ_PER_KWH / (self.motor_efficiency(v_mps) * self.eta_chain)
    }

    /// Energy fed back to the line (kWh) by `force_kn` of electric braking over `distance_m` at
    /// speed `v_mps`: F * d / 3600 * (eta1b eta2 eta3 eta4). The research group's code divides by
    /// the efficiencies here too; multiplying is the physical direction (documented in the data).
    #[inline]
    pub(crate) fn regen_energy_kwh(&self, force_kn: f64, distance_m: f64, v_mps: f64) -> f64 {
        force_kn * distance_m / KJ_PER_KWH * self.regen_efficiency(v_mps) * self.eta_chain
    }
}

/// Gravity's contribution to the acceleration (m/s^2) on a gradient in permille (positive uphill
/// slows the train): -9.8 * g / 1000.
#[inline]
pub(crate) fn gradient_acceleration_mps2(gradient_permille: f64) -> f64 {
    -GRAVITY_MPS2 * gradient_permille / 1000.0
}

/// Curve resistance as an acceleration (m/s^2): 600 / R N/kN, i.e. -9.8 * 0.6 / R; a radius of 0
/// means straight track.
#[inline]
pub(crate) fn curve_acceleration_mps2(radius_m: f64) -> f64 {
    if radius_m == 0.0 {
        0.0
    } else {
        -GRAVITY_MPS2 * 0.6 / radius_m
    }
}

fn require_finite<E>(key: &str, value: f64, err: &impl Fn(&str, String) -> E) -> Result<(), E> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(err(key, format!("{value} is not a finite number")))
    }
}

#[cfg(test)]
mod tests {
    use crate::line::Line;
    use crate::units::kmh_to_mps;

    fn vehicle() -> crate::vehicle::Vehicle {
        Line::shipped().vehicle().clone()
    }

    #[test]
    fn min_braking_is_the_curve_minimum_over_the_range() {
        let v = vehicle();
        for top_kmh in [3.0, 50.0, 100.0, 100.5, 120.0, 140.0] {
            let sampled = (0..=14_000)
                .map(|i| kmh_to_mps(top_kmh * f64::from(i) / 14_000.0))
                .map(|s| v.max_braking_kn(s))
                .fold(f64::INFINITY, f64::min);
            let exact = v.min_braking_kn(kmh_to_mps(top_kmh));
            assert!(exact <= sampled + 1e-9, "{top_kmh}: {exact} vs {sampled}");
            assert!(exact >= sampled - 0.05, "{top_kmh}: {exact} vs {sampled}");
        }
        // Above 100 km/h the curve jumps up, then falls below the constant part by 140 km/h.
        assert!((v.min_braking_kn(kmh_to_mps(140.0)) - (700.0 - 2.6855 * 140.0)).abs() < 1e-9);
    }

    #[test]
    fn traction_curve_matches_the_published_points() {
        let v = vehicle();
        assert_eq!(v.max_traction_kn(kmh_to_mps(30.0)), 409.0);
        // "about constant power, 297.6 kN at 80, 174 kN at 140"
        assert!((v.max_traction_kn(kmh_to_mps(80.0)) - 297.6).abs() < 0.1);
        assert!((v.max_traction_kn(kmh_to_mps(140.0)) - 174.0).abs() < 0.5);
    }

    #[test]
    fn braking_curve_has_the_published_segments() {
        let v = vehicle();
        assert!((v.electric_braking_kn(kmh_to_mps(3.0)) - 189.87).abs() < 1e-9);
        assert_eq!(v.electric_braking_kn(kmh_to_mps(50.0)), 379.75);
        // "jumps to 431 kN just above 100 km/h"
        assert!((v.electric_braking_kn(kmh_to_mps(100.5)) - 430.1).abs() < 0.1);
        assert_eq!(v.electric_braking_kn(0.0), 0.0);
    }

    #[test]
    fn friction_brake_holds_the_force_below_the_electric_fade() {
        let v = vehicle();
        let at_fade = v.electric_braking_kn(kmh_to_mps(6.0));
        assert_eq!(v.max_braking_kn(0.0), at_fade);
        assert_eq!(v.max_braking_kn(kmh_to_mps(3.0)), at_fade);
        assert_eq!(v.max_braking_kn(kmh_to_mps(50.0)), 379.75);
    }

    #[test]
    fn davis_resistance_uses_kmh_and_newtons_per_tonne() {
        let v = vehicle();
        // 100 km/h: (8.4 + 10.71 + 47.2) / 1000
        assert!((v.davis_resistance_mps2(kmh_to_mps(100.0)) - 0.06631).abs() < 1e-12);
    }

    #[test]
    fn efficiencies_follow_the_data_file() {
        let v = vehicle();
        assert_eq!(v.motor_efficiency(kmh_to_mps(60.0)), 0.927);
        let low = -0.802 * (-0.1467f64 * 20.0).exp() + 0.8904;
        assert!((v.motor_efficiency(kmh_to_mps(20.0)) - low).abs() < 1e-12);
        assert_eq!(v.regen_efficiency(kmh_to_mps(80.0)), 0.97);
        let v_eff = (kmh_to_mps(30.0) + 1.93886) * 3.6;
        let regen = -0.09175 * (17.0 / v_eff).exp() + 1.048;
        assert!((v.regen_efficiency(kmh_to_mps(30.0)) - regen).abs() < 1e-12);
        assert!(v.regen_efficiency(0.0) >= 0.0);
    }

    #[test]
    fn energy_is_force_times_distance_over_efficiency() {
        let v = vehicle();
        let speed = kmh_to_mps(70.0); // above both efficiency breakpoints
        let chain = 0.9702 * 0.96 * 0.97;
        let drawn = v.traction_energy_kwh(300.0, 100.0, speed);
        assert!((drawn - 300.0 * 100.0 / 3600.0 / (0.927 * chain)).abs() < 1e-12);
        let fed = v.regen_energy_kwh(300.0, 100.0, speed);
        assert!((fed - 300.0 * 100.0 / 3600.0 * 0.97 * chain).abs() < 1e-12);
    }

    #[test]
    fn gradient_and_curve_resistance_signs() {
        use super::{curve_acceleration_mps2, gradient_acceleration_mps2};
        assert!((gradient_acceleration_mps2(10.0) + 0.098).abs() < 1e-12);
        assert!(gradient_acceleration_mps2(-10.0) > 0.0);
        assert!((curve_acceleration_mps2(600.0) + 0.0098).abs() < 1e-12);
        assert_eq!(curve_acceleration_mps2(0.0), 0.0);
    }
}
