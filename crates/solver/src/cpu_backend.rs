//! The CPU backend: the step's stages on the host, with rayon.

use crate::error::SolverError;
use crate::solver::{Finish, StepBackend, StepCore, finite, non_finite};
use loam_base::term::{CouplingFields, FluidFields, Needs};
use loam_base::{
    Forces, Group, NeighborGrid, ParticleSet, Real, SolveOutcome, State, StepContext, Term, TermError, Vec3,
};
use rayon::prelude::*;
use sph_core::Water;
use std::sync::Arc;
use std::time::Instant;

/// The CPU stages' own data: the neighbour grids and the force accumulators.
pub(crate) struct CpuBackend {
    water_grid: NeighborGrid,
    soil_grid: NeighborGrid,
    /// Soil grid with the SPH support as its cell, for water → soil queries (coupling terms).
    soil_support_grid: NeighborGrid,
    boundary_grid: Option<NeighborGrid>,
    forces: Forces,
    /// Stage 3's forces, kept while a step may be taken again ([`Finish::Rewound`]).
    forces_of_stage_3: Forces,
}

impl CpuBackend {
    /// Sizes the grids from the SPH support and every term's soil range, and builds the static
    /// boundary's grid and Akinci volumes (into `state.boundary.volume`) if a term needs them.
    pub(crate) fn new(water: Option<&Water>, terms: &[Box<dyn Term>], needs: Needs, state: &mut State) -> Self {
        let support = water.map_or(0.0, |w| w.kernel.support_radius());
        // Grains interact up to `soil_range` (contact, liquid bridges); the boundary grid
        // serves both the SPH support and the grain–wall contacts.
        let soil_range = terms.iter().map(|t| t.soil_range(state)).fold(0.0, Real::max);
        let cell = |r: Real| if r > 0.0 { r } else { 1.0 };
        let boundary_grid = if needs.boundary_neighbors && !state.boundary.is_empty() {
            let mut grid = NeighborGrid::new(cell(support.max(soil_range)));
            grid.rebuild(&state.boundary.position);
            if let Some(w) = water {
                state.boundary.volume = sph_core::akinci::boundary_volumes(&w.kernel, &state.boundary.position, &grid);
            }
            Some(grid)
        } else {
            None
        };
        CpuBackend {
            water_grid: NeighborGrid::new(cell(support)),
            soil_grid: NeighborGrid::new(cell(soil_range)),
            soil_support_grid: NeighborGrid::new(cell(support)),
            boundary_grid,
            forces: Forces::default(),
            forces_of_stage_3: Forces::default(),
        }
    }

    /// The forces (N) and torques (N m) of the last step.
    pub(crate) fn forces(&self) -> &Forces {
        &self.forces
    }

    /// Bytes held by the grids and the accumulators.
    pub(crate) fn heap_bytes(&self) -> usize {
        let v = std::mem::size_of::<Vec3>();
        self.water_grid.heap_bytes()
            + self.boundary_grid.as_ref().map_or(0, NeighborGrid::heap_bytes)
            + (self.forces.water.capacity() + self.forces.soil.capacity()) * v
    }

    /// Stages 1–2 for the current state without stepping (e.g. for the initial frame).
    pub(crate) fn refresh_fluid_fields(&mut self, core: &mut StepCore, state: &State) {
        if core.needs.fluid_density || core.needs.coupling {
            self.water_grid.rebuild(&state.water.position);
        }
        if core.needs.coupling {
            self.soil_support_grid.rebuild(&state.soil.position);
            self.update_coupling(core, state);
        }
        if core.needs.fluid_density {
            // The plain summation: the projection's lists are built by the step that uses them.
            self.update_density(core, state);
            self.write_projection_pressure(core);
        }
    }

    /// The coupling pre-pass (paper eq. 9–11, ERRATA 8) on the current grids.
    fn update_coupling(&self, core: &mut StepCore, state: &State) {
        let Some(water) = core.water.as_ref() else { return };
        seepage::update_coupling_fields(
            &water.kernel,
            water.rest_density,
            &core.coupling_params,
            state,
            &self.water_grid,
            &self.soil_support_grid,
            &mut core.saturation_memory,
            &mut core.coupling,
        );
    }

    /// Density summation and EOS on the current water grid (with the intrinsic density `ρ/n`
    /// among grains when the coupling fields are computed and the pore model is intrinsic).
    fn update_density(&self, core: &mut StepCore, state: &State) {
        let Some(water) = core.water.as_ref() else { return };
        let boundary = self.boundary_grid.as_ref().map(|g| (&state.boundary, g));
        let porosity = intrinsic_porosity(core.needs, &core.coupling_params, &core.coupling, state);
        sph_core::density::update_fluid_fields(
            water,
            &state.water,
            &self.water_grid,
            boundary,
            porosity,
            &mut core.fields,
        );
    }

    /// The density of [`CpuBackend::update_density`] from the neighbour lists of a projection
    /// that keeps them (`sph.dfsph`), built here: one pass over the grid for both, the same
    /// arithmetic as the plain summation. False, and nothing done, without such a projection.
    fn update_density_from_lists(&self, core: &mut StepCore, state: &State) -> Result<bool, SolverError> {
        let (Some(water), Some(k)) = (core.water.as_ref(), core.projection) else {
            return Ok(false);
        };
        let mut ctx = StepContext::new(state, core.settings.gravity()).with_water_grid(&self.water_grid);
        if let Some(g) = &self.boundary_grid {
            ctx = ctx.with_boundary_grid(g);
        }
        let term = &mut core.terms[k];
        let id = term.id();
        let Some(projection) = term.projection() else {
            return Ok(false);
        };
        let sums = projection
            .neighbourhoods(&ctx)
            .map_err(|cause| SolverError::Term { id, cause })?;
        let Some((water_sums, wall_sums)) = sums else {
            return Ok(false);
        };
        let porosity = intrinsic_porosity(core.needs, &core.coupling_params, &core.coupling, state);
        sph_core::density::fluid_fields_from_sums(water, water_sums, wall_sums, porosity, &mut core.fields);
        Ok(true)
    }

    /// Stage 0 — locality: every `reorder_interval` steps, the water in Morton order so that
    /// neighbours are close in memory ([Green 2010] §4). Terms with history are told.
    fn reorder(&mut self, core: &mut StepCore, state: &mut State) {
        let interval = core.settings.reorder_interval as u64;
        if !(core.needs.water_neighbors && interval > 0 && state.step.is_multiple_of(interval) && state.water.len() > 1)
        {
            return;
        }
        let t = Instant::now();
        self.water_grid.rebuild(&state.water.position);
        let permutation = self.water_grid.morton_permutation(&state.water.position);
        state.water.permute(&permutation);
        for term in &mut core.terms {
            term.on_reorder(Group::Water, &permutation);
        }
        core.stats.add_stage("reorder", t.elapsed());
    }

    /// Stage 1 — neighbour search (uniform grid, counting sort; [Green 2010]), one grid per
    /// group (paper §4.4).
    fn neighbour_search(&mut self, needs: Needs, state: &State, core: &mut StepCore) {
        if !(needs.water_neighbors || needs.soil_neighbors) {
            return;
        }
        let t = Instant::now();
        if needs.water_neighbors {
            self.water_grid.rebuild(&state.water.position);
        }
        if needs.soil_neighbors {
            self.soil_grid.rebuild(&state.soil.position);
        }
        if needs.coupling {
            self.soil_support_grid.rebuild(&state.soil.position);
        }
        core.stats.add_stage("neighbour_search", t.elapsed());
    }

    /// What the terms may read this step: only the inputs that were prepared.
    fn context<'a>(&'a self, core: Parts<'a>, state: &'a State) -> StepContext<'a> {
        let needs = core.needs;
        let mut ctx = StepContext::new(state, core.gravity);
        if needs.water_neighbors {
            ctx = ctx.with_water_grid(&self.water_grid);
        }
        if needs.soil_neighbors {
            ctx = ctx.with_soil_grid(&self.soil_grid);
        }
        if let Some(g) = &self.boundary_grid {
            ctx = ctx.with_boundary_grid(g);
        }
        if needs.fluid_density {
            ctx = ctx.with_fluid_fields(core.fields);
        }
        if needs.coupling {
            ctx = ctx.with_coupling(core.coupling, &self.soil_support_grid);
        }
        ctx
    }
}

/// The water porosity `n_i` the density summation divides by: only with the coupling, grains
/// and the intrinsic pore model (seepage eq. 10, ERRATA 19); `None` otherwise.
fn intrinsic_porosity<'a>(
    needs: Needs,
    params: &seepage::CouplingParams,
    coupling: &'a CouplingFields,
    state: &State,
) -> Option<&'a [Real]> {
    (needs.coupling && params.pore_pressure == seepage::PorePressure::Intrinsic && !state.soil.is_empty())
        .then_some(coupling.water_porosity_smoothed.as_slice())
}

/// The parts of the [`StepCore`] a step context reads (borrowed apart from the terms, which
/// stage 4a borrows mutably).
#[derive(Clone, Copy)]
struct Parts<'a> {
    needs: Needs,
    gravity: Vec3,
    fields: &'a FluidFields,
    coupling: &'a CouplingFields,
}

macro_rules! parts {
    ($core:expr) => {
        Parts {
            needs: $core.needs,
            gravity: $core.settings.gravity(),
            fields: &$core.fields,
            coupling: &$core.coupling,
        }
    };
}

impl StepBackend for CpuBackend {
    fn forces(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
        let needs = core.needs;
        self.reorder(core, state);
        self.neighbour_search(needs, state, core);

        // Stage 2a — water–soil coupling fields: water porosity n_i (eq. 10), grain porosity n_k
        // (eq. 11), mean water velocity around each grain v̄_k (eq. 9), saturation S_k (ERRATA 8).
        if needs.coupling {
            let t = Instant::now();
            self.update_coupling(core, state);
            core.stats.add_stage("coupling_fields", t.elapsed());
        }

        // Stage 2 — density summation with Akinci boundaries ([Akinci 2012] eq. 5) and Tait
        // pressure ([Becker 2007] eq. 7); with `sph.dfsph`, from its neighbour lists, built here.
        if needs.fluid_density {
            let t = Instant::now();
            if !self.update_density_from_lists(core, state)? {
                self.update_density(core, state);
            }
            core.stats.add_stage("density", t.elapsed());
            let density = &core.fields.density;
            if let Some(i) = density.par_iter().position_first(|d| !d.is_finite()) {
                return Err(non_finite(state, Group::Water, i, "density", density[i], "sph.density"));
            }
        }

        // Stage 2b — pressure projection, start of the step ([Bender 2017] Algorithm 2): the
        // step's neighbour lists and factors, and the velocities made divergence-free.
        self.begin_projection(core, state)?;

        // Stage 3 — forces: every active term adds its force, in scene order.
        let t_forces = Instant::now();
        let mut forces = std::mem::take(&mut self.forces);
        forces.reset(state);
        // On a rank of a run over several processes, the bounds read only its own water.
        let owned_water: Option<Vec<bool>> = core
            .ranks
            .as_ref()
            .map(|link| state.water.position.iter().map(|x| link.owns(x)).collect());
        let mut ctx = self.context(parts!(core), state);
        if let Some(owned) = &owned_water {
            ctx = ctx.with_owned_water(owned);
        }
        for term in &core.terms {
            let t = Instant::now();
            let done = term.accumulate(&ctx, &mut forces);
            core.stats.add_term(term.id(), t.elapsed());
            done.map_err(|cause| SolverError::Term { id: term.id(), cause })?;
        }
        core.stats.add_stage("forces", t_forces.elapsed());
        let checked = check_forces(&core.terms, &forces, &ctx, |t, c, f| t.accumulate(c, f));
        if checked.is_ok() {
            // The bounds of this step (paper eq. 18–19, CFL, viscous), timed with stage 4.
            let t = Instant::now();
            for term in &core.terms {
                let out = if core.soil_substeps_enabled && term.soil_only() {
                    &mut core.soil_bounds
                } else {
                    &mut core.bounds
                };
                term.time_step_bounds(&ctx, &forces, out);
            }
            core.stats.add_stage("time_step", t.elapsed());
        }
        self.forces = forces;
        checked
    }

    /// Without soil sub-steps the history is advanced after the projection, so that an
    /// attempt handed back ([`Finish::Rewound`]) has written nothing.
    fn can_rewind(&self, core: &StepCore) -> bool {
        core.soil_substeps <= 1
    }

    fn finish(&mut self, core: &mut StepCore, state: &mut State, dt: Real) -> Result<Finish, SolverError> {
        if core.soil_substeps > 1 {
            return self.finish_with_soil_substeps(core, state, dt);
        }
        let memory = core.may_rewind.then(|| {
            self.forces_of_stage_3.clone_from(&self.forces);
            core.projection_mut().map(|p| p.memory())
        });

        // Stage 4b — stiff couplings with the chosen step: the seepage drag relaxed exactly
        // (paper eq. 12–13, ERRATA 16), so it imposes no step bound.
        self.implicit_forces(core, state, dt)?;

        // Stage 4c — pressure projection with the chosen step ([Bender 2017] Algorithm 3):
        // v* = v + Δt (F/m + g), the constant-density solve on v*, its change as a force.
        let outcome = self.project(core, state, dt)?;
        if let (Some(memory), Some(o)) = (memory, outcome)
            && !o.converged
        {
            std::mem::swap(&mut self.forces, &mut self.forces_of_stage_3);
            if let (Some(p), Some(m)) = (core.projection_mut(), memory) {
                p.restore_memory(&m);
            }
            return Ok(Finish::Rewound);
        }

        // Stage 4a — terms with history (tangential springs) advance it with the chosen step.
        let t = Instant::now();
        {
            let ctx = self.context(parts!(core), state);
            for term in &mut core.terms {
                term.advance_history(&ctx, dt);
            }
        }
        core.stats.add_stage("contact_history", t.elapsed());

        // Stage 5 — symplectic Euler: v ← v + Δt (F/m + g), x ← x + Δt v. Checked before
        // anything is written, so a failed step leaves the previous state intact.
        let t = Instant::now();
        let g = core.settings.gravity();
        let f = &self.forces;
        check_integration(state, &state.water, &f.water, Group::Water, g, dt)?;
        check_integration(state, &state.soil, &f.soil, Group::Soil, g, dt)?;
        check_rotation(state, &f.soil_torque, dt)?;
        integrate(&mut state.water, &f.water, g, dt);
        integrate(&mut state.soil, &f.soil, g, dt);
        integrate_rotation(&mut state.soil, &f.soil_torque, dt);
        core.stats.add_stage("integrate", t.elapsed());
        Ok(Finish::Taken(outcome))
    }
}

impl CpuBackend {
    /// Stage 2b: the projection's start of step; the corrected velocities are checked before
    /// they are written, and the pressure field becomes the projection's.
    fn begin_projection(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
        let Some(k) = core.projection else { return Ok(()) };
        let t = Instant::now();
        let previous_dt = core.previous_dt();
        let mut velocity = state.water.velocity.clone();
        let id = core.terms[k].id();
        let ranks = core.ranks.as_ref().map(|link| {
            Arc::new(crate::distributed::RankSolve::plan(link, &state.water)) as Arc<dyn loam_base::SolveRanks>
        });
        let outcome = {
            let ctx = self.context(parts!(core), state);
            let projection = core.terms[k].projection().expect("the projection's index");
            if !projection.set_ranks(ranks) {
                return Err(SolverError::Ranks(format!("`{id}` does not run over ranks")));
            }
            projection.begin(&ctx, previous_dt, &mut velocity)
        };
        let outcome = outcome.map_err(|cause| SolverError::Term { id, cause })?;
        if let Some(i) = velocity.par_iter().position_first(|v| !finite(v)) {
            return Err(non_finite(
                state,
                Group::Water,
                i,
                "velocity",
                format!("{:?}", velocity[i].as_slice()),
                id,
            ));
        }
        state.water.velocity = velocity;
        self.write_projection_pressure(core);
        record_solve(&mut core.stats, false, &outcome, id, state);
        core.stats.add_stage("divergence_solve", t.elapsed());
        Ok(())
    }

    /// The pressure field of the step: the projection's (of its last solve).
    fn write_projection_pressure(&self, core: &mut StepCore) {
        let Some(k) = core.projection else { return };
        let mut pressure = std::mem::take(&mut core.fields.pressure);
        pressure.resize(core.fields.density.len(), 0.0);
        if let Some(projection) = core.terms[k].projection() {
            projection.pressure(&core.fields.density, &mut pressure);
        }
        core.fields.pressure = pressure;
    }

    /// Stage 4c: the projection's pressure force with the chosen step, checked; the pressure
    /// field becomes this solve's. Returns the solve's outcome, counted in the statistics
    /// unless it ended unconverged in an attempt that may be handed back.
    pub(super) fn project(
        &mut self,
        core: &mut StepCore,
        state: &State,
        dt: Real,
    ) -> Result<Option<SolveOutcome>, SolverError> {
        let Some(k) = core.projection else { return Ok(None) };
        let t = Instant::now();
        let id = core.terms[k].id();
        let mut forces = std::mem::take(&mut self.forces);
        let outcome = {
            let ctx = self.context(parts!(core), state);
            let projection = core.terms[k].projection().expect("the projection's index");
            projection.project(&ctx, dt, core.horizon.max(dt), &mut forces)
        };
        let bad = forces.water.par_iter().position_first(|f| !finite(f));
        let result = match (outcome, bad) {
            (Err(cause), _) => Err(SolverError::Term { id, cause }),
            (Ok(_), Some(i)) => Err(non_finite(
                state,
                Group::Water,
                i,
                "force",
                format!("{:?}", forces.water[i].as_slice()),
                id,
            )),
            (Ok(outcome), None) => {
                if outcome.converged || !core.may_rewind {
                    record_solve(&mut core.stats, true, &outcome, id, state);
                }
                Ok(Some(outcome))
            }
        };
        self.forces = forces;
        if result.is_ok() {
            self.write_projection_pressure(core);
        }
        core.stats.add_stage("density_solve", t.elapsed());
        result
    }

    /// Stage 4b: every term's implicit part ([`Term::accumulate_implicit`]), then the check.
    fn implicit_forces(&mut self, core: &mut StepCore, state: &State, dt: Real) -> Result<(), SolverError> {
        let t_implicit = Instant::now();
        let mut forces = std::mem::take(&mut self.forces);
        let ctx = self.context(parts!(core), state);
        let mut any = false;
        let mut result = Ok(());
        for term in &core.terms {
            let t = Instant::now();
            let Some(done) = term.accumulate_implicit(&ctx, dt, &mut forces) else {
                continue;
            };
            core.stats.add_term(term.id(), t.elapsed());
            any = true;
            if let Err(cause) = done {
                result = Err(SolverError::Term { id: term.id(), cause });
                break;
            }
        }
        if any && result.is_ok() {
            result = check_forces(&core.terms, &forces, &ctx, |t, c, f| {
                t.accumulate(c, f)?;
                t.accumulate_implicit(c, dt, f).unwrap_or(Ok(()))
            });
        }
        self.forces = forces;
        if any {
            core.stats.add_stage("implicit_forces", t_implicit.elapsed());
        }
        result
    }
}

/// Counts one solve of a projection (`density`: the constant-density solve, else the
/// divergence-free one) in the run statistics; the first that stopped at its iteration limit
/// above its tolerance is the watchdog's warning `density_solve` / `divergence_solve` (the rest
/// are only counted, in `run.json`).
pub(crate) fn record_solve(
    stats: &mut crate::stats::RunStats,
    density: bool,
    outcome: &loam_base::SolveOutcome,
    id: &str,
    state: &State,
) {
    let projection = stats.projection.get_or_insert_with(Default::default);
    let (solve_stats, solve, check, tolerance) = match density {
        true => (
            &mut projection.density,
            "constant-density",
            "density_solve",
            "density_tolerance",
        ),
        false => (
            &mut projection.divergence,
            "divergence-free",
            "divergence_solve",
            "divergence_tolerance",
        ),
    };
    if solve_stats.record(outcome) {
        stats.warn(
            check,
            state.step,
            state.time,
            format!(
                "the {solve} solve of `{id}` stopped at its iteration limit ({} iterations) with its error at \
                 {:.2e}, above `{tolerance}`: lower `max_dt`, or raise the term's `max_iterations` (the solves \
                 at the limit are counted in run.json `projection`)",
                outcome.iterations, outcome.error
            ),
        );
    }
}

/// Finds a non-finite force and names the term that produced it (recomputing each term
/// alone with `eval`, only on this failure path).
fn check_forces(
    terms: &[Box<dyn Term>],
    all: &Forces,
    ctx: &StepContext<'_>,
    eval: impl Fn(&dyn Term, &StepContext<'_>, &mut Forces) -> Result<(), TermError>,
) -> Result<(), SolverError> {
    let bad = |f: &[Vec3]| f.par_iter().position_first(|v| !v.iter().all(|c| c.is_finite()));
    // Each accumulator with its group and name; a term that wrote a non-finite entry is named.
    type Pick = fn(&Forces) -> &[Vec3];
    let accumulators: [(Group, &'static str, Pick); 3] = [
        (Group::Water, "force", |f| &f.water),
        (Group::Soil, "force", |f| &f.soil),
        (Group::Soil, "torque", |f| &f.soil_torque),
    ];
    for (group, quantity, pick) in accumulators {
        let values = pick(all);
        let Some(i) = bad(values) else { continue };
        let mut culprit = "sum of the terms";
        let mut scratch = Forces::default();
        for term in terms {
            scratch.reset(ctx.state);
            if eval(term.as_ref(), ctx, &mut scratch).is_ok() && !pick(&scratch)[i].iter().all(|c| c.is_finite()) {
                culprit = term.id();
                break;
            }
        }
        return Err(non_finite(
            ctx.state,
            group,
            i,
            quantity,
            format!("{:?}", values[i].as_slice()),
            culprit,
        ));
    }
    Ok(())
}

#[inline]
fn new_velocity(p: &ParticleSet, f: &[Vec3], i: usize, g: Vec3, dt: Real) -> Vec3 {
    p.velocity[i] + (f[i] / p.mass[i] + g) * dt
}

fn check_integration(
    state: &State,
    p: &ParticleSet,
    f: &[Vec3],
    group: Group,
    g: Vec3,
    dt: Real,
) -> Result<(), SolverError> {
    let bad = (0..p.len()).into_par_iter().find_first(|&i| {
        let v = new_velocity(p, f, i, g, dt);
        !(finite(&v) && finite(&(p.position[i] + v * dt)))
    });
    match bad {
        None => Ok(()),
        Some(i) => {
            let v = new_velocity(p, f, i, g, dt);
            let (quantity, value) = if finite(&v) {
                ("position", p.position[i] + v * dt)
            } else {
                ("velocity", v)
            };
            Err(non_finite(
                state,
                group,
                i,
                quantity,
                format!("{:?}", value.as_slice()),
                "integrate",
            ))
        }
    }
}

/// Moment of inertia of a solid sphere, `2/5 m r²` (kg m²).
#[inline]
fn sphere_inertia(mass: Real, radius: Real) -> Real {
    0.4 * mass * radius * radius
}

/// The change of spin in a step, `Δt τ / I` (rad/s).
#[inline]
fn spin_increment(torque: &Vec3, mass: Real, radius: Real, dt: Real) -> Vec3 {
    torque * (dt / sphere_inertia(mass, radius))
}

fn check_rotation(state: &State, torque: &[Vec3], dt: Real) -> Result<(), SolverError> {
    let p = &state.soil;
    let new_omega = |i: usize| p.angular_velocity[i] + spin_increment(&torque[i], p.mass[i], p.radius[i], dt);
    match (0..torque.len().min(p.len()))
        .into_par_iter()
        .find_first(|&i| !finite(&new_omega(i)))
    {
        None => Ok(()),
        Some(i) => Err(non_finite(
            state,
            Group::Soil,
            i,
            "angular velocity",
            format!("{:?}", new_omega(i).as_slice()),
            "integrate",
        )),
    }
}

/// Grain rotation: `ω ← ω + Δt τ / I`, `I = 2/5 m r²` (solid spheres). Orientation is not
/// tracked: spheres need none.
pub(crate) fn integrate_rotation(p: &mut ParticleSet, torque: &[Vec3], dt: Real) {
    if torque.len() != p.len() {
        return;
    }
    let (masses, radii) = (&p.mass, &p.radius);
    p.angular_velocity.par_iter_mut().enumerate().for_each(|(i, w)| {
        *w += spin_increment(&torque[i], masses[i], radii[i], dt);
    });
}

/// Symplectic Euler for one group: `v ← v + Δt (F/m + g)`, then `x ← x + Δt v`.
pub fn integrate(p: &mut ParticleSet, f: &[Vec3], g: Vec3, dt: Real) {
    let masses = &p.mass;
    p.velocity
        .par_iter_mut()
        .zip(p.position.par_iter_mut())
        .enumerate()
        .for_each(|(i, (v, x))| {
            *v += (f[i] / masses[i] + g) * dt;
            *x += *v * dt;
        });
}

// After `parts!`, which the sub-steps use.
#[path = "cpu_substeps.rs"]
mod substeps;
