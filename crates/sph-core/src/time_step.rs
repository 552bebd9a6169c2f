//! Time-step bounds for SPH water (paper eq. 19 after [Goswami 2014], the viscous bound, and the
//! flow bound of incompressible water).
//!
//! * sound/CFL: `Δt ≤ λ_o r / (c_s + |v|_max)`, eq. 19's first term with the largest flow speed
//!   added to the speed of sound (a CFL condition, so that fast jets are resolved too);
//! * force: `Δt ≤ λ_f √(r m / F_max) = λ_f √(r / |a|_max)`, eq. 19's second term;
//! * viscous: `Δt ≤ 0.125 ℓ² / ν` ([Morris 1997]), `ν` the effective kinematic viscosity;
//! * flow (incompressible water, [`crate::dfsph`]): `Δt ≤ λ 2r / |v|_max`, the CFL condition on
//!   the particle diameter with no speed of sound ([Bender 2017]; SPlisHSPlasH's CFL condition has
//!   this form, with its `λ` = 0.4 × its CFL factor).
//!
//! `r` is the particle radius (m), `ℓ` the smoothing length (m).

use loam_base::{Forces, Real, StepContext};
use rayon::prelude::*;

/// Eq. 19 first term with the flow speed: `λ_o r / (c + v_max)`, s.
pub fn sound_bound(cfl_number: Real, particle_radius: Real, speed_of_sound: Real, max_speed: Real) -> Real {
    cfl_number * particle_radius / (speed_of_sound + max_speed)
}

/// Eq. 19 second term: `λ_f √(r / |a|_max)`, s (infinite when no particle accelerates).
pub fn force_bound(force_number: Real, particle_radius: Real, max_acceleration: Real) -> Real {
    if max_acceleration > 0.0 {
        force_number * (particle_radius / max_acceleration).sqrt()
    } else {
        Real::INFINITY
    }
}

/// The flow's CFL bound `λ 2r / |v|_max`, s (infinite for water at rest): a particle moves at
/// most `λ` diameters in a step.
pub fn flow_bound(cfl_number: Real, particle_radius: Real, max_speed: Real) -> Real {
    if max_speed > 0.0 {
        cfl_number * 2.0 * particle_radius / max_speed
    } else {
        Real::INFINITY
    }
}

/// Viscous diffusion bound `0.125 ℓ² / ν`, s (infinite for `ν = 0`).
pub fn viscous_bound(smoothing_length: Real, kinematic_viscosity: Real) -> Real {
    if kinematic_viscosity > 0.0 {
        0.125 * smoothing_length * smoothing_length / kinematic_viscosity
    } else {
        Real::INFINITY
    }
}

/// The largest water speed `|v|` (m/s) and acceleration `|F/m + g|` (m/s²) of a step, with
/// the step's total `forces`: what the speed and force bounds of both water solvers take. Over
/// this process's own water only, on a rank of a run over several processes
/// ([`StepContext::owns_water`]).
pub fn water_maxima(ctx: &StepContext<'_>, forces: &Forces) -> (Real, Real) {
    let water = &ctx.state.water;
    let (max_speed2, max_accel2) = water
        .velocity
        .par_iter()
        .zip(forces.water.par_iter().zip(water.mass.par_iter()))
        .enumerate()
        .filter(|(i, _)| ctx.owns_water(*i))
        .map(|(_, (v, (f, m)))| (v.norm_squared(), (f / *m + ctx.gravity).norm_squared()))
        .reduce(|| (0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
    (max_speed2.sqrt(), max_accel2.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn bounds_shrink_with_speed_and_force(r in 1e-4..1.0f64, c in 1.0..100.0f64, v in 0.0..100.0f64, a in 0.0..1e4f64) {
            prop_assert!(sound_bound(0.4, r, c, v + 1.0) < sound_bound(0.4, r, c, v));
            prop_assert!(force_bound(0.25, r, a + 1.0) < force_bound(0.25, r, a));
            prop_assert!(sound_bound(0.4, 2.0 * r, c, v) > sound_bound(0.4, r, c, v));
        }
    }

    proptest! {
        /// The flow bound moves a particle `λ` diameters at the top speed, and is far longer
        /// than the sound bound at the same speed (the point of an incompressible solver).
        #[test]
        fn the_flow_bound_is_a_fraction_of_a_diameter(r in 1e-4..1.0f64, v in 1e-3..100.0f64, c in 10.0..100.0f64) {
            let dt = flow_bound(0.4, r, v);
            prop_assert!((dt * v - 0.4 * 2.0 * r).abs() <= 1e-12 * r);
            prop_assert!(dt > sound_bound(0.4, r, c, v));
        }
    }

    #[test]
    fn zero_acceleration_and_viscosity_do_not_bound() {
        assert_eq!(flow_bound(0.4, 0.01, 0.0), Real::INFINITY);
        assert_eq!(force_bound(0.25, 0.01, 0.0), Real::INFINITY);
        assert_eq!(viscous_bound(0.01, 0.0), Real::INFINITY);
    }
}
