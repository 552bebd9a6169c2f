//! The solver and its step.

use crate::config::{BoundViolation, BuiltTerm, SolverConfig, SolverSettings};
use crate::error::SolverError;
use crate::stats::RunStats;
use loam_base::term::{CouplingFields, FluidFields};
use loam_base::{
    Forces, Group, NeighborGrid, ParticleSet, Real, State, StepContext, Term, TimeStepBound, Vec3, term::Needs,
};
use rayon::prelude::*;
use sph_core::Water;
use std::time::Instant;

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The step taken, s.
    pub dt: Real,
    /// The bound that limited it (`"max_dt"`, `"fixed_dt"`, `"end_of_interval"` or a term bound).
    pub active_bound: &'static str,
    /// The smallest stability bound of this step, s.
    pub stability_limit: Real,
}

/// Composes the active terms and advances a [`State`].
pub struct Solver {
    pub(crate) settings: SolverSettings,
    pub(crate) water: Option<Water>,
    pub(crate) terms: Vec<Box<dyn Term>>,
    pruned: Vec<(&'static str, String)>,
    needs: Needs,
    water_grid: NeighborGrid,
    soil_grid: NeighborGrid,
    /// Soil grid with the SPH support as its cell, for water → soil queries (coupling terms).
    soil_support_grid: NeighborGrid,
    boundary_grid: Option<NeighborGrid>,
    pub(crate) fields: FluidFields,
    pub(crate) coupling_params: seepage::CouplingParams,
    pub(crate) coupling: CouplingFields,
    /// The largest saturation each grain has had (wetness memory), by soil index.
    pub(crate) saturation_memory: Vec<Real>,
    forces: Forces,
    pub(crate) bounds: Vec<TimeStepBound>,
    pub(crate) stats: RunStats,
    /// The GPU backend, when [`Solver::use_gpu`] moved the water step there.
    #[cfg(feature = "gpu")]
    pub(crate) gpu: Option<Box<crate::gpu_backend::GpuBackend>>,
}

impl std::fmt::Debug for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solver")
            .field("terms", &self.term_ids())
            .field("needs", &self.needs)
            .finish_non_exhaustive()
    }
}

impl Solver {
    /// Validates the configuration and the initial state, builds the terms, and prepares the
    /// static boundary (its grid and Akinci volumes, written into `state.boundary.volume`) if a
    /// term needs it.
    pub fn new(config: &SolverConfig, state: &mut State) -> Result<Self, SolverError> {
        config.settings.validate()?;
        let water = config.water.as_ref().map(|w| w.validate()).transpose()?;
        let soil = config.soil.as_ref().map(|s| s.validate()).transpose()?;
        let coupling_params = config.coupling.validate()?;
        let mut terms = Vec::with_capacity(config.terms.len());
        let mut pruned = Vec::new();
        let mut needs = Needs::NONE;
        for (k, t) in config.terms.iter().enumerate() {
            if config.terms[..k].iter().any(|u| u.id() == t.id()) {
                return Err(SolverError::State(format!("term `{}` is listed twice", t.id())));
            }
            match t.build(water.as_ref(), soil.as_ref())? {
                BuiltTerm::Active(mut term) => {
                    term.bind_soil_bodies(&config.soil_bodies)
                        .map_err(|e| SolverError::State(format!("term `{}`: {e}", t.id())))?;
                    needs = needs.union(term.needs());
                    terms.push(term);
                }
                BuiltTerm::Pruned(why) => {
                    tracing::info!(term = t.id(), reason = %why, "term left out");
                    pruned.push((t.id(), why));
                }
            }
        }
        let needs = needs.closure();
        validate_state(state)?;
        let support = water.map_or(0.0, |w| w.kernel.support_radius());
        // Grains interact up to `soil_range` (contact, liquid bridges); the boundary grid
        // serves both the SPH support and the grain–wall contacts.
        let soil_range = terms.iter().map(|t| t.soil_range(state)).fold(0.0, Real::max);
        let cell = |r: Real| if r > 0.0 { r } else { 1.0 };
        let boundary_grid = if needs.boundary_neighbors && !state.boundary.is_empty() {
            let mut grid = NeighborGrid::new(cell(support.max(soil_range)));
            grid.rebuild(&state.boundary.position);
            if let Some(w) = &water {
                state.boundary.volume = sph_core::akinci::boundary_volumes(&w.kernel, &state.boundary.position, &grid);
            }
            Some(grid)
        } else {
            None
        };
        Ok(Solver {
            settings: config.settings.clone(),
            water,
            terms,
            pruned,
            needs,
            water_grid: NeighborGrid::new(cell(support)),
            soil_grid: NeighborGrid::new(cell(soil_range)),
            soil_support_grid: NeighborGrid::new(cell(support)),
            boundary_grid,
            fields: FluidFields::default(),
            coupling_params,
            coupling: CouplingFields::default(),
            saturation_memory: Vec::new(),
            forces: Forces::default(),
            bounds: Vec::new(),
            stats: RunStats::default(),
            #[cfg(feature = "gpu")]
            gpu: None,
        })
    }

    /// Adds a custom term after the configured ones.
    pub fn push_term(&mut self, term: Box<dyn Term>) {
        self.needs = self.needs.union(term.needs()).closure();
        self.terms.push(term);
    }

    /// Terms of the configuration that were left out because they would do nothing in this
    /// scene, with the reason (e.g. adhesion with every β = 0, buoyancy without water).
    pub fn pruned_terms(&self) -> &[(&'static str, String)] {
        &self.pruned
    }

    /// The saturation each grain remembers (wetness memory), by soil index; empty until the
    /// coupling fields were first computed or without coupling terms.
    pub fn saturation_memory(&self) -> &[Real] {
        &self.saturation_memory
    }

    /// Restores the remembered saturation (from a checkpoint), before the next coupling update.
    pub fn set_saturation_memory(&mut self, memory: Vec<Real>) {
        self.saturation_memory = memory;
    }

    /// The forces (N) and torques (N m) of the last step, all terms.
    pub fn forces(&self) -> &Forces {
        &self.forces
    }

    /// The water–soil coupling fields of the last step (empty if no term needs them).
    pub fn coupling_fields(&self) -> &CouplingFields {
        &self.coupling
    }

    /// Ids of the active terms, in application order.
    pub fn term_ids(&self) -> Vec<&'static str> {
        self.terms.iter().map(|t| t.id()).collect()
    }

    /// What the active terms need prepared.
    pub fn needs(&self) -> Needs {
        self.needs
    }

    /// Statistics so far.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    /// Density and pressure of the water at the start of the last step (empty if no term needs them).
    pub fn fluid_fields(&self) -> &FluidFields {
        &self.fields
    }

    /// The water material, if any.
    pub fn water(&self) -> Option<&Water> {
        self.water.as_ref()
    }

    /// The settings.
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// Bytes held by the solver's per-particle buffers (for memory reports).
    pub fn heap_bytes(&self) -> usize {
        let v = std::mem::size_of::<Vec3>();
        self.water_grid.heap_bytes()
            + self.boundary_grid.as_ref().map_or(0, NeighborGrid::heap_bytes)
            + (self.fields.density.capacity() + self.fields.pressure.capacity()) * 8
            + (self.forces.water.capacity() + self.forces.soil.capacity()) * v
    }

    /// Recomputes the neighbour grid and the water density and pressure for the current state
    /// (when a term needs them), e.g. to write the initial frame. Stepping does this itself.
    pub fn refresh_fluid_fields(&mut self, state: &State) {
        if self.needs.fluid_density || self.needs.coupling {
            self.water_grid.rebuild(&state.water.position);
        }
        if self.needs.coupling {
            self.soil_support_grid.rebuild(&state.soil.position);
            self.update_coupling(state);
        }
        if self.needs.fluid_density {
            self.update_density(state);
        }
    }

    /// The coupling pre-pass (paper eq. 9–11, ERRATA 8) on the current grids.
    fn update_coupling(&mut self, state: &State) {
        let water = self.water.as_ref().expect("coupling terms are only built with water");
        seepage::update_coupling_fields(
            &water.kernel,
            water.rest_density,
            &self.coupling_params,
            state,
            &self.water_grid,
            &self.soil_support_grid,
            &mut self.saturation_memory,
            &mut self.coupling,
        );
    }

    /// Density summation and EOS on the current water grid (with the intrinsic density `ρ/n`
    /// among grains when the coupling fields are computed and the pore model is intrinsic).
    fn update_density(&mut self, state: &State) {
        let water = self.water.as_ref().expect("density is only needed by water terms");
        let boundary = self.boundary_grid.as_ref().map(|g| (&state.boundary, g));
        let porosity = (self.needs.coupling
            && self.coupling_params.pore_pressure == seepage::PorePressure::Intrinsic
            && !state.soil.is_empty())
        .then_some(self.coupling.water_porosity_smoothed.as_slice());
        sph_core::density::update_fluid_fields(
            water,
            &state.water,
            &self.water_grid,
            boundary,
            porosity,
            &mut self.fields,
        );
    }

    /// Advances until `state.time` reaches `t_end` (the last step is shortened to land on it).
    pub fn advance_to(&mut self, state: &mut State, t_end: Real) -> Result<(), SolverError> {
        #[cfg(feature = "gpu")]
        if self.gpu.is_some() {
            return self.gpu_advance(state, Some(t_end)).map(|_| ());
        }
        while t_end - state.time > 1e-12 * t_end.abs().max(1.0) {
            self.step_limited(state, Some(t_end - state.time))?;
        }
        Ok(())
    }

    /// Takes one step.
    pub fn step(&mut self, state: &mut State) -> Result<StepReport, SolverError> {
        #[cfg(feature = "gpu")]
        if self.gpu.is_some() {
            return self.gpu_advance(state, None);
        }
        self.step_limited(state, None)
    }

    fn step_limited(&mut self, state: &mut State, remaining: Option<Real>) -> Result<StepReport, SolverError> {
        let needs = self.needs;

        // Stage 0 — locality: every few steps, reorder the water along a Morton curve so that
        // neighbours are close in memory (Green 2010 §4). Terms with history are told.
        let interval = self.settings.reorder_interval as u64;
        if needs.water_neighbors && interval > 0 && state.step.is_multiple_of(interval) && state.water.len() > 1 {
            let t = Instant::now();
            self.water_grid.rebuild(&state.water.position);
            let permutation = self.water_grid.morton_permutation(&state.water.position);
            state.water.permute(&permutation);
            for term in &mut self.terms {
                term.on_reorder(Group::Water, &permutation);
            }
            self.stats.add_stage("reorder", t.elapsed());
        }

        // Stage 1 — neighbour search (uniform grid, counting sort; Green 2010), one grid per
        // group (paper §4.4).
        if needs.water_neighbors || needs.soil_neighbors {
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
            self.stats.add_stage("neighbour_search", t.elapsed());
        }

        // Stage 2a — water–soil coupling fields: water porosity n_i (eq. 10), grain porosity n_k
        // (eq. 11), mean water velocity around each grain v̄_k (eq. 9), saturation S_k (ERRATA 8).
        if needs.coupling {
            let t = Instant::now();
            self.update_coupling(state);
            self.stats.add_stage("coupling_fields", t.elapsed());
        }

        // Stage 2 — density summation with Akinci boundaries (Akinci 2012 eq. 5) and Tait
        // pressure (Becker & Teschner 2007 eq. 7).
        if needs.fluid_density {
            let t = Instant::now();
            self.update_density(state);
            self.stats.add_stage("density", t.elapsed());
            if let Some(i) = self.fields.density.par_iter().position_first(|d| !d.is_finite()) {
                return Err(non_finite(
                    state,
                    Group::Water,
                    i,
                    "density",
                    self.fields.density[i],
                    "sph.density",
                ));
            }
        }

        // Stage 3 — forces: every active term adds its force, in scene order.
        let t_forces = Instant::now();
        let ctx = make_context(
            state,
            self.needs,
            self.settings.gravity(),
            Grids {
                water: &self.water_grid,
                soil: &self.soil_grid,
                soil_support: &self.soil_support_grid,
                boundary: self.boundary_grid.as_ref(),
            },
            &self.fields,
            &self.coupling,
        );
        self.forces.reset(state);
        for term in &self.terms {
            let t = Instant::now();
            term.accumulate(&ctx, &mut self.forces)
                .map_err(|source| SolverError::Term { id: term.id(), source })?;
            self.stats.add_term(term.id(), t.elapsed());
        }
        self.stats.add_stage("forces", t_forces.elapsed());
        check_forces(&self.terms, &self.forces, &ctx, |t, c, f| t.accumulate(c, f))?;

        // Stage 4 — time step: the minimum of every active bound (paper eq. 18–19, CFL,
        // viscous), the configured maximum, and the end of the requested interval.
        let t = Instant::now();
        self.bounds.clear();
        for term in &self.terms {
            term.time_step_bounds(&ctx, &self.forces, &mut self.bounds);
        }
        let (dt, active, stability_limit) =
            choose_step(&self.settings, &self.bounds, &mut self.stats, state, remaining)?;
        self.stats.add_stage("time_step", t.elapsed());

        // Terms with history (tangential springs) advance it with the chosen step.
        let t = Instant::now();
        for term in &mut self.terms {
            term.prepare_integration(&ctx, dt);
        }
        self.stats.add_stage("contact_history", t.elapsed());

        // Stage 4b — stiff couplings with the chosen step: the seepage drag relaxed exactly
        // (paper eq. 12–13, ERRATA 16), so it imposes no step bound.
        if self.terms.iter().any(|t| t.has_implicit_part()) {
            let t_implicit = Instant::now();
            for term in self.terms.iter().filter(|t| t.has_implicit_part()) {
                let t = Instant::now();
                term.accumulate_implicit(&ctx, dt, &mut self.forces)
                    .map_err(|source| SolverError::Term { id: term.id(), source })?;
                self.stats.add_term(term.id(), t.elapsed());
            }
            self.stats.add_stage("implicit_forces", t_implicit.elapsed());
            check_forces(&self.terms, &self.forces, &ctx, |t, c, f| {
                t.accumulate(c, f)?;
                t.accumulate_implicit(c, dt, f)
            })?;
        }

        // Stage 5 — symplectic Euler: v ← v + Δt (F/m + g), x ← x + Δt v. Checked before
        // anything is written, so a failed step leaves the previous state intact.
        let t = Instant::now();
        let g = self.settings.gravity();
        check_integration(state, &state.water, &self.forces.water, Group::Water, g, dt)?;
        check_integration(state, &state.soil, &self.forces.soil, Group::Soil, g, dt)?;
        check_rotation(state, &self.forces.soil_torque, dt)?;
        integrate(&mut state.water, &self.forces.water, g, dt);
        integrate(&mut state.soil, &self.forces.soil, g, dt);
        integrate_rotation(&mut state.soil, &self.forces.soil_torque, dt);
        state.time += dt;
        state.step += 1;
        self.stats.add_stage("integrate", t.elapsed());
        self.stats.record_dt(dt, active);
        Ok(StepReport {
            dt,
            active_bound: active,
            stability_limit,
        })
    }
}

/// Stage 4's choice: the minimum of the bounds in `bounds`, the configured maximum (or
/// the fixed step, checked against them) and the end of the requested interval. Returns the
/// step, the bound that set it and the smallest stability bound.
pub(crate) fn choose_step(
    settings: &SolverSettings,
    bounds: &[TimeStepBound],
    stats: &mut RunStats,
    state: &State,
    remaining: Option<Real>,
) -> Result<(Real, &'static str, Real), SolverError> {
    let (mut stability_limit, mut limiting) = (Real::INFINITY, "max_dt");
    for b in bounds {
        if b.max_dt < stability_limit {
            (stability_limit, limiting) = (b.max_dt, b.name);
        }
    }
    let (mut dt, mut active) = match settings.fixed_dt {
        Some(fixed) => {
            if fixed > stability_limit * (1.0 + 1e-9) {
                match settings.bound_violation {
                    BoundViolation::Error => {
                        return Err(SolverError::StepAboveBound {
                            step: state.step,
                            time: state.time,
                            dt: fixed,
                            bound: limiting,
                            max_dt: stability_limit,
                        });
                    }
                    BoundViolation::Record => stats.bound_violations += 1,
                }
            }
            (fixed, "fixed_dt")
        }
        None if stability_limit < settings.max_dt => (stability_limit, limiting),
        None => (settings.max_dt, "max_dt"),
    };
    if let Some(rem) = remaining
        && rem < dt
    {
        (dt, active) = (rem, "end_of_interval");
    }
    if settings.fixed_dt.is_none() && dt < settings.min_dt && active != "end_of_interval" {
        return Err(SolverError::TimeStepCollapsed {
            step: state.step,
            time: state.time,
            dt,
            bound: active,
        });
    }
    Ok((dt, active, stability_limit))
}

/// The neighbour grids of one step.
struct Grids<'a> {
    water: &'a NeighborGrid,
    soil: &'a NeighborGrid,
    soil_support: &'a NeighborGrid,
    boundary: Option<&'a NeighborGrid>,
}

/// What the terms may read this step: only the inputs that were prepared.
fn make_context<'a>(
    state: &'a State,
    needs: Needs,
    gravity: Vec3,
    grids: Grids<'a>,
    fields: &'a FluidFields,
    coupling: &'a CouplingFields,
) -> StepContext<'a> {
    let mut ctx = StepContext::new(state, gravity);
    if needs.water_neighbors {
        ctx = ctx.with_water_grid(grids.water);
    }
    if needs.soil_neighbors {
        ctx = ctx.with_soil_grid(grids.soil);
    }
    if let Some(g) = grids.boundary {
        ctx = ctx.with_boundary_grid(g);
    }
    if needs.fluid_density {
        ctx = ctx.with_fluid_fields(fields);
    }
    if needs.coupling {
        ctx = ctx.with_coupling(coupling, grids.soil_support);
    }
    ctx
}

/// Finds a non-finite force and names the term that produced it (recomputing each term
/// alone with `eval`, only on this failure path).
fn check_forces(
    terms: &[Box<dyn Term>],
    all: &Forces,
    ctx: &StepContext<'_>,
    eval: impl Fn(&dyn Term, &StepContext<'_>, &mut Forces) -> Result<(), loam_base::TermError>,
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

fn non_finite(
    state: &State,
    group: Group,
    index: usize,
    quantity: &'static str,
    value: impl std::fmt::Display,
    term: &'static str,
) -> SolverError {
    let set = if group == Group::Water {
        &state.water
    } else {
        &state.soil
    };
    SolverError::NonFinite {
        step: state.step,
        time: state.time,
        group,
        particle_id: set.id.get(index).copied().unwrap_or(index as u32),
        quantity,
        value: value.to_string(),
        term,
    }
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|c| c.is_finite())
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
pub fn integrate_rotation(p: &mut ParticleSet, torque: &[Vec3], dt: Real) {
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

fn validate_state(state: &State) -> Result<(), SolverError> {
    for (name, set) in [("water", &state.water), ("soil", &state.soil)] {
        if !set.is_consistent() {
            return Err(SolverError::State(format!("the {name} arrays have different lengths")));
        }
        for i in 0..set.len() {
            let id = set.id[i];
            if !finite(&set.position[i]) || !finite(&set.velocity[i]) {
                return Err(SolverError::State(format!(
                    "{name} particle {id} has a non-finite position or velocity"
                )));
            }
            if !(set.mass[i].is_finite() && set.mass[i] > 0.0) {
                return Err(SolverError::State(format!(
                    "{name} particle {id} has mass {} (must be > 0)",
                    set.mass[i]
                )));
            }
        }
    }
    if let Some(b) = state.boundary.position.iter().position(|x| !finite(x)) {
        return Err(SolverError::State(format!(
            "boundary particle {b} has a non-finite position"
        )));
    }
    Ok(())
}
