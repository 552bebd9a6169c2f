//! The term `"sph.dfsph"`: incompressible water by divergence-free SPH ([Bender 2015],
//! [Bender 2017]), the alternative to `"sph.wcsph"` (a scene uses one of the two).
//!
//! Its step is set by the flow, not by a speed of sound: the CFL bound on the particle
//! diameter ([`time_step::flow_bound`]), the force bound and the viscous bound. The pressure is
//! not an equation of state but the result of two solves ([`crate::dfsph`]), which the step
//! runs in stages of their own ([`Projection`]):
//!
//! * **stage 2** (the density): the neighbour lists of the step are built once, and the density
//!   summation's kernel sums come out of the same pass ([`Projection::neighbourhoods`]);
//! * **stage 2b** (after the density, before the forces): the factors `α_i` are computed, and
//!   the divergence-free solve makes
//!   `Dρ/Dt = 0` on the velocities at the start of the step ([Bender 2017] Algorithm 2);
//! * **stage 3**: this term's force is the laminar viscosity between water particles
//!   ([`viscosity::laminar_chi`]), `F_i = m_i Σ_j m_j χ_ij ∇W_ij` (N);
//! * **stage 4c** (after the implicit forces, with the chosen step `Δt`): the predicted
//!   velocities `v* = v + Δt (F/m + g)` go through the constant-density solve
//!   ([Bender 2017] Algorithm 3), and the change it makes is added as the pressure force
//!   `m_i (v**_i − v*_i) / Δt`, so that the integration (stage 5) lands on the solved velocity.
//!
//! With [Akinci 2012] walls, the walls are inside both solves, and `sph.akinci_boundary` adds
//! only its friction. The pressure that other terms read (the buoyancy's `∇p`) is
//! `p_i = κ_i ρ_i` of the last constant-density solve. Units: SI.

use crate::dfsph::{Neighbourhoods, PressureSolver, SolveSettings};
use crate::params::Water;
use crate::{time_step, viscosity};
use loam_base::{
    Forces, Group, KernelSums, ParamError, Projection, Real, SolveOutcome, StepContext, Term, TermError, TermId,
    TimeStepBound, Vec3, term::Needs,
};
use rayon::prelude::*;

/// What a solve that stops at its iteration limit above its tolerance does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnIterationLimit {
    /// A constant-density solve that stops at the limit: the step is taken again with half
    /// the step, up to 4 times, and the steps after it are held to the step that converged,
    /// growing back by 1.2× after each step whose solve took at most half the iteration limit
    /// (the bound `sph.density_solve`; CPU backend without soil
    /// sub-steps; elsewhere only the steps after it are held). A solve still at the limit,
    /// and a divergence-free solve at the limit, go on as with `Warn` (default: a first step
    /// of a deep column from rest needs many iterations at the largest step and is blasted
    /// apart if it goes on unconverged).
    #[default]
    Retry,
    /// Go on with the velocities reached, count the step in the run statistics and warn
    /// (splashing water has a few such steps).
    Warn,
    /// Stop the run with an error naming the solve and the error reached.
    Stop,
}

/// User parameters of `"sph.dfsph"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DfsphParams {
    /// Kinematic viscosity `ν` of the water between particles, m²/s (≥ 0). Water is 1e-6; at
    /// millimetre-to-centimetre spacings a larger value (1e-4–1e-2) damps the particle noise,
    /// as the artificial viscosity of WCSPH does.
    #[serde(default = "default_viscosity")]
    pub viscosity: Real,
    /// `λ` of the flow's CFL bound `Δt ≤ λ 2r / |v|max`, in (0, 1] (0.2 is SPlisHSPlasH's CFL
    /// factor 0.5).
    #[serde(default = "default_cfl")]
    pub cfl_number: Real,
    /// `λ_f` of the force bound (paper eq. 19's second term), in (0, 1].
    #[serde(default = "default_force_number")]
    pub force_number: Real,
    /// Largest average density error `⟨max(ρ* − ρ0, 0)⟩ / ρ0` of the constant-density solve
    /// (dimensionless; 5e-4 is 0.05 %), in [1e-7, 0.1].
    #[serde(default = "default_density_tolerance")]
    pub density_tolerance: Real,
    /// Largest average divergence error `⟨max(Dρ/Dt, 0)⟩ Δt / ρ0` of the divergence-free solve
    /// (dimensionless; 1e-3 is 0.1 %), in [1e-7, 0.1].
    #[serde(default = "default_divergence_tolerance")]
    pub divergence_tolerance: Real,
    /// Iterations of the constant-density solve at least (≥ 1; [Bender 2017]: 2).
    #[serde(default = "default_min_iterations")]
    pub min_iterations: u32,
    /// Iterations of either solve at most (≥ the minimum, ≤ 10 000).
    #[serde(default = "default_max_iterations")]
    pub max_iterations: u32,
    /// Whether each solve starts from half the stiffness of the previous step.
    #[serde(default = "default_true")]
    pub warm_start: bool,
    /// Whether the divergence-free solve runs (without it the water is only kept at its rest
    /// density, and is noisier).
    #[serde(default = "default_true")]
    pub divergence_solve: bool,
    /// What a solve that reaches `max_iterations` above its tolerance does.
    #[serde(default)]
    pub on_iteration_limit: OnIterationLimit,
}

fn default_viscosity() -> Real {
    1e-3
}
fn default_cfl() -> Real {
    0.2
}
fn default_force_number() -> Real {
    0.25
}
fn default_density_tolerance() -> Real {
    5e-4
}
fn default_divergence_tolerance() -> Real {
    1e-3
}
fn default_min_iterations() -> u32 {
    2
}
fn default_max_iterations() -> u32 {
    100
}
fn default_true() -> bool {
    true
}

impl Default for DfsphParams {
    fn default() -> Self {
        DfsphParams {
            viscosity: default_viscosity(),
            cfl_number: default_cfl(),
            force_number: default_force_number(),
            density_tolerance: default_density_tolerance(),
            divergence_tolerance: default_divergence_tolerance(),
            min_iterations: default_min_iterations(),
            max_iterations: default_max_iterations(),
            warm_start: true,
            divergence_solve: true,
            on_iteration_limit: OnIterationLimit::Retry,
        }
    }
}

impl DfsphParams {
    /// Checks the parameters and binds them to the water material.
    pub fn validate(&self, water: &Water) -> Result<Dfsph, ParamError> {
        let tolerance = |name, v| ParamError::in_range(name, v, 1e-7, 0.1, "in [1e-7, 0.1]");
        let min_iterations = self.min_iterations;
        if min_iterations == 0 || self.max_iterations < min_iterations || self.max_iterations > 10_000 {
            return Err(ParamError::Inconsistent(format!(
                "`min_iterations` ({}) must be ≥ 1 and `max_iterations` ({}) between it and 10000",
                min_iterations, self.max_iterations
            )));
        }
        Ok(Dfsph {
            water: *water,
            kinematic_viscosity: ParamError::non_negative("viscosity", self.viscosity)?,
            cfl_number: ParamError::in_range("cfl_number", self.cfl_number, 1e-6, 1.0, "in (0, 1]")?,
            force_number: ParamError::in_range("force_number", self.force_number, 1e-6, 1.0, "in (0, 1]")?,
            settings: SolveSettings {
                density_tolerance: tolerance("density_tolerance", self.density_tolerance)?,
                divergence_tolerance: tolerance("divergence_tolerance", self.divergence_tolerance)?,
                min_density_iterations: min_iterations,
                max_iterations: self.max_iterations,
                warm_start: self.warm_start,
            },
            divergence_solve: self.divergence_solve,
            on_iteration_limit: self.on_iteration_limit,
            neighbours: Neighbourhoods::default(),
            lists_are_current: false,
            solver: PressureSolver::default(),
        })
    }
}

/// Incompressible water: laminar viscosity, the flow's bounds and the two pressure solves.
#[derive(Debug, Clone)]
pub struct Dfsph {
    water: Water,
    kinematic_viscosity: Real,
    cfl_number: Real,
    force_number: Real,
    settings: SolveSettings,
    divergence_solve: bool,
    on_iteration_limit: OnIterationLimit,
    /// This step's neighbour lists (stage 2, or 2b when the core did not ask for them), reused
    /// by both solves.
    neighbours: Neighbourhoods,
    /// Whether `neighbours` were built in this step's stage 2 ([`Projection::neighbourhoods`]),
    /// so that stage 2b does not build them again.
    lists_are_current: bool,
    solver: PressureSolver,
}

impl Dfsph {
    /// Stable id in scene files.
    pub const ID: TermId = "sph.dfsph";

    /// The water material.
    pub fn water(&self) -> &Water {
        &self.water
    }

    /// The kinematic viscosity `ν`, m²/s.
    pub fn kinematic_viscosity(&self) -> Real {
        self.kinematic_viscosity
    }

    /// The solves' tolerances and limits.
    pub fn solve_settings(&self) -> &SolveSettings {
        &self.settings
    }

    /// The bounds of this term for the largest water speed (m/s) and acceleration `|F/m + g|`
    /// (m/s²): `sph.flow_cfl`, `sph.force`, `sph.viscous`.
    pub fn bounds_for(&self, max_speed: Real, max_acceleration: Real, out: &mut Vec<TimeStepBound>) {
        let r = self.water.particle_radius;
        out.push(TimeStepBound {
            name: "sph.flow_cfl",
            max_dt: time_step::flow_bound(self.cfl_number, r, max_speed),
        });
        out.push(TimeStepBound {
            name: "sph.force",
            max_dt: time_step::force_bound(self.force_number, r, max_acceleration),
        });
        out.push(TimeStepBound {
            name: "sph.viscous",
            max_dt: time_step::viscous_bound(self.water.kernel.smoothing_length(), self.kinematic_viscosity),
        });
    }

    /// Whether the divergence-free solve runs at the start of each step.
    pub fn divergence_solve(&self) -> bool {
        self.divergence_solve
    }

    /// The outcome of the divergence-free solve as the run goes on (for a backend that runs
    /// the solves itself, the GPU's): see [`Dfsph::checked`].
    pub fn checked_divergence(&self, outcome: SolveOutcome) -> Result<SolveOutcome, TermError> {
        self.checked("divergence-free solve", outcome, self.settings.divergence_tolerance)
    }

    /// The outcome of the constant-density solve as the run goes on: see [`Dfsph::checked`].
    pub fn checked_density(&self, outcome: SolveOutcome) -> Result<SolveOutcome, TermError> {
        self.checked("constant-density solve", outcome, self.settings.density_tolerance)
    }

    /// The outcome as the run goes on: `Ok` unless the solve stopped above its tolerance and
    /// the term was told to stop then.
    fn checked(&self, solve: &'static str, outcome: SolveOutcome, tolerance: Real) -> Result<SolveOutcome, TermError> {
        if outcome.converged || self.on_iteration_limit != OnIterationLimit::Stop {
            return Ok(outcome);
        }
        Err(TermError::NotConverged {
            solve,
            iterations: outcome.iterations,
            error: outcome.error,
            tolerance,
        })
    }
}

impl Term for Dfsph {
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

    /// The laminar viscosity between water particles (the pressure comes from the solves), on
    /// the neighbour lists of stage 2b ([`Projection::begin`] must have run for this state).
    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let nu = self.kinematic_viscosity;
        if nu == 0.0 {
            return Ok(());
        }
        let fields = ctx.fluid_fields()?;
        let water = &ctx.state.water;
        let lists = &self.neighbours;
        if lists.len() != water.len() {
            return Err(TermError::MissingInput(
                "the neighbour lists of stage 2b (`Projection::begin`)",
            ));
        }
        let ell = self.water.kernel.smoothing_length();
        forces.water.par_iter_mut().enumerate().for_each(|(i, f)| {
            let (vi, rho_i) = (&water.velocity[i], fields.density[i]);
            let mut acc = Vec3::zeros();
            for n in lists.water_of(i) {
                let j = n.index as usize;
                let d = water.position[i] - water.position[j];
                let v_dot_x = (vi - water.velocity[j]).dot(&d);
                let chi = viscosity::laminar_chi(v_dot_x, d.norm_squared(), ell, nu, rho_i, fields.density[j]);
                acc += n.mass_gradient.get() * chi;
            }
            *f += acc * water.mass[i];
        });
        Ok(())
    }

    fn time_step_bounds(&self, ctx: &StepContext<'_>, forces: &Forces, out: &mut Vec<TimeStepBound>) {
        let (max_speed, max_acceleration) = crate::time_step::water_maxima(ctx, forces);
        self.bounds_for(max_speed, max_acceleration, out);
    }

    fn on_reorder(&mut self, group: Group, permutation: &[u32]) {
        if group == Group::Water {
            self.solver.permute(permutation);
        }
    }

    fn projection(&mut self) -> Option<&mut dyn Projection> {
        Some(self)
    }
}

impl Dfsph {
    /// Builds the step's neighbour lists on `ctx`'s grids.
    fn build_lists(&mut self, ctx: &StepContext<'_>) -> Result<(), TermError> {
        let water = &ctx.state.water;
        let boundary = match ctx.boundary_grid() {
            Ok(grid) if !ctx.state.boundary.is_empty() => Some((&ctx.state.boundary, grid)),
            _ => None,
        };
        self.neighbours.rebuild(
            &self.water.kernel,
            &water.position,
            &water.mass,
            ctx.water_grid()?,
            boundary,
            self.water.rest_density,
        );
        Ok(())
    }
}

impl Projection for Dfsph {
    fn set_ranks(&mut self, ranks: Option<std::sync::Arc<dyn loam_base::SolveRanks>>) -> bool {
        self.solver.set_ranks(ranks);
        true
    }

    fn neighbourhoods(&mut self, ctx: &StepContext<'_>) -> Result<Option<KernelSums<'_>>, TermError> {
        self.build_lists(ctx)?;
        self.lists_are_current = true;
        Ok(Some(self.neighbours.kernel_sums()))
    }

    fn begin(
        &mut self,
        ctx: &StepContext<'_>,
        previous_dt: Real,
        velocity: &mut [Vec3],
    ) -> Result<SolveOutcome, TermError> {
        let fields = ctx.fluid_fields()?;
        if !std::mem::take(&mut self.lists_are_current) || self.neighbours.len() != ctx.state.water.len() {
            self.build_lists(ctx)?;
        }
        self.solver.prepare(&self.neighbours, &fields.density);
        let mut outcome = SolveOutcome {
            converged: true,
            ..SolveOutcome::default()
        };
        if self.divergence_solve && previous_dt > 0.0 {
            outcome = self.solver.solve_divergence(
                &self.neighbours,
                &fields.density,
                velocity,
                previous_dt,
                self.water.rest_density,
                &self.settings,
            );
        }
        self.checked_divergence(outcome)
    }

    fn memory(&self) -> Vec<Real> {
        self.solver.memory()
    }

    fn particle_memory(&self) -> (usize, Vec<Real>) {
        (2, self.solver.particle_memory())
    }

    fn set_particle_memory(&mut self, memory: &[Real]) -> bool {
        self.solver.set_particle_memory(memory)
    }

    fn retries_unconverged(&self) -> Option<u32> {
        (self.on_iteration_limit == OnIterationLimit::Retry).then_some(self.settings.max_iterations)
    }

    fn restore_memory(&mut self, memory: &[Real]) -> bool {
        self.solver.restore(memory)
    }

    fn pressure(&self, density: &[Real], out: &mut [Real]) {
        self.solver.pressure(density, out);
    }

    fn project(
        &mut self,
        ctx: &StepContext<'_>,
        dt: Real,
        horizon: Real,
        forces: &mut Forces,
    ) -> Result<SolveOutcome, TermError> {
        let fields = ctx.fluid_fields()?;
        let water = &ctx.state.water;
        let g = ctx.gravity;
        let predicted: Vec<Vec3> = (0..water.len())
            .into_par_iter()
            .map(|i| water.velocity[i] + (forces.water[i] / water.mass[i] + g) * dt)
            .collect();
        let mut solved = predicted.clone();
        let outcome = self.solver.solve_density(
            &self.neighbours,
            &fields.density,
            &mut solved,
            horizon.max(dt),
            self.water.rest_density,
            &self.settings,
        );
        forces
            .water
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, f)| *f += (solved[i] - predicted[i]) * (water.mass[i] / dt));
        self.checked_density(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::WaterParams;
    use loam_base::term::FluidFields;
    use loam_base::{NeighborGrid, ParticleSet, State};
    use proptest::prelude::*;

    fn water() -> Water {
        WaterParams::new(0.01, 20.0).validate().unwrap()
    }

    proptest! {
        /// Two particles: the viscous pair force is equal and opposite to the bit, and slows
        /// their relative motion (approaching or receding).
        #[test]
        fn viscous_pair_force_is_antisymmetric_and_dissipative(
            d in proptest::array::uniform3(-0.03..0.03f64),
            v in proptest::array::uniform3(-2.0..2.0f64),
            rho in proptest::array::uniform2(990.0..1100.0f64),
        ) {
            let water = water();
            let term = DfsphParams { viscosity: 1e-2, ..DfsphParams::default() }.validate(&water).unwrap();
            let mut set = ParticleSet::at_rest(vec![Vec3::zeros(), Vec3::from(d)], water.particle_mass(), water.particle_radius);
            set.velocity[1] = Vec3::from(v);
            let state = State { water: set, ..State::default() };
            let mut grid = NeighborGrid::new(water.kernel.support_radius());
            grid.rebuild(&state.water.position);
            let fields = FluidFields { density: rho.to_vec(), pressure: vec![0.0; 2] };
            let ctx = StepContext::new(&state, Vec3::zeros()).with_water_grid(&grid).with_fluid_fields(&fields);
            let mut f = Forces::default();
            f.reset(&state);
            let mut term = term;
            let mut velocities = state.water.velocity.clone();
            term.begin(&ctx, 0.0, &mut velocities).unwrap(); // the lists; no divergence solve with Δt = 0
            term.accumulate(&ctx, &mut f).unwrap();
            prop_assert_eq!(f.water[0], -f.water[1]);
            // The force on particle 1 opposes its velocity relative to particle 0 along the line.
            prop_assert!(f.water[1].dot(&Vec3::from(v)) <= 1e-15);
        }
    }

    #[test]
    fn impossible_parameters_are_rejected_with_their_name() {
        let water = water();
        let bad = |p: DfsphParams| p.validate(&water).unwrap_err().to_string();
        assert!(
            bad(DfsphParams {
                viscosity: -1.0,
                ..DfsphParams::default()
            })
            .contains("viscosity")
        );
        assert!(
            bad(DfsphParams {
                cfl_number: 0.0,
                ..DfsphParams::default()
            })
            .contains("cfl_number")
        );
        assert!(
            bad(DfsphParams {
                density_tolerance: 0.0,
                ..DfsphParams::default()
            })
            .contains("density_tolerance")
        );
        assert!(
            bad(DfsphParams {
                max_iterations: 1,
                ..DfsphParams::default()
            })
            .contains("max_iterations")
        );
        let e = serde_json::from_str::<DfsphParams>(r#"{"viscosty":0.1}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("viscosty"), "{e}");
    }

    /// The step of incompressible water at 3 m/s is the flow's, ~10× the sound bound of WCSPH
    /// with `c = 10 × 3 m/s` at the same radius.
    #[test]
    fn the_step_comes_from_the_flow() {
        let water = water();
        let term = DfsphParams::default().validate(&water).unwrap();
        let mut bounds = Vec::new();
        term.bounds_for(3.0, 9.81, &mut bounds);
        let dt = bounds.iter().map(|b| b.max_dt).fold(Real::INFINITY, Real::min);
        let active = bounds.iter().find(|b| b.max_dt == dt).unwrap().name;
        assert_eq!(active, "sph.flow_cfl");
        let sound = time_step::sound_bound(0.4, 0.01, 30.0, 3.0);
        assert!(dt > 4.0 * sound, "{dt} vs {sound}");
    }
}
