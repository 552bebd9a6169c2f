//! The solver and its step: one step core for every backend.
//!
//! [`Solver`] holds the [`StepCore`] — settings, the validated terms, what they need, the water
//! fields, the coupling fields and the saturation memory, the bounds and the run statistics —
//! and runs the one interval loop ([`advance_with`]) over a [`StepBackend`]: the CPU stages
//! ([`crate::cpu_backend`]) or, with the `gpu` feature, the device's (`crate::gpu_backend`).
//! A backend computes the stages; the core chooses the step from the bounds the backend
//! reports (paper eq. 18–19, ERRATA 21), advances time and records it.
//!
//! The stages of one step (each backend names its parts the same way, `docs/ARCHITECTURE.md`):
//! 0. locality (Morton reorder of the water every `reorder_interval` steps, [Green 2010]);
//! 1. neighbour search; 2a. coupling fields (eq. 9–11, ERRATA 8, 15); 2. density and Tait
//!    pressure ([Akinci 2012] eq. 5, [Becker 2007]); 2b. with a pressure projection (`sph.dfsph`),
//!    the divergence-free solve ([Bender 2017] Algorithm 2); 3. explicit forces of every term, and
//!    the bounds; 4. the step; 4a. spring history; 4b. implicit forces (the relaxed drag,
//!    ERRATA 16); 4c. with a projection, the constant-density solve ([Bender 2017] Algorithm 3)
//!    as the pressure force; 5. symplectic Euler. A step whose constant-density solve ends at
//!    its iteration limit may be taken again from stage 4b with half the step
//!    ([`finish_with_retries`]); the CPU backend therefore advances the history (4a) after 4c.

use crate::config::{BoundViolation, BuiltTerm, SolverConfig, SolverSettings, TermConfig};
use crate::cpu_backend::CpuBackend;
use crate::distributed::OTHER_RANK_BOUND;
use crate::error::SolverError;
use crate::stats::RunStats;
use loam_base::term::{CouplingFields, FluidFields};
use loam_base::{Forces, Group, Real, SolveOutcome, State, Term, TimeStepBound, Vec3, term::Needs};
use sph_core::Water;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// The step a scene is expected to take while it flows ([`Solver::expected_step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedStep {
    /// The water's step (the step), s.
    pub dt: Real,
    /// The bound that sets it.
    pub bound: &'static str,
    /// The grains' sub-steps in it (1: they step with the water).
    pub soil_substeps: u32,
    /// The soil bound that sets the sub-steps, when there are more than one.
    pub soil_bound: Option<&'static str>,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The step taken, s.
    pub dt: Real,
    /// The bound that limited it (`"max_dt"`, `"fixed_dt"`, `"end_of_interval"` or a term bound).
    pub active_bound: &'static str,
    /// The smallest stability bound of this step, s.
    pub stability_limit: Real,
    /// The sub-steps the grains took in this step (1: they stepped with the water).
    pub soil_substeps: u32,
}

/// What every backend shares: the settings, the validated terms and what they need, the
/// fields the step computes, the saturation memory, the bounds and the statistics.
pub(crate) struct StepCore {
    pub(crate) settings: SolverSettings,
    pub(crate) water: Option<Water>,
    /// Whether the scene has a soil material (grains are stepped even without a soil term).
    #[cfg_attr(not(feature = "gpu"), allow(dead_code))]
    pub(crate) soil_material: bool,
    pub(crate) terms: Vec<Box<dyn Term>>,
    pub(crate) pruned: Vec<(&'static str, String)>,
    pub(crate) needs: Needs,
    pub(crate) coupling_params: seepage::CouplingParams,
    pub(crate) fields: FluidFields,
    pub(crate) coupling: CouplingFields,
    /// The largest saturation each grain has had (wetness memory), by soil index.
    pub(crate) saturation_memory: Vec<Real>,
    /// The bounds of the current step, pushed by the backend's stage 3 (the water's and the
    /// couplings', and the soil's too when the grains step with the water).
    pub(crate) bounds: Vec<TimeStepBound>,
    /// The soil's own bounds of the current step (of the [`Term::soil_only`] terms), pushed by
    /// the backend's stage 3 when the grains may take sub-steps (`soil_substeps_enabled`).
    pub(crate) soil_bounds: Vec<TimeStepBound>,
    /// Whether the grains may take sub-steps in this scene: more than one allowed, adaptive
    /// steps, a water material (the water may come later, from an emitter) and grains, soil-only
    /// terms beside the others, the CPU backend.
    pub(crate) soil_substeps_enabled: bool,
    /// The grains' sub-steps in the current step (set by the core at stage 4).
    pub(crate) soil_substeps: u32,
    pub(crate) stats: RunStats,
    /// The index in `terms` of the pressure projection (`sph.dfsph`), if the scene has one.
    pub(crate) projection: Option<usize>,
    /// The horizon of the last step taken, s (see `horizon`).
    pub(crate) last_dt: Option<Real>,
    /// The projection's horizon in the current step, s: the step, or at least half the step
    /// the bounds allowed when it was shortened to land on an interval's end.
    pub(crate) horizon: Real,
    /// The projection's iteration limit when it asks for unconverged steps to be taken again
    /// ([`loam_base::Projection::retries_unconverged`]).
    pub(crate) retry_unconverged: Option<u32>,
    /// Whether the backend may hand the current attempt back unwritten ([`Finish::Rewound`])
    /// when its constant-density solve ends unconverged (set by the core before `finish`).
    pub(crate) may_rewind: bool,
    /// The bound `sph.density_solve` on the next step, s: the step whose solve converged after
    /// a retry, growing back by [`SOLVE_LIMIT_GROWTH`] a step; `None` when it does not bind.
    pub(crate) solve_limit: Option<Real>,
    /// Polled before every step of an interval: once set, the interval ends early with
    /// [`SolverError::Interrupted`] between two steps (a signal handler sets it).
    pub(crate) interrupt: Option<Arc<AtomicBool>>,
    /// The physical checks after each step.
    pub(crate) watchdog: crate::watchdog::Watchdog,
    /// This solver's rank in a run over several processes ([`Solver::join_ranks`]).
    pub(crate) ranks: Option<crate::distributed::RankLink>,
}

/// The first number of [`Solver::step_memory`] in the layout with the bound `sph.density_solve`
/// (the layout before it began with the horizon, a step > 0 or −1).
pub const STEP_MEMORY_TAG: Real = -2.0;

/// The first number of a contact history written by the GPU backend ([`Solver::term_history`]
/// there; a CPU history starts with a term's length, ≥ 0).
pub const GPU_HISTORY_TAG: Real = -3.0;

/// The name of the bound that holds the steps after a constant-density solve ended at its
/// iteration limit.
pub const SOLVE_BOUND: &str = "sph.density_solve";
/// How often a step whose constant-density solve ends at its limit is halved at most.
pub const MAX_SOLVE_RETRIES: u32 = 4;
/// How much the bound `sph.density_solve` grows after a step that converged in at most half
/// the iteration limit.
pub const SOLVE_LIMIT_GROWTH: Real = 1.2;

/// How a backend's stages 4a–5 ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Finish {
    /// The step was taken; the constant-density solve's outcome, with a projection.
    Taken(Option<SolveOutcome>),
    /// The constant-density solve ended unconverged and nothing was written (only with
    /// `core.may_rewind`): the forces are those of stage 3 again, the projection's memory
    /// that of the step's start.
    Rewound,
}

impl StepCore {
    /// The scene's pressure projection, if it has one.
    pub(crate) fn projection_mut(&mut self) -> Option<&mut dyn loam_base::Projection> {
        let k = self.projection?;
        self.terms[k].projection()
    }

    /// The step the projection's divergence-free solve looks over at the start of a step: the
    /// last step's horizon, or before the first the largest (the fixed) step, s.
    pub(crate) fn previous_dt(&self) -> Real {
        self.last_dt
            .unwrap_or(self.settings.fixed_dt.unwrap_or(self.settings.max_dt))
    }
}

/// The stages a backend implements; the interval loop, the step choice and the clock are the
/// core's ([`advance_with`]).
pub(crate) trait StepBackend {
    /// Before the first step of an `advance` call (the GPU uploads the state here).
    fn begin(&mut self, _core: &mut StepCore, _state: &State) -> Result<(), SolverError> {
        Ok(())
    }

    /// Stages 0–3: prepares the inputs, computes and checks every explicit force, and pushes
    /// this step's bounds into `core.bounds` (cleared by the core).
    fn forces(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError>;

    /// Stages 4a–5 with the chosen step `dt` (s): spring history, implicit forces, integration.
    /// Checks everything before it writes, so a failed step leaves the state as it was. Does
    /// not advance the clock (the core does).
    fn finish(&mut self, core: &mut StepCore, state: &mut State, dt: Real) -> Result<Finish, SolverError>;

    /// Whether this step may be handed back as [`Finish::Rewound`] (default: never).
    fn can_rewind(&self, _core: &StepCore) -> bool {
        false
    }

    /// Whether `state` is current after each step (the CPU's); the GPU's is downloaded at
    /// `end` only, so the watchdog checks it then.
    fn state_is_on_host(&self) -> bool {
        true
    }

    /// After the last step of an `advance` call, also after a failed one (the GPU downloads
    /// the last good state here).
    fn end(&mut self, _core: &mut StepCore, _state: &mut State) -> Result<(), SolverError> {
        Ok(())
    }
}

/// True while `time` (s) is short of `t_end` by more than round-off.
pub(crate) fn before(time: Real, t_end: Real) -> bool {
    t_end - time > 1e-12 * t_end.abs().max(1.0)
}

/// The interval loop of every backend: steps until `state.time` reaches `t_end` (the last step
/// shortened to land on it), or once with `t_end = None` or `once`.
fn advance_with<B: StepBackend + ?Sized>(
    core: &mut StepCore,
    backend: &mut B,
    state: &mut State,
    t_end: Option<Real>,
    once: bool,
) -> Result<StepReport, SolverError> {
    backend.begin(core, state)?;
    let mut report = StepReport {
        dt: 0.0,
        active_bound: "max_dt",
        stability_limit: Real::INFINITY,
        soil_substeps: 1,
    };
    let result = loop {
        let remaining = match t_end {
            Some(end) if !before(state.time, end) => break Ok(report),
            Some(end) => Some(end - state.time),
            None => None,
        };
        if remaining.is_some() && core.interrupt.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
            break Err(SolverError::Interrupted {
                step: state.step,
                time: state.time,
            });
        }
        match one_step(core, backend, state, remaining) {
            Ok(r) => report = r,
            Err(e) => break Err(e),
        }
        if backend.state_is_on_host()
            && let Err(e) = watch(core, state)
        {
            break Err(e);
        }
        if t_end.is_none() || once {
            break Ok(report);
        }
    };
    backend.end(core, state)?;
    if result.is_ok() && !backend.state_is_on_host() {
        // The GPU's state is back on the host only now: the watchdog sees the interval's end.
        watch(core, state)?;
    }
    result
}

/// The watchdog's checks after a step ([`crate::watchdog`]); the terms and the saturation
/// memory follow the particles it removed.
fn watch(core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
    let t = Instant::now();
    let [water, soil] = core.watchdog.check(state, &core.fields, &mut core.stats)?;
    if let Some(kept) = water {
        for term in &mut core.terms {
            term.on_reorder(Group::Water, &kept);
        }
    }
    if let Some(kept) = soil {
        for term in &mut core.terms {
            term.on_reorder(Group::Soil, &kept);
        }
        let memory = &mut core.saturation_memory;
        if memory.len() >= kept.len() && kept.iter().all(|&k| (k as usize) < memory.len()) {
            *memory = kept.iter().map(|&k| memory[k as usize]).collect();
        }
    }
    core.stats.add_stage("watchdog", t.elapsed());
    Ok(())
}

/// One step: the backend's stages 0–3, the step from the bounds (stage 4), its stages 4a–5.
fn one_step<B: StepBackend + ?Sized>(
    core: &mut StepCore,
    backend: &mut B,
    state: &mut State,
    remaining: Option<Real>,
) -> Result<StepReport, SolverError> {
    core.bounds.clear();
    core.soil_bounds.clear();
    backend.forces(core, state)?;
    if let Some(limit) = core.solve_limit {
        core.bounds.push(TimeStepBound {
            name: SOLVE_BOUND,
            max_dt: limit,
        });
    }
    // Stage 4 — time step: the minimum of every active bound (paper eq. 18–19, CFL, viscous,
    // ERRATA 21), the configured maximum, and the end of the requested interval; with soil
    // sub-steps, the water's bounds and `max_soil_substeps` soil steps, and the grains' k.
    let t = Instant::now();
    let balance = core.projection.is_some();
    let mut soil = soil_limit(&core.soil_bounds);
    if let Some(link) = &core.ranks {
        soil = agree_over_ranks(link, soil)?;
    }
    if let Some(b) = soil {
        core.bounds.push(soil_cap(&core.settings, b));
    }
    if let Some(link) = &core.ranks {
        let local = soil_limit(&core.bounds);
        if let Some(other) = agree_over_ranks(link, local)?.filter(|b| b.name == OTHER_RANK_BOUND) {
            core.bounds.push(other);
        }
    }
    let (dt, active, mut stability_limit) =
        choose_step(&core.settings, &core.bounds, &mut core.stats, state, remaining, balance)?;
    core.soil_substeps = match soil {
        Some(b) => soil_substeps(&core.settings, b, dt, state)?,
        None => 1,
    };
    // The projection's horizon: the step itself, or, for a step shortened to land on an
    // interval's end, at least half the step the bounds allowed (a sliver of a step would ask
    // the constant-density solve for unbounded velocities).
    core.horizon = match active {
        "end_of_interval" => {
            let allowed = core
                .settings
                .fixed_dt
                .unwrap_or(stability_limit.min(core.settings.max_dt));
            dt.max(0.5 * allowed)
        }
        _ => dt,
    };
    core.stats.add_stage("time_step", t.elapsed());
    let (dt, active) = finish_with_retries(core, backend, state, dt, active)?;
    if active == SOLVE_BOUND {
        stability_limit = stability_limit.min(dt);
    }
    state.time += dt;
    state.step += 1;
    core.stats.record_dt(dt, active);
    if let Some(b) = soil {
        let soil_active = if core.soil_substeps > 1 { b.name } else { active };
        core.stats.record_soil_substeps(core.soil_substeps, soil_active);
        stability_limit = stability_limit.min(b.max_dt);
    }
    core.last_dt = Some(core.horizon);
    tracing::trace!(step = state.step, time = state.time, dt, bound = active, "step");
    Ok(StepReport {
        dt,
        active_bound: active,
        stability_limit,
        soil_substeps: core.soil_substeps,
    })
}

/// Stages 4a–5 with the step `dt` (s); a step whose constant-density solve ends at its
/// iteration limit is taken again with half the step while the projection asks for it, the
/// backend can and `min_dt` allows, at most [`MAX_SOLVE_RETRIES`] times. Returns the step taken
/// and its active bound, and sets the bound [`SOLVE_BOUND`] for the next step.
fn finish_with_retries<B: StepBackend + ?Sized>(
    core: &mut StepCore,
    backend: &mut B,
    state: &mut State,
    mut dt: Real,
    mut active: &'static str,
) -> Result<(Real, &'static str), SolverError> {
    let (first_dt, mut retries) = (dt, 0);
    let outcome = loop {
        core.may_rewind = core.retry_unconverged.is_some()
            && core.settings.fixed_dt.is_none()
            && retries < MAX_SOLVE_RETRIES
            && 0.5 * dt >= core.settings.min_dt
            && backend.can_rewind(core);
        match backend.finish(core, state, dt)? {
            Finish::Taken(outcome) => break outcome,
            Finish::Rewound => {
                if retries == 0 {
                    tracing::warn!(
                        step = state.step,
                        dt,
                        "the constant-density solve stopped at its iteration limit: the step is taken again with half \
                         the step (counted in run.json)"
                    );
                }
                let stats = core.stats.projection.get_or_insert_with(Default::default);
                stats.retried_steps += 1;
                (dt, active, retries) = (0.5 * dt, SOLVE_BOUND, retries + 1);
                core.horizon = dt;
            }
        }
    };
    core.may_rewind = false;
    if let Some(max_iterations) = core.retry_unconverged {
        let step = (dt, first_dt, retries);
        core.solve_limit = next_solve_limit(core.solve_limit, outcome, step, max_iterations, core.settings.max_dt);
    }
    Ok((dt, active))
}

/// The bound [`SOLVE_BOUND`] after a step of `dt` (s, chosen as `first_dt` and halved
/// `retries` times) whose constant-density solve ended with `outcome`, with the bound
/// `limit` (s) on it: the step that converged after a retry; half the step after one that
/// ended unconverged (not below `first_dt / 2^MAX_SOLVE_RETRIES`); [`SOLVE_LIMIT_GROWTH`]×
/// the bound after a step that converged in at most half the iteration limit; none at or
/// above `max_dt` (s).
fn next_solve_limit(
    limit: Option<Real>,
    outcome: Option<SolveOutcome>,
    (dt, first_dt, retries): (Real, Real, u32),
    max_iterations: u32,
    max_dt: Real,
) -> Option<Real> {
    let outcome = outcome?;
    let limit = if !outcome.converged {
        (0.5 * dt).max(first_dt / Real::from(1u32 << MAX_SOLVE_RETRIES))
    } else if retries > 0 {
        dt
    } else if 2 * outcome.iterations <= max_iterations {
        limit? * SOLVE_LIMIT_GROWTH
    } else {
        limit?
    };
    (limit < max_dt).then_some(limit)
}

/// Builds a [`Solver`]: the configured terms plus any custom ones, added before the grids are
/// sized and the soil bodies bound, so a custom term is prepared exactly like a built-in one.
pub struct SolverBuilder<'c> {
    config: &'c SolverConfig,
    extra: Vec<Box<dyn Term>>,
}

impl<'c> SolverBuilder<'c> {
    /// Adds a custom term after the configured ones.
    pub fn term(mut self, term: Box<dyn Term>) -> Self {
        self.extra.push(term);
        self
    }

    /// Validates the configuration and the initial state, builds the terms, sizes the grids
    /// from every term's range, and prepares the static boundary (its grid and Akinci volumes,
    /// written into `state.boundary.volume`) if a term needs it.
    pub fn build(self, state: &mut State) -> Result<Solver, SolverError> {
        let config = self.config;
        config.settings.validate()?;
        let water = config.water.as_ref().map(|w| w.validate()).transpose()?;
        let soil = config.soil.as_ref().map(|s| s.validate()).transpose()?;
        let coupling_params = config.coupling.validate()?;
        let mut terms = Vec::with_capacity(config.terms.len() + self.extra.len());
        let mut pruned = Vec::new();
        let incompressible = config.terms.iter().any(TermConfig::is_projection);
        for (k, t) in config.terms.iter().enumerate() {
            if config.terms[..k].iter().any(|u| u.id() == t.id()) {
                return Err(SolverError::Config(format!("term `{}` is listed twice", t.id())));
            }
            match t.build(water.as_ref(), soil.as_ref(), incompressible)? {
                BuiltTerm::Active(term) => terms.push(term),
                BuiltTerm::Pruned(why) => {
                    tracing::info!(term = t.id(), reason = %why, "term left out");
                    pruned.push((t.id(), why));
                }
            }
        }
        terms.extend(self.extra);
        let mut needs = Needs::NONE;
        for term in &mut terms {
            term.bind_soil_bodies(&config.soil_bodies)
                .map_err(|e| SolverError::Config(format!("term `{}`: {e}", term.id())))?;
            needs = needs.union(term.needs());
        }
        let needs = needs.closure();
        let projection = check_projection(&mut terms, &config.terms, needs, &coupling_params)?;
        if water.is_none() && (needs.fluid_density || needs.coupling) {
            return Err(SolverError::Config(
                "a term needs the water's density or the coupling fields, but the scene defines no water material"
                    .into(),
            ));
        }
        validate_state(state)?;
        let soil_substeps_enabled = config.settings.max_soil_substeps > 1
            && config.settings.fixed_dt.is_none()
            && water.is_some()
            && !state.soil.is_empty()
            && terms.iter().any(|t| t.soil_only())
            && terms.iter().any(|t| !t.soil_only());
        let cpu = CpuBackend::new(water.as_ref(), &terms, needs, state);
        let retry_unconverged = projection.and_then(|k| terms[k].projection().and_then(|p| p.retries_unconverged()));
        let weakly_compressible = terms.iter().any(|t| t.id() == "sph.wcsph");
        let watchdog = crate::watchdog::Watchdog {
            domain: None,
            speed_of_sound: water.as_ref().filter(|_| weakly_compressible).map(|w| w.speed_of_sound),
            rest_density: water.as_ref().map_or(0.0, |w| w.rest_density),
            escaped: config.settings.escaped,
            walls: Vec::new(),
        };
        Ok(Solver {
            core: StepCore {
                settings: config.settings.clone(),
                water,
                soil_material: soil.is_some(),
                terms,
                pruned,
                needs,
                coupling_params,
                fields: FluidFields::default(),
                coupling: CouplingFields::default(),
                saturation_memory: Vec::new(),
                bounds: Vec::new(),
                soil_bounds: Vec::new(),
                soil_substeps_enabled,
                soil_substeps: 1,
                stats: RunStats::default(),
                projection,
                last_dt: None,
                horizon: 0.0,
                retry_unconverged,
                may_rewind: false,
                solve_limit: None,
                interrupt: None,
                watchdog,
                ranks: None,
            },
            cpu,
            #[cfg(feature = "gpu")]
            gpu: None,
        })
    }
}

/// The index of the scene's pressure projection, if any. A scene has at most one, not beside
/// `sph.wcsph` (two water solvers), and not with the intrinsic pore model (its equation of
/// state has no incompressible form).
fn check_projection(
    terms: &mut [Box<dyn Term>],
    configured: &[TermConfig],
    needs: Needs,
    coupling: &seepage::CouplingParams,
) -> Result<Option<usize>, SolverError> {
    let projections: Vec<(usize, &'static str)> = terms
        .iter_mut()
        .enumerate()
        .filter_map(|(k, t)| {
            let id = t.id();
            t.projection().map(|_| (k, id))
        })
        .collect();
    let Some(&(index, first)) = projections.first() else {
        return Ok(None);
    };
    if projections.len() > 1 {
        let ids: Vec<&str> = projections.iter().map(|p| p.1).collect();
        return Err(SolverError::Config(format!(
            "the terms {ids:?} are all pressure projections; a scene uses one"
        )));
    }
    if configured.iter().any(|t| matches!(t, TermConfig::Wcsph(_))) {
        return Err(SolverError::Config(format!(
            "the water has two solvers, `sph.wcsph` and `{first}`; a scene uses one"
        )));
    }
    if needs.coupling && coupling.pore_pressure == seepage::PorePressure::Intrinsic {
        return Err(SolverError::Config(format!(
            "`{first}` does not support the intrinsic pore model (`coupling.pore_pressure = \"intrinsic\"`); \
             use the superficial model or `sph.wcsph`"
        )));
    }
    Ok(Some(index))
}

/// Composes the active terms and advances a [`State`].
pub struct Solver {
    core: StepCore,
    /// The CPU stages (and the grids [`Solver::refresh_fluid_fields`] uses on any backend).
    cpu: CpuBackend,
    /// The GPU stages, when [`Solver::use_gpu`] moved the step there.
    #[cfg(feature = "gpu")]
    gpu: Option<Box<crate::gpu_backend::GpuBackend>>,
}

impl std::fmt::Debug for Solver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solver")
            .field("terms", &self.term_ids())
            .field("needs", &self.core.needs)
            .finish_non_exhaustive()
    }
}

impl Solver {
    /// The solver of `config` for `state` (see [`SolverBuilder::build`]).
    pub fn new(config: &SolverConfig, state: &mut State) -> Result<Self, SolverError> {
        Solver::builder(config).build(state)
    }

    /// A builder, for adding custom terms to the configured ones.
    pub fn builder(config: &SolverConfig) -> SolverBuilder<'_> {
        SolverBuilder {
            config,
            extra: Vec::new(),
        }
    }

    /// The scene's domain `(min, max)` (m): a particle more than two radii outside it has
    /// escaped, and the watchdog stops the run or removes it (`[solver] escaped`).
    pub fn set_domain(&mut self, min: Vec3, max: Vec3) {
        self.core.watchdog.domain = Some((min, max));
    }

    /// Makes this solver one rank's of a run over several processes: the step bounds are taken
    /// over the water this rank owns in `decomposition` (the others are ghosts, held within
    /// `ghost_range` (m) of the rank's region), the step is the smallest over the ranks
    /// (`collective`, at stage 4), and a pressure projection's solves judge their convergence
    /// over every rank's own water and take the ghosts' velocities from their owners after each
    /// iteration. Refused on the GPU backend.
    pub fn join_ranks(
        &mut self,
        collective: Arc<dyn crate::distributed::Collective>,
        decomposition: Arc<crate::decomposition::Decomposition>,
        ghost_range: Real,
    ) -> Result<(), SolverError> {
        if self.on_gpu() {
            return Err(SolverError::Ranks("the GPU backend does not run over ranks yet".into()));
        }
        self.core.ranks = Some(crate::distributed::RankLink {
            collective,
            decomposition,
            ghost_range,
        });
        Ok(())
    }

    /// The scene's walls: a particle whose centre goes past a wall's boundary particles, into
    /// the wall, is reported by the watchdog (`inside_wall`).
    pub fn set_walls(&mut self, walls: Vec<Arc<dyn crate::watchdog::Wall>>) {
        self.core.watchdog.walls = walls;
    }

    /// A flag polled before every step of [`Solver::advance_to`]: once it is set, the call
    /// returns [`SolverError::Interrupted`] with the state after the last whole step (consistent,
    /// so that it can be written and resumed).
    pub fn set_interrupt(&mut self, flag: Arc<AtomicBool>) {
        self.core.interrupt = Some(flag);
    }

    /// Terms of the configuration that were left out because they would do nothing in this
    /// scene, with the reason (e.g. adhesion with every β = 0, buoyancy without water).
    pub fn pruned_terms(&self) -> &[(&'static str, String)] {
        &self.core.pruned
    }

    /// The saturation each grain remembers (wetness memory), by soil index; empty until the
    /// coupling fields were first computed or without coupling terms.
    pub fn saturation_memory(&self) -> &[Real] {
        &self.core.saturation_memory
    }

    /// What the step carries from one step to the next besides the state and the saturation
    /// memory — the last step's horizon, the bound `sph.density_solve` and the pressure
    /// projection's warm start — as numbers for a checkpoint: `[STEP_MEMORY_TAG, horizon or
    /// −1, bound or −1, the projection's memory…]`; empty without a projection.
    pub fn step_memory(&mut self) -> Vec<Real> {
        let Some(k) = self.core.projection else {
            return Vec::new();
        };
        let (last, limit) = (self.core.last_dt, self.core.solve_limit);
        let mut out = vec![STEP_MEMORY_TAG, last.unwrap_or(-1.0), limit.unwrap_or(-1.0)];
        if let Some(p) = self.core.terms[k].projection() {
            out.extend(p.memory());
        }
        out
    }

    /// Restores [`Solver::step_memory`] (from a checkpoint; also the layout before the bound,
    /// `[horizon or −1, the projection's memory…]`). An empty memory leaves the step as new;
    /// one that does not fit the scene is an error.
    pub fn restore_step_memory(&mut self, memory: &[Real]) -> Result<(), SolverError> {
        let (last, limit, rest) = match memory {
            [] => return Ok(()),
            [tag, last, limit, rest @ ..] if *tag == STEP_MEMORY_TAG => (*last, *limit, rest),
            [last, rest @ ..] => (*last, -1.0, rest),
        };
        let fits = match self.core.projection {
            Some(k) => self.core.terms[k].projection().is_some_and(|p| p.restore_memory(rest)),
            None => false,
        };
        if !fits {
            return Err(SolverError::State(
                "the checkpoint's solver memory does not fit this scene's pressure projection".into(),
            ));
        }
        self.core.last_dt = (last > 0.0).then_some(last);
        self.core.solve_limit = (limit > 0.0).then_some(limit);
        Ok(())
    }

    /// What the terms carry from step to step (the soil's contact springs), as numbers for a
    /// checkpoint: per term in order, the length of its [`Term::history`] and the history. On
    /// the GPU backend the springs live on the device: they are read back, in the device's
    /// layout (`gpu_backend::GPU_HISTORY_TAG` first).
    pub fn term_history(&self) -> Result<Vec<Real>, SolverError> {
        #[cfg(feature = "gpu")]
        if let Some(gpu) = self.gpu.as_ref() {
            return gpu.term_history();
        }
        let histories: Vec<Vec<Real>> = self.core.terms.iter().map(|t| t.history()).collect();
        Ok(pack_histories(&histories))
    }

    /// The part of [`Solver::term_history`] about the grains whose ids `keep` accepts
    /// ([`Term::history_of`]), in the same layout: the histories of disjoint sets of grains,
    /// joined by [`join_term_histories`], restore as one. An error on the GPU backend (its
    /// springs stay on the device) and for a term whose history cannot be split.
    pub fn term_history_of(&self, keep: &dyn Fn(u32) -> bool) -> Result<Vec<Real>, SolverError> {
        #[cfg(feature = "gpu")]
        if self.gpu.is_some() {
            return Err(SolverError::State(
                "the GPU backend's contact springs cannot be split by grain".into(),
            ));
        }
        let mut histories = Vec::with_capacity(self.core.terms.len());
        for term in &self.core.terms {
            histories.push(term.history_of(keep).ok_or_else(|| {
                SolverError::State(format!("term `{}`: its history cannot be split by grain", term.id()))
            })?);
        }
        Ok(pack_histories(&histories))
    }

    /// Restores [`Solver::term_history`] (from a checkpoint of the same scene); an empty one
    /// leaves every term as new. One written by the other backend is left out (the springs
    /// start afresh, said on the log); one that does not fit the scene's terms is an error, and
    /// then no term is changed.
    pub fn restore_term_history(&mut self, history: &[Real]) -> Result<(), SolverError> {
        if history.is_empty() {
            return Ok(());
        }
        let from_gpu = history[0] == GPU_HISTORY_TAG;
        #[cfg(feature = "gpu")]
        if let Some(gpu) = self.gpu.as_mut() {
            if !from_gpu {
                tracing::warn!(
                    "the checkpoint's contact springs were written by the CPU backend: on the GPU they start afresh"
                );
                return Ok(());
            }
            return match gpu.restore_term_history(history)? {
                true => Ok(()),
                false => Err(SolverError::State("the checkpoint's contact history is corrupt".into())),
            };
        }
        if from_gpu {
            tracing::warn!(
                "the checkpoint's contact springs were written by the GPU backend: on the CPU they start afresh"
            );
            return Ok(());
        }
        self.restore_cpu_term_history(history)
    }

    fn restore_cpu_term_history(&mut self, history: &[Real]) -> Result<(), SolverError> {
        let misfit = || SolverError::State("the checkpoint's contact history does not fit this scene's terms".into());
        let parts = unpack_histories(history, self.core.terms.len()).ok_or_else(misfit)?;
        let before: Vec<Vec<Real>> = self.core.terms.iter().map(|t| t.history()).collect();
        for (k, part) in parts.iter().enumerate() {
            if !self.core.terms[k].restore_history(part) {
                for (term, old) in self.core.terms.iter_mut().zip(&before).take(k) {
                    term.restore_history(old);
                }
                return Err(misfit());
            }
        }
        Ok(())
    }

    /// Takes another set of moving particles between two steps — a rank's part in a run over
    /// several processes, its own particles and its ghosts of this step — in place of the last
    /// one, keeping what does not depend on them (the terms' parameters, the grids' cells, the
    /// boundary's grid and volumes, the statistics): `soil_bodies` renumbered to `state`'s
    /// grains, every term's history replaced by `history` (as [`Solver::term_history`]; empty
    /// for none), the wetness memory by `memory` (per grain of `state`; empty for none) and a
    /// pressure projection's warm start by `water_memory` ([`Solver::water_memory`]'s layout
    /// for `state`'s water; empty for none). The boundary of `state` must be the one the solver
    /// was built with. On the CPU backend.
    pub fn replace_particles(
        &mut self,
        state: &State,
        soil_bodies: &[loam_base::SoilBody],
        history: &[Real],
        memory: Vec<Real>,
        water_memory: &[Real],
    ) -> Result<(), SolverError> {
        if self.on_gpu() {
            return Err(SolverError::State(
                "only a CPU solver takes another set of particles".into(),
            ));
        }
        if let Some(projection) = self.core.projection_mut()
            && !projection.set_particle_memory(water_memory)
        {
            return Err(SolverError::State(
                "a pressure projection's memory that does not fit the water".into(),
            ));
        }
        validate_state(state)?;
        let terms = self.core.terms.len();
        let histories = match history {
            [] => vec![&[][..]; terms],
            h => unpack_histories(h, terms)
                .ok_or_else(|| SolverError::State("a term history that does not fit the solver's terms".into()))?,
        };
        for (term, h) in self.core.terms.iter_mut().zip(histories) {
            term.bind_soil_bodies(soil_bodies)
                .map_err(|e| SolverError::Config(format!("term `{}`: {e}", term.id())))?;
            if !term.restore_history(h) {
                return Err(SolverError::State(format!(
                    "term `{}`: a history that does not fit it",
                    term.id()
                )));
            }
        }
        self.core.saturation_memory = memory;
        Ok(())
    }

    /// A pressure projection's memory per water particle (its warm start), `width` numbers
    /// each in the state's order, as `(width, numbers)`; `(0, [])` without one.
    pub fn water_memory(&mut self) -> (usize, Vec<Real>) {
        self.core
            .projection_mut()
            .map_or((0, Vec::new()), |p| p.particle_memory())
    }

    /// Restores the remembered saturation (from a checkpoint), before the next coupling update.
    pub fn set_saturation_memory(&mut self, memory: Vec<Real>) {
        self.core.saturation_memory = memory;
    }

    /// The forces (N) and torques (N m) of the last CPU step, all terms.
    pub fn forces(&self) -> &Forces {
        self.cpu.forces()
    }

    /// The water–soil coupling fields of the last step (empty if no term needs them).
    pub fn coupling_fields(&self) -> &CouplingFields {
        &self.core.coupling
    }

    /// Ids of the active terms, in application order.
    pub fn term_ids(&self) -> Vec<&'static str> {
        self.core.terms.iter().map(|t| t.id()).collect()
    }

    /// What the active terms need prepared.
    pub fn needs(&self) -> Needs {
        self.core.needs
    }

    /// Statistics so far.
    pub fn stats(&self) -> &RunStats {
        &self.core.stats
    }

    /// The run statistics, for what the caller adds to the run (e.g. its emitters' counts).
    pub fn stats_mut(&mut self) -> &mut RunStats {
        &mut self.core.stats
    }

    /// Density and pressure of the water at the start of the last step (empty if no term needs them).
    pub fn fluid_fields(&self) -> &FluidFields {
        &self.core.fields
    }

    /// The largest centre distance (m) at which the active terms couple two particles: the SPH
    /// support (water–water, water–wall and the water–soil coupling) where there is water, and
    /// each term's soil range (contacts, capillary bridges up to their rupture). A rank of a run
    /// over several processes needs the other ranks' particles within it as ghosts
    /// ([`crate::decomposition`]).
    pub fn interaction_range(&self, state: &State) -> Real {
        let water = self
            .core
            .water
            .as_ref()
            .filter(|_| !state.water.is_empty())
            .map_or(0.0, |w| w.kernel.support_radius());
        self.core
            .terms
            .iter()
            .map(|t| t.soil_range(state))
            .fold(water, Real::max)
    }

    /// The seconds the terms took so far ([`RunStats::term_seconds`]), split into the terms that
    /// act on grains alone ([`Term::soil_only`]) and the others: `(water, soil)`.
    pub fn term_seconds_by_group(&self) -> (Real, Real) {
        let (mut water, mut soil) = (0.0, 0.0);
        for term in &self.core.terms {
            let seconds = self.core.stats.term_seconds.get(term.id()).copied().unwrap_or(0.0);
            if term.soil_only() {
                soil += seconds;
            } else {
                water += seconds;
            }
        }
        (water, soil)
    }

    /// The water material, if any.
    pub fn water(&self) -> Option<&Water> {
        self.core.water.as_ref()
    }

    /// The settings.
    pub fn settings(&self) -> &SolverSettings {
        &self.core.settings
    }

    /// Bytes held by the solver's per-particle buffers (for memory reports).
    pub fn heap_bytes(&self) -> usize {
        self.cpu.heap_bytes() + (self.core.fields.density.capacity() + self.core.fields.pressure.capacity()) * 8
    }

    /// Recomputes the neighbour grid and the water density and pressure for the current state
    /// (when a term needs them), e.g. to write the initial frame. Stepping does this itself.
    pub fn refresh_fluid_fields(&mut self, state: &State) {
        self.cpu.refresh_fluid_fields(&mut self.core, state);
    }

    /// Advances until `state.time` reaches `t_end` (the last step is shortened to land on it).
    pub fn advance_to(&mut self, state: &mut State, t_end: Real) -> Result<(), SolverError> {
        self.advance(state, Some(t_end), false).map(|_| ())
    }

    /// Takes one step.
    pub fn step(&mut self, state: &mut State) -> Result<StepReport, SolverError> {
        self.advance(state, None, true)
    }

    /// One step of [`Solver::advance_to`]`(state, t_end)`: the step the bounds allow, shortened
    /// to land on `t_end` (s) as that interval's last steps are; nothing when `state` is there.
    pub fn step_toward(&mut self, state: &mut State, t_end: Real) -> Result<StepReport, SolverError> {
        self.advance(state, Some(t_end), true)
    }

    fn advance(&mut self, state: &mut State, t_end: Option<Real>, once: bool) -> Result<StepReport, SolverError> {
        #[cfg(feature = "gpu")]
        if let Some(gpu) = self.gpu.as_mut() {
            return advance_with(&mut self.core, gpu.as_mut(), state, t_end, once);
        }
        advance_with(&mut self.core, &mut self.cpu, state, t_end, once)
    }

    /// The water's step bounds (its solver's and its walls') for water moving at `speed` (m/s)
    /// with gravity as its acceleration, and the bounds of the terms whose bounds are static
    /// (the soil's contact time, the capillary stiffness) for `state`: what `loam check`
    /// reports as the expected step of a scene while it flows. Empty without such terms.
    pub fn expected_bounds(&self, state: &State, speed: Real) -> Vec<TimeStepBound> {
        let (water, soil) = self.expected_bounds_split(state, speed, false);
        water.into_iter().chain(soil).collect()
    }

    /// The step [`Solver::expected_bounds`] allow, as the step core would take it: the water's
    /// step (at most `max_dt`, and `max_soil_substeps` soil steps when the grains take
    /// sub-steps) and the grains' sub-steps in it.
    pub fn expected_step(&self, state: &State, speed: Real) -> ExpectedStep {
        let (water, soil) = self.expected_bounds_split(state, speed, self.core.soil_substeps_enabled);
        let settings = &self.core.settings;
        let mut best = TimeStepBound {
            name: "max_dt",
            max_dt: settings.fixed_dt.unwrap_or(settings.max_dt),
        };
        let soil = soil_limit(&soil);
        let cap = soil.map(|b| soil_cap(settings, b));
        for b in water.iter().chain(&cap) {
            if settings.fixed_dt.is_none() && b.max_dt < best.max_dt {
                best = *b;
            }
        }
        let soil_substeps = soil.map_or(1, |b| substeps_in(settings, best.max_dt, b.max_dt));
        ExpectedStep {
            dt: best.max_dt,
            bound: best.name,
            soil_substeps,
            soil_bound: soil.filter(|_| soil_substeps > 1).map(|b| b.name),
        }
    }

    /// The expected bounds as `(the water's and the couplings', the soil's own)`; with `split`
    /// false, all in the first.
    fn expected_bounds_split(
        &self,
        state: &State,
        speed: Real,
        split: bool,
    ) -> (Vec<TimeStepBound>, Vec<TimeStepBound>) {
        let g = self.core.settings.gravity();
        let ctx = loam_base::StepContext::new(state, g);
        let mut forces = Forces::default();
        forces.reset(state);
        let (mut water, mut soil) = (Vec::new(), Vec::new());
        for term in &self.core.terms {
            let out = if split && term.soil_only() {
                &mut soil
            } else {
                &mut water
            };
            let any = term.as_any();
            if let Some(w) = any.downcast_ref::<sph_core::Wcsph>() {
                w.bounds_for(speed, g.norm(), out);
            } else if let Some(d) = any.downcast_ref::<sph_core::Dfsph>() {
                d.bounds_for(speed, g.norm(), out);
            } else if let Some(a) = any.downcast_ref::<sph_core::AkinciBoundary>() {
                a.bounds(out);
            } else if term.bounds_are_static() {
                term.time_step_bounds(&ctx, &forces, out);
            }
        }
        (water, soil)
    }

    /// Moves the step onto the GPU. Refused, with the reason, when no adapter exists or the
    /// scene uses a term (named) or option that has no GPU kernel. Returns the adapter's
    /// description.
    #[cfg(feature = "gpu")]
    pub fn use_gpu(&mut self) -> Result<String, SolverError> {
        if self.core.ranks.is_some() {
            return Err(SolverError::Ranks("the GPU backend does not run over ranks yet".into()));
        }
        let (backend, description) = crate::gpu_backend::GpuBackend::new(&self.core)?;
        self.gpu = Some(Box::new(backend));
        Ok(description)
    }

    /// True when the step runs on the GPU.
    pub fn on_gpu(&self) -> bool {
        #[cfg(feature = "gpu")]
        return self.gpu.is_some();
        #[cfg(not(feature = "gpu"))]
        false
    }
}

/// Stage 4's choice: the minimum of the bounds in `bounds`, the configured maximum (or
/// the fixed step, checked against them) and the end of the requested interval. Returns the
/// step, the bound that set it and the smallest stability bound. With `balance` (a scene with
/// a pressure projection), the last two steps before the interval's end share what remains
/// (no sliver of a step: the constant-density solve over a sliver asks for large velocities).
fn choose_step(
    settings: &SolverSettings,
    bounds: &[TimeStepBound],
    stats: &mut RunStats,
    state: &State,
    remaining: Option<Real>,
    balance: bool,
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
                    BoundViolation::Record => {
                        stats.bound_violations += 1;
                        stats.warn(
                            "fixed_dt",
                            state.step,
                            state.time,
                            format!(
                                "the fixed step {fixed:.3e} s exceeds the `{limiting}` bound {stability_limit:.3e} s \
                                 (`bound_violation = \"record\"` takes it anyway; the run may be unstable): lower `fixed_dt`"
                            ),
                        );
                    }
                }
            }
            (fixed, "fixed_dt")
        }
        None if stability_limit < settings.max_dt => (stability_limit, limiting),
        None => (settings.max_dt, "max_dt"),
    };
    if let Some(rem) = remaining {
        if rem < dt {
            (dt, active) = (rem, "end_of_interval");
        } else if balance && settings.fixed_dt.is_none() && rem < 2.0 * dt {
            (dt, active) = (0.5 * rem, "end_of_interval");
        }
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

/// The smallest of the ranks' `local` bounds (over their own particles): this rank's where it
/// is the smallest, else the value named [`OTHER_RANK_BOUND`]; `None` when no rank has one.
/// Every rank calls it at the same point of the step.
fn agree_over_ranks(
    link: &crate::distributed::RankLink,
    local: Option<TimeStepBound>,
) -> Result<Option<TimeStepBound>, SolverError> {
    let (global, mine) = link.smallest(local.map_or(Real::INFINITY, |b| b.max_dt))?;
    Ok(match local {
        Some(b) if mine => Some(b),
        _ if global.is_finite() => Some(TimeStepBound {
            name: OTHER_RANK_BOUND,
            max_dt: global,
        }),
        _ => None,
    })
}

/// The smallest of the soil's own bounds, if the grains may take sub-steps this step.
fn soil_limit(bounds: &[TimeStepBound]) -> Option<TimeStepBound> {
    bounds
        .iter()
        .copied()
        .reduce(|a, b| if b.max_dt < a.max_dt { b } else { a })
}

/// The grains' sub-steps in a water step `dt` (s) under the soil's bound `soil`:
/// `k = ⌈dt / Δt_soil⌉` (at most `max_soil_substeps`, which the water's step already obeys).
/// A soil step below `min_dt` is the collapse of the step, named by the soil's bound.
fn soil_substeps(settings: &SolverSettings, soil: TimeStepBound, dt: Real, state: &State) -> Result<u32, SolverError> {
    if soil.max_dt < settings.min_dt {
        return Err(SolverError::TimeStepCollapsed {
            step: state.step,
            time: state.time,
            dt: soil.max_dt,
            bound: soil.name,
        });
    }
    Ok(substeps_in(settings, dt, soil.max_dt))
}

/// `k = ⌈dt / soil_dt⌉`, at least 1 and at most `max_soil_substeps`; round-off of a step that
/// is exactly a whole number of soil steps does not add one.
fn substeps_in(settings: &SolverSettings, dt: Real, soil_dt: Real) -> u32 {
    let k = (dt / soil_dt * (1.0 - 1e-12)).ceil().max(1.0);
    (k as u32).min(settings.max_soil_substeps)
}

/// The water step's cap from the soil's bound: `max_soil_substeps` soil steps.
fn soil_cap(settings: &SolverSettings, soil: TimeStepBound) -> TimeStepBound {
    TimeStepBound {
        name: soil.name,
        max_dt: soil.max_dt * Real::from(settings.max_soil_substeps),
    }
}

pub(crate) fn non_finite(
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

pub(crate) fn finite(v: &Vec3) -> bool {
    v.iter().all(|c| c.is_finite())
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

/// Per term, the length of its history and the history; empty when every term's is.
fn pack_histories(histories: &[Vec<Real>]) -> Vec<Real> {
    if histories.iter().all(Vec::is_empty) {
        return Vec::new();
    }
    let mut out = Vec::new();
    for h in histories {
        out.push(h.len() as Real);
        out.extend(h);
    }
    out
}

/// Joins [`Solver::term_history_of`] of disjoint sets of grains of a solver with `terms`
/// terms into one history for [`Solver::restore_term_history`]: each term's parts put one
/// after another. An error when a part does not have `terms` terms.
pub fn join_term_histories(parts: &[&[Real]], terms: usize) -> Result<Vec<Real>, SolverError> {
    let mut joined = vec![Vec::new(); terms];
    for part in parts.iter().filter(|p| !p.is_empty()) {
        let histories = unpack_histories(part, terms)
            .ok_or_else(|| SolverError::State(format!("a term history that is not {terms} terms' histories")))?;
        for (term, h) in joined.iter_mut().zip(histories) {
            term.extend_from_slice(h);
        }
    }
    Ok(pack_histories(&joined))
}

/// The `terms` histories of [`pack_histories`]'s layout (a non-empty `packed`); `None` when
/// the numbers are not that.
fn unpack_histories(packed: &[Real], terms: usize) -> Option<Vec<&[Real]>> {
    let mut out = Vec::with_capacity(terms);
    let mut at = 0;
    for _ in 0..terms {
        let len = *packed.get(at)?;
        if !(len.fract() == 0.0 && len >= 0.0) {
            return None;
        }
        out.push(packed.get(at + 1..at + 1 + len as usize)?);
        at += 1 + len as usize;
    }
    (at == packed.len()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parts of two terms' histories joined term by term; an empty part is no history;
    /// numbers that are not two terms' histories are refused.
    #[test]
    fn term_histories_join_term_by_term() {
        let a = [2.0, 1.0, 2.0, 1.0, 3.0];
        let b = [0.0, 2.0, 4.0, 5.0];
        assert_eq!(
            join_term_histories(&[&a, &[], &b], 2).unwrap(),
            [2.0, 1.0, 2.0, 3.0, 3.0, 4.0, 5.0]
        );
        assert!(join_term_histories(&[&[], &[]], 2).unwrap().is_empty());
        assert!(join_term_histories(&[&a[..4]], 2).is_err(), "truncated");
        assert!(join_term_histories(&[&[0.5, 0.0]], 2).is_err(), "a fractional length");
        assert!(
            join_term_histories(&[&[0.0, 0.0, 1.0]], 2).is_err(),
            "numbers left over"
        );
    }

    fn outcome(converged: bool, iterations: u32) -> Option<SolveOutcome> {
        Some(SolveOutcome {
            converged,
            iterations,
            ..SolveOutcome::default()
        })
    }

    /// The bound after a retry is the step that converged; it grows back by 1.2× only after
    /// easy solves, is lifted at `max_dt`, halves after a solve still unconverged (not below
    /// 1/16 of the step chosen), and there is none without a projection.
    #[test]
    fn the_solve_bound_holds_then_grows_back() {
        let (max_dt, limit) = (5e-3, 1e-3);
        let next = |l, o, step| next_solve_limit(l, o, step, 100, max_dt);
        assert_eq!(next(None, outcome(true, 30), (2.5e-3, 5e-3, 1)), Some(2.5e-3));
        assert_eq!(next(Some(limit), outcome(true, 50), (limit, limit, 0)), Some(1.2e-3));
        assert_eq!(next(Some(limit), outcome(true, 51), (limit, limit, 0)), Some(limit));
        assert_eq!(next(Some(4.5e-3), outcome(true, 10), (4.5e-3, 4.5e-3, 0)), None);
        assert_eq!(next(None, outcome(true, 10), (max_dt, max_dt, 0)), None);
        assert_eq!(next(None, outcome(false, 100), (2e-3, 2e-3, 0)), Some(1e-3));
        assert_eq!(
            next(None, outcome(false, 100), (2e-3 / 16.0, 2e-3, 4)),
            Some(2e-3 / 16.0)
        );
        assert_eq!(next(Some(limit), None, (limit, limit, 0)), None);
    }
}
