//! Monaghan artificial viscosity in the form of [Becker 2007], eq. 11:
//!
//! `Π_ij = −ν (v_ij · x_ij) / (|x_ij|² + ε ℓ²)` when `v_ij · x_ij < 0`, else 0, with
//! `ν = 2 α ℓ c / (ρ_i + ρ_j)`, `ℓ` the smoothing length (m), `c` the speed of sound (m/s),
//! `ε = 0.01`. The acceleration is `a_i = −Σ_j m_j Π_ij ∇W_ij` (Π in m⁵/(kg s²)).
//! The effective kinematic viscosity in 3D is `α ℓ c / 10` ([Monaghan 2005]).

use loam_base::Real;

/// Regularisation `ε` of the denominator (keeps coincident particles finite).
pub const EPSILON: Real = 0.01;

/// `Π_ij` for `v_ij · x_ij` (m²/s), `|x_ij|²` (m²), smoothing length `ℓ` (m), speed of sound
/// (m/s), the two densities (kg/m³) and `α` (dimensionless).
#[inline]
pub fn monaghan_pi(
    v_dot_x: Real,
    r2: Real,
    smoothing_length: Real,
    speed_of_sound: Real,
    density_i: Real,
    density_j: Real,
    alpha: Real,
) -> Real {
    if v_dot_x >= 0.0 {
        return 0.0;
    }
    let nu = 2.0 * alpha * smoothing_length * speed_of_sound / (density_i + density_j);
    -nu * v_dot_x / (r2 + EPSILON * smoothing_length * smoothing_length)
}

/// Effective kinematic viscosity `α ℓ c / 10` of the artificial viscosity in 3D, m²/s.
pub fn effective_kinematic_viscosity(alpha: Real, smoothing_length: Real, speed_of_sound: Real) -> Real {
    alpha * smoothing_length * speed_of_sound / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn dissipates_only_approaching_pairs(vx in -10.0..10.0f64, r2 in 0.0..1.0f64, a in 0.0..1.0f64) {
            let pi = monaghan_pi(vx, r2, 0.1, 20.0, 1000.0, 1010.0, a);
            prop_assert!(pi.is_finite());
            prop_assert!(pi >= 0.0);
            if vx >= 0.0 { prop_assert_eq!(pi, 0.0); }
            // symmetric in the pair
            prop_assert_eq!(pi, monaghan_pi(vx, r2, 0.1, 20.0, 1010.0, 1000.0, a));
        }
    }
}
