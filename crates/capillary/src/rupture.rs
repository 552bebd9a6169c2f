//! Rupture distance of a liquid bridge, [Willett 2000] (Langmuir 16:9396) eq. 15, as the
//! corrected paper eq. 6 (ERRATA 4): `d_rup = R (1 + θ/2) (V*^⅓ + 0.1 V*^⅔)`, `V* = V/R³`,
//! `R` the Derjaguin radius (m), `V` the bridge volume (m³), `θ` the contact angle (rad).

/// Rupture gap `d_rup`, m.
pub fn rupture_distance(radius: f64, volume: f64, contact_angle: f64) -> f64 {
    let v = volume / radius.powi(3);
    radius * (1.0 + 0.5 * contact_angle) * (v.cbrt() + 0.1 * v.cbrt().powi(2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn willett_experiment_value() {
        // R = 2.381 mm, V = 74.2 nL, θ = 0: 4.276277e-4 m (tests/data/capillary_force_vs_separation.csv).
        let d = rupture_distance(2.381e-3, 7.42e-11, 0.0);
        assert!((d / 4.276277e-4 - 1.0).abs() < 1e-6, "{d:e}");
    }

    proptest! {
        /// Grows with the volume and the contact angle, roughly as V^⅓ ([Lian 1993]).
        #[test]
        fn monotone_and_cube_root(r in 1e-5..1e-2f64, vrel in 1e-9..1e-2f64, th in 0.0..1.0f64) {
            let v = vrel * r.powi(3);
            let d = rupture_distance(r, v, th);
            prop_assert!(d > 0.0);
            prop_assert!(rupture_distance(r, 2.0 * v, th) > d);
            prop_assert!(rupture_distance(r, v, th + 0.1) > d);
            let ratio = rupture_distance(r, 8.0 * v, th) / d;
            prop_assert!(ratio > 2.0 && ratio < 2.0 * (1.0 + 0.2 * vrel.cbrt()) / (1.0 + 0.1 * vrel.cbrt()) + 1e-12);
        }
    }
}
