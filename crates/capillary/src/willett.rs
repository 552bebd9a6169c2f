//! [Willett 2000] (Langmuir 16:9396) closed-form bridge force between equal spheres, the
//! cross-check model of VALIDATION §4.4 (as Yade's `Willett_analytic_f`):
//!
//! `F = 2πRγ cosθ / (1 + 2.1 S⁺ + 10 S⁺²)`, `S⁺ = (S/2) √(R/V)`, `S` the full surface gap (m),
//! `R` the (Derjaguin) radius (m), `V` the bridge volume (m³), `γ` (N/m), `θ` (rad). Returns the
//! attractive magnitude, N.

use std::f64::consts::PI;

/// Willett's analytic force magnitude, N (`S < 0` treated as 0).
pub fn analytic_force(gap: f64, radius: f64, volume: f64, surface_tension: f64, contact_angle: f64) -> f64 {
    let s = 0.5 * gap.max(0.0) * (radius / volume).sqrt();
    2.0 * PI * radius * surface_tension * contact_angle.cos() / (1.0 + 2.1 * s + 10.0 * s * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Yade `checkCapillaryModels.py`: 6.78192074e-07 N (tests/data/capillary_yade_regression_values.csv).
    #[test]
    fn yade_willett_analytic_value() {
        let r = crate::rabinovich::derjaguin_radius(1.9e-5, 3.25e-5);
        let f = analytic_force(2.48485e-7, r, 1.2e-18, 0.024, 10f64.to_radians());
        assert!((f / 6.78192074e-07 - 1.0).abs() < 1e-6, "{f:e}");
    }
}
