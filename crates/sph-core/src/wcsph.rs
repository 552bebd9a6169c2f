//! The WCSPH term `"sph.wcsph"` ([Becker 2007]): symmetric pressure force and Monaghan
//! artificial viscosity between water particles,
//!
//! `F_i = −m_i Σ_j m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇W_ij`   (B&T 2007 eq. 6 and 11), N.
//!
//! Each pair's contribution is antisymmetric to round-off (`∇W_ij = −∇W_ji`, `Π_ij = Π_ji`), so
//! the term conserves linear momentum. Density and pressure come from the pre-pass
//! ([`crate::density`]).

use crate::params::Water;
use crate::{time_step, viscosity};
use loam_base::{Forces, ParamError, Real, StepContext, Term, TermError, TermId, TimeStepBound, Vec3, term::Needs};
use rayon::prelude::*;

/// User parameters of `"sph.wcsph"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WcsphParams {
    /// Artificial viscosity `α` (dimensionless, ≥ 0; typical 0.01–0.1).
    #[serde(default = "default_alpha")]
    pub viscosity: Real,
    /// `λ_o` of paper eq. 19 (CFL number on the particle radius), in (0, 1].
    #[serde(default = "default_cfl")]
    pub cfl_number: Real,
    /// `λ_f` of paper eq. 19 (force criterion), in (0, 1].
    #[serde(default = "default_force_number")]
    pub force_number: Real,
}

fn default_alpha() -> Real {
    0.02
}
fn default_cfl() -> Real {
    0.4
}
fn default_force_number() -> Real {
    0.25
}

impl Default for WcsphParams {
    fn default() -> Self {
        WcsphParams {
            viscosity: default_alpha(),
            cfl_number: default_cfl(),
            force_number: default_force_number(),
        }
    }
}

impl WcsphParams {
    /// Checks the parameters and binds them to the water material.
    pub fn validate(&self, water: &Water) -> Result<Wcsph, ParamError> {
        Ok(Wcsph {
            water: *water,
            alpha: ParamError::non_negative("viscosity", self.viscosity)?,
            cfl_number: ParamError::in_range("cfl_number", self.cfl_number, 1e-6, 1.0, "in (0, 1]")?,
            force_number: ParamError::in_range("force_number", self.force_number, 1e-6, 1.0, "in (0, 1]")?,
        })
    }
}

/// Pressure and artificial viscosity between water particles.
#[derive(Debug, Clone)]
pub struct Wcsph {
    water: Water,
    alpha: Real,
    cfl_number: Real,
    force_number: Real,
}

impl Wcsph {
    /// Stable id in scene files.
    pub const ID: TermId = "sph.wcsph";

    /// The water material.
    pub fn water(&self) -> &Water {
        &self.water
    }

    /// The artificial viscosity `α`.
    pub fn viscosity(&self) -> Real {
        self.alpha
    }

    /// The bounds of this term (paper eq. 19 and the viscous bound) for the largest water
    /// speed (m/s) and acceleration `|F/m + g|` (m/s²): `sph.cfl`, `sph.force`, `sph.viscous`.
    pub fn bounds_for(&self, max_speed: Real, max_acceleration: Real, out: &mut Vec<TimeStepBound>) {
        let r = self.water.particle_radius;
        let c = self.water.speed_of_sound;
        out.push(TimeStepBound {
            name: "sph.cfl",
            max_dt: time_step::sound_bound(self.cfl_number, r, c, max_speed),
        });
        out.push(TimeStepBound {
            name: "sph.force",
            max_dt: time_step::force_bound(self.force_number, r, max_acceleration),
        });
        let ell = self.water.kernel.smoothing_length();
        let nu = viscosity::effective_kinematic_viscosity(self.alpha, ell, c);
        out.push(TimeStepBound {
            name: "sph.viscous",
            max_dt: time_step::viscous_bound(ell, nu),
        });
    }
}

impl Term for Wcsph {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            water_neighbors: true,
            fluid_density: true,
            ..Needs::NONE
        }
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let fields = ctx.fluid_fields()?;
        let grid = ctx.water_grid()?;
        let water = &ctx.state.water;
        let kernel = self.water.kernel;
        let support = kernel.support_radius();
        let ell = kernel.smoothing_length();
        let (c, alpha) = (self.water.speed_of_sound, self.alpha);
        forces.water.par_iter_mut().enumerate().for_each(|(i, f)| {
            let (xi, vi) = (&water.position[i], &water.velocity[i]);
            let rho_i = fields.density[i];
            let pi_term = fields.pressure[i] / (rho_i * rho_i);
            let mut acc = Vec3::zeros();
            grid.for_each_neighbor(xi, support, |j, d, r2| {
                let j = j as usize;
                if r2 <= 0.0 {
                    return; // self (and exactly coincident particles: zero gradient)
                }
                let rho_j = fields.density[j];
                let mut coefficient = pi_term + fields.pressure[j] / (rho_j * rho_j);
                if alpha > 0.0 {
                    let v_dot_x = (vi - water.velocity[j]).dot(&d);
                    coefficient += viscosity::monaghan_pi(v_dot_x, r2, ell, c, rho_i, rho_j, alpha);
                }
                acc -= kernel.gradient(&d, r2) * (water.mass[j] * coefficient);
            });
            *f += acc * water.mass[i];
        });
        Ok(())
    }

    fn time_step_bounds(&self, ctx: &StepContext<'_>, forces: &Forces, out: &mut Vec<TimeStepBound>) {
        let (max_speed, max_acceleration) = crate::time_step::water_maxima(ctx, forces);
        self.bounds_for(max_speed, max_acceleration, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::WaterParams;
    use loam_base::term::FluidFields;
    use loam_base::{NeighborGrid, ParticleSet, State};
    use proptest::prelude::*;

    proptest! {
        /// Two particles: the pair force (pressure + viscosity) is equal and opposite to the bit.
        #[test]
        fn pair_force_is_antisymmetric(d in proptest::array::uniform3(-0.03..0.03f64), v in proptest::array::uniform3(-2.0..2.0f64), rho in proptest::array::uniform3(990.0..1100.0f64)) {
            let water = WaterParams::new(0.01, 20.0).validate().unwrap();
            let term = WcsphParams { viscosity: 0.1, ..WcsphParams::default() }.validate(&water).unwrap();
            let mut set = ParticleSet::at_rest(vec![Vec3::zeros(), Vec3::from(d)], water.particle_mass(), water.particle_radius);
            set.velocity[1] = Vec3::from(v);
            let state = State { water: set, ..State::default() };
            let mut grid = NeighborGrid::new(water.kernel.support_radius());
            grid.rebuild(&state.water.position);
            let fields = FluidFields { density: vec![rho[0], rho[1]], pressure: vec![water.pressure(rho[0]), water.pressure(rho[2])] };
            let ctx = StepContext::new(&state, Vec3::zeros()).with_water_grid(&grid).with_fluid_fields(&fields);
            let mut f = Forces::default();
            f.reset(&state);
            term.accumulate(&ctx, &mut f).unwrap();
            prop_assert_eq!(f.water[0], -f.water[1]);
            // compressed pairs repel
            if fields.pressure[0] > 0.0 && Vec3::from(d).norm() > 1e-9 && Vec3::from(v).norm() == 0.0 {
                prop_assert!(f.water[1].dot(&Vec3::from(d)) >= 0.0);
            }
        }
    }
}
