//! The Rayleigh time step (paper eq. 18, corrected per ERRATA 12 to use the shear modulus
//! `G = E / (2(1 + ν))` as the classic criterion and Yade do):
//!
//! `Δt_R = π r_min √(ρ / G) / (0.1631 ν + 0.8766)` (s), `r_min` the smallest grain radius (m),
//! `ρ` the grain density (kg/m³), `E` Young's modulus (Pa), `ν` Poisson's ratio.

use std::f64::consts::PI;

/// Shear modulus `E / (2(1 + ν))`, Pa.
pub fn shear_modulus(youngs_modulus: f64, poisson_ratio: f64) -> f64 {
    youngs_modulus / (2.0 * (1.0 + poisson_ratio))
}

/// Rayleigh step, s.
pub fn rayleigh_time_step(min_radius: f64, density: f64, youngs_modulus: f64, poisson_ratio: f64) -> f64 {
    PI * min_radius * (density / shear_modulus(youngs_modulus, poisson_ratio)).sqrt()
        / (0.1631 * poisson_ratio + 0.8766)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn chung_ooi_rayleigh_steps() {
        // tests/data/dem_hertz_chung_ooi_analytic.csv: glass 1.292833e-05 s, aluminium 1.074722e-04 s.
        assert!((rayleigh_time_step(0.01, 2800.0, 48e9, 0.2) / 1.292833e-05 - 1.0).abs() < 1e-4);
        assert!((rayleigh_time_step(0.1, 2699.0, 70e9, 0.3) / 1.074722e-04 - 1.0).abs() < 1e-4);
    }

    proptest! {
        #[test]
        fn linear_in_radius_decreasing_in_stiffness(r in 1e-5..1.0f64, rho in 100.0..1e4f64, e in 1e5..1e11f64, nu in 0.0..0.49f64) {
            let dt = rayleigh_time_step(r, rho, e, nu);
            prop_assert!((rayleigh_time_step(2.0 * r, rho, e, nu) / dt - 2.0).abs() < 1e-12);
            prop_assert!(rayleigh_time_step(r, rho, 4.0 * e, nu) < dt);
        }
    }
}
