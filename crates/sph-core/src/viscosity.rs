//! Monaghan artificial viscosity in the form of [Becker 2007], eq. 11:
//!
//! `Π_ij = −ν (v_ij · x_ij) / (|x_ij|² + ε ℓ²)` when `v_ij · x_ij < 0`, else 0, with
//! `ν = 2 α ℓ c / (ρ_i + ρ_j)`, `ℓ` the smoothing length (m), `c` the speed of sound (m/s),
//! `ε = 0.01`. The acceleration is `a_i = −Σ_j m_j Π_ij ∇W_ij` (Π in m⁵/(kg s²)).
//! The effective kinematic viscosity in 3D is `α ℓ c / 10` ([Monaghan 2005]).
//!
//! Incompressible water ([`crate::dfsph_term`]) has no speed of sound, so its viscosity is
//! given as a kinematic viscosity `ν` (m²/s) and acts on every pair, approaching or not
//! ([Morris 1997] eq. 8 in the form of [Monaghan 2005] §6.1, as SPlisHSPlasH's "standard"
//! viscosity): `a_i = Σ_j m_j χ_ij ∇W_ij`, `χ_ij = 2(d+2) ν (v_ij · x_ij) / (ρ̄_ij (|x_ij|² + ε ℓ²))`,
//! `d = 3`, `ρ̄_ij = (ρ_i + ρ_j)/2` (symmetric, so momentum is conserved). For an approaching
//! pair it is the Monaghan term with `α ℓ c / 10 = ν`.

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

/// `χ_ij` of the laminar viscosity for `v_ij · x_ij` (m²/s), `|x_ij|²` (m²), smoothing length
/// `ℓ` (m), kinematic viscosity `ν` (m²/s) and the two densities (kg/m³); m⁵/(kg s²).
#[inline]
pub fn laminar_chi(
    v_dot_x: Real,
    r2: Real,
    smoothing_length: Real,
    kinematic_viscosity: Real,
    density_i: Real,
    density_j: Real,
) -> Real {
    let mean_density = 0.5 * (density_i + density_j);
    10.0 * kinematic_viscosity * v_dot_x / (mean_density * (r2 + EPSILON * smoothing_length * smoothing_length))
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

        /// The laminar term is symmetric in the pair, acts on receding pairs too, and for an
        /// approaching pair is the Monaghan term with the same effective viscosity.
        #[test]
        fn laminar_viscosity_is_monaghan_with_the_same_nu(vx in -10.0..10.0f64, r2 in 0.0..1.0f64, nu in 0.0..1e-2f64, rho in 900.0..1100.0f64) {
            let (ell, c) = (0.1, 20.0);
            let chi = laminar_chi(vx, r2, ell, nu, rho, 1000.0);
            prop_assert!(chi.is_finite());
            prop_assert_eq!(chi, laminar_chi(vx, r2, ell, nu, 1000.0, rho));
            prop_assert!(chi * vx >= 0.0);
            let alpha = 10.0 * nu / (ell * c);
            prop_assert!((effective_kinematic_viscosity(alpha, ell, c) - nu).abs() <= 1e-15);
            if vx < 0.0 {
                let pi = monaghan_pi(vx, r2, ell, c, rho, 1000.0, alpha);
                prop_assert!((chi + pi).abs() <= 1e-9 * pi.abs().max(1e-300), "{chi} vs {pi}");
            }
        }
    }
}
