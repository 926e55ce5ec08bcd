//! Unit conversions and physical constants. Internally the simulator works in SI (m, s, m/s,
//! m/s^2, kN, t, kWh); the line data speaks km/h and permille, so conversions live here only.

/// Gravitational acceleration used by the line's research group (m/s^2).
pub(crate) const GRAVITY_MPS2: f64 = 9.8;

/// kilo-joules per kilowatt-hour: a force in kN times a distance in m is kJ.
pub(crate) const KJ_PER_KWH: f64 = 3600.0;

/// km/h -> m/s.
#[inline]
pub fn kmh_to_mps(v_kmh: f64) -> f64 {
    v_kmh / 3.6
}

/// m/s -> km/h.
#[inline]
pub fn mps_to_kmh(v_mps: f64) -> f64 {
    v_mps * 3.6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_conversions_round_trip() {
        assert_eq!(kmh_to_mps(36.0), 10.0);
        assert_eq!(mps_to_kmh(10.0), 36.0);
        assert!((mps_to_kmh(kmh_to_mps(123.4)) - 123.4).abs() < 1e-12);
    }
}
