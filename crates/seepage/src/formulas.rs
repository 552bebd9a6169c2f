//! Pure seepage formulas (paper §4.2 with ERRATA 8, 13, 15, 16). SI units.

use loam_base::Real;

/// Standard gravity `g_n`, m/s², for the unit weight of water `γ_w = ρ_0 g_n`. The drag uses the
/// standard unit weight, not the scene's gravity: `C_d` plays the role of a hydraulic
/// conductivity `K = k ρ g_n / μ`, so `γ_w / C_d = μ / k` does not depend on the local gravity
/// (a zero-gravity scene still has drag).
pub const STANDARD_GRAVITY: Real = 9.80665;

/// Volume of a spherical grain, `V_k = 4/3 π r³` (m³; the shared definition of loam-base).
pub use loam_base::sphere_volume as grain_volume;

/// Porosity from the kernel-summed solid fraction, `n = 1 − Σ_k V_k W` (eq. 10), clamped to
/// `[min_porosity, 1]` (ERRATA 15: dense packings can make the sum exceed 1). Dimensionless.
#[inline]
pub fn porosity(solid_fraction: Real, min_porosity: Real) -> Real {
    (1.0 - solid_fraction).clamp(min_porosity, 1.0)
}

/// Saturation of a grain, `S = clamp(Σ_j V_j W_kj / n_k, 0, 1)` (ERRATA 8): the water volume
/// fraction around the grain over its pore fraction. `porosity` must be > 0 (it is clamped to
/// `n_min` upstream); a non-positive value gives `S = 1` when any water is present.
#[inline]
pub fn saturation(water_fraction: Real, porosity: Real) -> Real {
    if water_fraction <= 0.0 {
        0.0
    } else if porosity <= 0.0 {
        1.0
    } else {
        (water_fraction / porosity).clamp(0.0, 1.0)
    }
}

/// Drag coefficient of a grain, `β_k = V_k γ_w (1 − n_k)² / (C_d n_k)` (N s/m), so that the drag
/// on the grain is `F_k^d = β_k (v̄_k − v_k)` (eq. 12 multiplied by the grain volume and with the
/// sign of eq. 8, ERRATA 13: the grain is pulled towards the water velocity).
///
/// `grain_volume` m³, `porosity` in (0, 1], `unit_weight` `γ_w = ρ_0 g_n` in N/m³,
/// `drag_coefficient` `C_d` in m/s (the paper's replacement of the Kozeny–Carman constant).
#[inline]
pub fn drag_coefficient(grain_volume: Real, porosity: Real, unit_weight: Real, drag_coefficient: Real) -> Real {
    let solid = 1.0 - porosity;
    grain_volume * unit_weight * solid * solid / (drag_coefficient * porosity)
}

/// `φ(x) = (1 − e^{−x}) / x` for `x = λ Δt ≥ 0`, with `φ(0) = 1` (dimensionless).
///
/// A relative velocity `u` relaxing as `u' = −λ u` loses `u (1 − e^{−λΔt})` in one step exactly;
/// the explicit drag would remove `u λ Δt`, which overshoots (and diverges) once `λ Δt > 2`
/// (ERRATA 16). Scaling the drag coefficient by `φ(λΔt)` gives the exact exponential decay for an
/// isolated pair and never removes more than the whole relative velocity.
#[inline]
pub fn relaxation_factor(x: Real) -> Real {
    if x < 1e-6 { 1.0 - 0.5 * x } else { -(-x).exp_m1() / x }
}

/// Terminal velocity (m/s) of a porous block of grains settling through still water under the
/// model's drag, when the water's counterflow is negligible: buoyant weight equals drag,
/// `(ρ_s − ρ_w) g V_k = β_k v`, so `v = (ρ_s − ρ_w) g C_d n / (γ_w (1 − n)²)`.
pub fn darcy_settling_velocity(
    grain_density: Real,
    rest_density: Real,
    gravity: Real,
    porosity: Real,
    drag_coefficient: Real,
) -> Real {
    let unit_weight = rest_density * STANDARD_GRAVITY;
    (grain_density - rest_density) * gravity * drag_coefficient * porosity / (unit_weight * (1.0 - porosity).powi(2))
}

/// The model's hydraulic conductivity for the Darcy flux (m/s) through a fixed bed of
/// porosity `n`: the drag per unit volume is `(1 − n)/V_k · β_k v = γ_w (1 − n)³/(C_d n) v` for
/// the interstitial speed `v` (grains fully wetted), the driving force on the pore water
/// `n ρ_0 g_n i` (with the default superficial pore model, the buoyancy term removes the weight
/// of the grain share of the overlapping water), so `v = C_d n² i / (1 − n)³` and the flux
/// `q = n v = K i` with `K = C_d n³ / (1 − n)³`. (Kozeny–Carman has `(1 − n)²`; the extra
/// `1 − n` comes from multiplying eq. 12 by the grain volume, ERRATA 13.)
pub fn model_conductivity_flux(porosity: Real, drag_coefficient: Real) -> Real {
    drag_coefficient * porosity.powi(3) / (1.0 - porosity).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reference_code_value_at_n_0_4() {
        // VALIDATION §5.1: k = c_d n³/(1−n)² = 0.0889 m/s for c_d = 0.5, n = 0.4, and
        // the drag per volume ρ0 g n²/k = ρ0 g (1−n)²/(c_d n).
        let (n, cd): (Real, Real) = (0.4, 0.5);
        let k = cd * n.powi(3) / (1.0 - n).powi(2);
        assert!((k - 0.0889).abs() < 1e-4);
        let gw = 1000.0 * STANDARD_GRAVITY;
        assert!((drag_coefficient(1.0, n, gw, cd) - gw * n * n / k).abs() < 1e-9 * gw);
    }

    #[test]
    fn relaxation_factor_limits() {
        assert_eq!(relaxation_factor(0.0), 1.0);
        assert!((relaxation_factor(1e-7) - (1.0 - 5e-8)).abs() < 1e-15);
        assert!((relaxation_factor(1.0) - (1.0 - (-1f64).exp())).abs() < 1e-15);
        // Stiff: the drag impulse never exceeds the relative momentum.
        assert!(relaxation_factor(1e9) * 1e9 <= 1.0);
        // Continuous across the series switch.
        assert!((relaxation_factor(1e-6 * (1.0 - 1e-12)) - relaxation_factor(1e-6 * (1.0 + 1e-12))).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn porosity_and_saturation_stay_in_range(phi in -1.0..3.0f64, nmin in 1e-6..0.5f64, a in 0.0..3.0f64) {
            let n = porosity(phi, nmin);
            prop_assert!((nmin..=1.0).contains(&n));
            let s = saturation(a, n);
            prop_assert!((0.0..=1.0).contains(&s));
            prop_assert!(s.is_finite());
        }

        #[test]
        fn drag_coefficient_positive_decreasing_in_porosity(n in 1e-4..0.999f64, dn in 1e-4..0.1f64, cd in 1e-3..1.0f64) {
            let b = drag_coefficient(1e-9, n, 9810.0, cd);
            prop_assert!(b > 0.0 && b.is_finite());
            let n2 = (n + dn).min(1.0);
            prop_assert!(drag_coefficient(1e-9, n2, 9810.0, cd) < b);
            prop_assert_eq!(drag_coefficient(1e-9, 1.0, 9810.0, cd), 0.0);
        }

        /// The relaxed drag impulse `β φ(λΔt) Δt` never exceeds `1/λ` (no overshoot) and is
        /// the exact exponential decay `(1 − e^{−λΔt})/λ`.
        #[test]
        fn relaxation_never_overshoots(x in 0.0..1e6f64) {
            let f = relaxation_factor(x);
            prop_assert!(f > 0.0 && f <= 1.0);
            prop_assert!(f * x <= 1.0 + 1e-15);
        }

        /// The settling velocity balances the buoyant weight with the drag of
        /// [`drag_coefficient`] (the two formulas agree), and is zero for neutral grains.
        #[test]
        fn settling_velocity_balances_weight_and_drag(n in 0.05..0.95f64, cd in 1e-3..1.0f64, rho_s in 1000.0..8000.0f64, v_k in 1e-12..1e-6f64) {
            let v = darcy_settling_velocity(rho_s, 1000.0, STANDARD_GRAVITY, n, cd);
            let beta = drag_coefficient(v_k, n, 1000.0 * STANDARD_GRAVITY, cd);
            let weight = (rho_s - 1000.0) * STANDARD_GRAVITY * v_k;
            prop_assert!((beta * v - weight).abs() <= 1e-12 * weight.max(1e-300));
            prop_assert_eq!(darcy_settling_velocity(1000.0, 1000.0, STANDARD_GRAVITY, n, cd), 0.0);
        }
    }
}
