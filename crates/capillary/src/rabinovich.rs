//! [Rabinovich 2005] (Langmuir 21:10992) capillary force between two spheres, the form
//! of the paper's eq. 1–5 with the corrections of ERRATA 1–3:
//!
//! * `H` (m) is the surface gap `|x_k1k2| − (r1 + r2)`, `R = 2 r1 r2 / (r1 + r2)` the Derjaguin
//!   radius (m), `V` the bridge volume (m³), `γ` the surface tension (N/m), `θ` the contact
//!   angle (rad);
//! * half-filling angle (eq. 5, written without cancellation): `R φ² = −H + √(H² + 2V/(πR))
//!   = a / (H + √(H² + a))` with `a = 2V/(πR)`; at `H = 0`, `φ0 = (2V/(πR³))^¼`;
//! * surface term (eq. 2 with the factor 2 of eq. 22): `f_sf = −2πγR cosθ / (1 + H/(Rφ²))`,
//!   which is `−dE/dH` of the surface energy `E = −2πγR²φ² cosθ` (eq. 4);
//! * meniscus term (eq. 3): `f_men = −2πγR sin φ sin(φ + θ)`;
//! * total (eq. 1): `F = f_sf + f_men` (N, negative = attractive).
//!
//! In overlap (`H < 0`) the functions return the `H = 0` values (the constant-force choice of
//! MercuryDPM and LIGGGHTS, ERRATA 3): the force stays continuous through contact.

use std::f64::consts::PI;

/// Derjaguin radius `2 r1 r2 / (r1 + r2)`, m (equal radii: `r`).
pub fn derjaguin_radius(r1: f64, r2: f64) -> f64 {
    2.0 * r1 * r2 / (r1 + r2)
}

/// `R φ²` (m) for gap `H` (m), radius `R` (m), volume `V` (m³); `H < 0` is treated as 0.
pub fn filling_depth(gap: f64, radius: f64, volume: f64) -> f64 {
    depth_of(gap.max(0.0), 2.0 * volume / (PI * radius))
}

/// `R φ² = a / (H + √(H² + a))` (m) for a surface gap `H ≥ 0` (m) and `a = 2V/(πR)` (m²):
/// eq. 5 without cancellation.
#[inline]
fn depth_of(surface_gap: f64, a: f64) -> f64 {
    a / (surface_gap + (surface_gap * surface_gap + a).sqrt())
}

/// Half-filling angle `φ` (rad), eq. 5 (`H < 0` as 0).
pub fn half_filling_angle(gap: f64, radius: f64, volume: f64) -> f64 {
    (filling_depth(gap, radius, volume) / radius).sqrt()
}

/// Surface energy `E = −2πγR²φ² cosθ` (J), eq. 4.
pub fn surface_energy(gap: f64, radius: f64, volume: f64, surface_tension: f64, contact_angle: f64) -> f64 {
    -2.0 * PI * surface_tension * radius * filling_depth(gap, radius, volume) * contact_angle.cos()
}

/// Surface term `f_sf` (N, ≤ 0 for θ < π/2), eq. 2 corrected.
pub fn surface_force(gap: f64, radius: f64, volume: f64, surface_tension: f64, contact_angle: f64) -> f64 {
    let surface_gap = gap.max(0.0);
    let depth = filling_depth(surface_gap, radius, volume);
    -2.0 * PI * surface_tension * radius * contact_angle.cos() / (1.0 + surface_gap / depth)
}

/// Meniscus term `f_men` (N), eq. 3.
pub fn meniscus_force(gap: f64, radius: f64, volume: f64, surface_tension: f64, contact_angle: f64) -> f64 {
    let phi = half_filling_angle(gap, radius, volume);
    -2.0 * PI * surface_tension * radius * phi.sin() * (phi + contact_angle).sin()
}

/// Total bridge force `f_sf + f_men` (N, negative = attractive), eq. 1: [`BridgeShape::force`]
/// of the bridge `(R, V, θ)`.
pub fn bridge_force(gap: f64, radius: f64, volume: f64, surface_tension: f64, contact_angle: f64) -> f64 {
    BridgeShape::new(radius, volume, contact_angle).force(gap, surface_tension)
}

/// What eq. 1 needs of one bridge — Derjaguin radius `R` (m), volume `V` (m³), contact angle
/// `θ` (rad) — computed once per bridge, so that a pair's force ([`BridgeShape::force`]) costs
/// two square roots, one sine–cosine and two divisions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeShape {
    /// `R`, m.
    radius: f64,
    /// `1/R`, 1/m.
    inverse_radius: f64,
    /// `a = 2V/(πR)`, m² (eq. 5).
    depth_scale: f64,
    cos_contact_angle: f64,
    sin_contact_angle: f64,
}

impl BridgeShape {
    /// The bridge of Derjaguin radius `radius` (m), volume `volume` (m³) and contact angle
    /// `contact_angle` (rad).
    pub fn new(radius: f64, volume: f64, contact_angle: f64) -> Self {
        let (sin_contact_angle, cos_contact_angle) = contact_angle.sin_cos();
        BridgeShape {
            radius,
            inverse_radius: 1.0 / radius,
            depth_scale: 2.0 * volume / (PI * radius),
            cos_contact_angle,
            sin_contact_angle,
        }
    }

    /// `F = f_sf + f_men` (N, negative = attractive) at gap `H` (m; `H < 0` as 0) with surface
    /// tension `γ` (N/m), eq. 1: `R φ²` once for both terms (eq. 5), `f_sf = −2πγR cosθ
    /// Rφ²/(Rφ² + H)` (eq. 2, [`surface_force`]), `f_men = −2πγR sin φ sin(φ + θ)` with
    /// `sin(φ + θ) = sin φ cos θ + cos φ sin θ` (eq. 3, [`meniscus_force`]); the tests compare it
    /// with the two terms.
    #[inline]
    pub fn force(&self, gap: f64, surface_tension: f64) -> f64 {
        let surface_gap = gap.max(0.0);
        let depth = depth_of(surface_gap, self.depth_scale);
        let phi = (depth * self.inverse_radius).sqrt();
        let (sin_phi, cos_phi) = phi.sin_cos();
        let surface = self.cos_contact_angle * depth / (depth + surface_gap);
        let meniscus = sin_phi * (sin_phi * self.cos_contact_angle + cos_phi * self.sin_contact_angle);
        -2.0 * PI * surface_tension * self.radius * (surface + meniscus)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Yade's `checkCapillaryModels.py` verified value for its Rabinovich law (R1 = 19 µm,
    /// R2 = 27.5 µm, γ = 0.028 N/m, θ = 10°, V = 3.6e-18 m³, gap 2.48535e-7 m): 1.58617796928e-6 N
    /// (tests/data/capillary_yade_regression_values.csv).
    #[test]
    fn yade_rabinovich_regression_value() {
        let r = derjaguin_radius(1.9e-5, 2.75e-5);
        let f = bridge_force(2.48535e-7, r, 3.6e-18, 0.028, 10f64.to_radians());
        assert!((f.abs() / 1.58617796928e-6 - 1.0).abs() <= 1e-6, "{f:e}");
    }

    #[test]
    fn contact_limit_matches_errata_3() {
        let (r, v, g, th): (f64, f64, f64, f64) = (1e-3, 1e-12, 0.072, 0.3);
        let phi0 = (2.0 * v / (PI * r.powi(3))).powf(0.25);
        assert!((half_filling_angle(0.0, r, v) / phi0 - 1.0).abs() < 1e-12);
        assert!((surface_force(0.0, r, v, g, th) / (-2.0 * PI * g * r * th.cos()) - 1.0).abs() < 1e-12);
        // overlap: the contact value, no jump
        assert_eq!(bridge_force(-1e-5, r, v, g, th), bridge_force(0.0, r, v, g, th));
    }

    proptest! {
        /// f_sf = −dE/dH (central differences), ERRATA 2.
        #[test]
        fn surface_force_is_minus_the_energy_gradient(gap in 1e-7..1e-3f64, r in 1e-4..1e-2f64, vrel in 1e-6..1e-2f64, th in 0.0..1.2f64) {
            let v = vrel * r.powi(3);
            let g = 0.072;
            let e = 1e-6 * gap;
            let de = (surface_energy(gap + e, r, v, g, th) - surface_energy(gap - e, r, v, g, th)) / (2.0 * e);
            let f = surface_force(gap, r, v, g, th);
            prop_assert!((f + de).abs() <= 1e-5 * f.abs().max(1e-300), "f {} vs -dE/dH {}", f, -de);
        }

        /// The fused total equals the sum of the two terms.
        #[test]
        fn total_is_the_sum_of_the_terms(gap in -1e-4..1e-3f64, r in 1e-4..1e-2f64, vrel in 1e-6..1e-2f64, th in 0.0..1.2f64) {
            let v = vrel * r.powi(3);
            let sum = surface_force(gap, r, v, 0.072, th) + meniscus_force(gap, r, v, 0.072, th);
            prop_assert!((bridge_force(gap, r, v, 0.072, th) - sum).abs() <= 1e-12 * sum.abs());
        }

        /// Attractive for wetting liquids and weakening with the gap.
        #[test]
        fn attractive_and_decreasing(gap in 0.0..1e-3f64, dh in 1e-9..1e-4f64, r in 1e-4..1e-2f64, vrel in 1e-6..1e-2f64, th in 0.0..1.2f64) {
            let v = vrel * r.powi(3);
            let f1 = bridge_force(gap, r, v, 0.072, th);
            let f2 = bridge_force(gap + dh, r, v, 0.072, th);
            prop_assert!(f1 < 0.0);
            prop_assert!(f2.abs() <= f1.abs() * (1.0 + 1e-12));
            prop_assert!(f1.is_finite());
        }
    }
}
