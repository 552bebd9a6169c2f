//! The interface every physical contribution implements.
//!
//! A term declares what it needs ([`Needs`]); the solver prepares only the union of what the
//! active terms need (a scene without water builds no water neighbour grid and computes no
//! density), then calls [`Term::accumulate`] in scene order. Terms add forces, never overwrite
//! them, and write only to the accumulators of their own particles (gather form), so results
//! are the same with any number of threads.

use crate::{Forces, Group, NeighborGrid, Real, State, Vec3};

/// Stable, human-readable id of a term, `"<crate>.<term>"`, e.g. `"sph.wcsph"`. Used in scene
/// files, logs, error messages, `run.json` and benchmark names.
pub type TermId = &'static str;

/// Inputs a term asks the solver to prepare before [`Term::accumulate`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Needs {
    /// The water–water neighbour grid, rebuilt every step.
    pub water_neighbors: bool,
    /// The boundary neighbour grid (static boundary, built once) and boundary volumes.
    pub boundary_neighbors: bool,
    /// SPH density and pressure of every water particle (the WCSPH pre-pass). Implies
    /// `water_neighbors` and, when there are boundary particles, `boundary_neighbors`.
    pub fluid_density: bool,
    /// The soil–soil neighbour grid, rebuilt every step (cell size from [`Term::soil_range`]).
    pub soil_neighbors: bool,
    /// The water–soil coupling fields ([`CouplingFields`]: porosities, mean water velocity
    /// around grains, saturation) and a soil grid with the SPH support as its cell. Implies
    /// `water_neighbors`.
    pub coupling: bool,
}

impl Needs {
    /// Nothing to prepare.
    pub const NONE: Needs = Needs {
        water_neighbors: false,
        boundary_neighbors: false,
        fluid_density: false,
        soil_neighbors: false,
        coupling: false,
    };

    /// What either `self` or `other` needs.
    pub fn union(self, other: Needs) -> Needs {
        Needs {
            water_neighbors: self.water_neighbors || other.water_neighbors,
            boundary_neighbors: self.boundary_neighbors || other.boundary_neighbors,
            fluid_density: self.fluid_density || other.fluid_density,
            soil_neighbors: self.soil_neighbors || other.soil_neighbors,
            coupling: self.coupling || other.coupling,
        }
    }

    /// Adds what the declared inputs imply (density needs the neighbour grids).
    pub fn closure(self) -> Needs {
        let mut n = self;
        if n.fluid_density {
            n.water_neighbors = true;
            n.boundary_neighbors = true;
        }
        if n.coupling {
            n.water_neighbors = true;
        }
        n
    }
}

/// SPH fields of the water particles computed by the density pre-pass.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FluidFields {
    /// Density of each water particle, kg/m³ (water and boundary contributions).
    pub density: Vec<Real>,
    /// Pressure of each water particle from the equation of state, Pa (among soil grains, the
    /// pore pressure from the intrinsic density, ERRATA 19; see `seepage`'s crate docs).
    pub pressure: Vec<Real>,
}

/// A named soil body of the scene: its grains are `first .. first + count` of the soil group
/// (the soil group is never reordered), so terms can give bodies their own parameters.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SoilBody {
    /// The body's name in the scene file.
    pub name: String,
    /// Index of its first grain.
    pub first: usize,
    /// Number of its grains.
    pub count: usize,
}

/// Fields shared by the water–soil coupling terms (seepage drag, buoyancy, adhesion) and the
/// saturation-dependent capillary bridge, computed once per step by the solver's coupling
/// pre-pass (`seepage::fields`, paper eq. 9–11 and ERRATA 8, 15) when a term declares
/// [`Needs::coupling`]. Water volumes are rest volumes `V_j = m_j / ρ_0` (m³); grain volumes
/// `V_k = 4/3 π r_k³` (m³).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CouplingFields {
    /// `Σ_k V_k W_ik`, the solid volume fraction seen by water particle `i` (unclamped, ≥ 0).
    pub water_solid_fraction: Vec<Real>,
    /// Porosity of water particle `i`, `n_i = 1 − Σ_k V_k W_ik` clamped to `[n_min, 1]` (eq. 10).
    pub water_porosity: Vec<Real>,
    /// `n_i` smoothed once more over the water neighbours (Shepard average), for the equation of
    /// state: the grain-scale ripple of eq. 10 would otherwise become pressure noise. Only with
    /// the intrinsic pore model (empty otherwise).
    pub water_porosity_smoothed: Vec<Real>,
    /// With the superficial pore model, the solid fraction each water particle overlaps
    /// (`water_solid_fraction` clamped to `1 − n_min`): that share of the particle is grain, not
    /// water, and the buoyancy term removes its weight. Empty with the intrinsic model.
    pub water_displaced_fraction: Vec<Real>,
    /// `Σ_j V_j W_kj`, the water volume fraction around grain `k` (0 for a dry grain).
    pub soil_water_fraction: Vec<Real>,
    /// Porosity around grain `k`, `n_k` (eq. 11; soil-only estimate for a dry grain).
    pub soil_porosity: Vec<Real>,
    /// Kernel-averaged water velocity around grain `k`, `v̄_k` (eq. 9), m/s (the grain's own
    /// velocity for a dry grain, so that no drag acts).
    pub soil_mean_water_velocity: Vec<Vec3>,
    /// Saturation of grain `k` in `[0, 1]` (ERRATA 8; with wetness memory, the largest so far).
    pub soil_saturation: Vec<Real>,
    /// The saturation of grain `k` now (no memory): the fraction of the grain's surroundings the
    /// water covers, which scales its seepage drag.
    pub soil_wetted_fraction: Vec<Real>,
}

/// An upper bound on the time step from one stability criterion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeStepBound {
    /// Stable name of the criterion, e.g. `"sph.cfl"` (reported per step in `run.json`).
    pub name: &'static str,
    /// Largest admissible step, s.
    pub max_dt: Real,
}

/// Everything a term may read in one step.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    /// The state at the beginning of the step.
    pub state: &'a State,
    /// Gravitational acceleration, m/s².
    pub gravity: Vec3,
    water_grid: Option<&'a NeighborGrid>,
    boundary_grid: Option<&'a NeighborGrid>,
    soil_grid: Option<&'a NeighborGrid>,
    fluid: Option<&'a FluidFields>,
    coupling: Option<(&'a CouplingFields, &'a NeighborGrid)>,
    owned_water: Option<&'a [bool]>,
}

impl<'a> StepContext<'a> {
    /// A context with no prepared input.
    pub fn new(state: &'a State, gravity: Vec3) -> Self {
        StepContext {
            state,
            gravity,
            water_grid: None,
            boundary_grid: None,
            soil_grid: None,
            fluid: None,
            coupling: None,
            owned_water: None,
        }
    }

    /// Marks which water particles this process owns, on a rank of a run over several
    /// processes: the others are ghosts, copies of another rank's particles whose forces are
    /// incomplete at the halo's edge, so a step bound must not read them.
    pub fn with_owned_water(mut self, owned: &'a [bool]) -> Self {
        self.owned_water = Some(owned);
        self
    }

    /// Whether water particle `i` is this process's own (always, in a run in one process).
    pub fn owns_water(&self, i: usize) -> bool {
        self.owned_water.is_none_or(|o| o.get(i).copied().unwrap_or(true))
    }

    /// Adds the coupling fields and the soil grid whose cell is the SPH support radius.
    pub fn with_coupling(mut self, fields: &'a CouplingFields, soil_support_grid: &'a NeighborGrid) -> Self {
        self.coupling = Some((fields, soil_support_grid));
        self
    }

    /// The water–soil coupling fields, or an error if no active term declared them.
    pub fn coupling(&self) -> Result<&'a CouplingFields, TermError> {
        self.coupling
            .map(|c| c.0)
            .ok_or(TermError::MissingInput("water-soil coupling fields"))
    }

    /// The soil grid with the SPH support radius as its cell (for water → soil queries), or an
    /// error if no active term declared [`Needs::coupling`].
    pub fn soil_support_grid(&self) -> Result<&'a NeighborGrid, TermError> {
        self.coupling
            .map(|c| c.1)
            .ok_or(TermError::MissingInput("soil grid at the SPH support"))
    }

    /// Adds the water neighbour grid.
    pub fn with_water_grid(mut self, grid: &'a NeighborGrid) -> Self {
        self.water_grid = Some(grid);
        self
    }

    /// Adds the boundary neighbour grid.
    pub fn with_boundary_grid(mut self, grid: &'a NeighborGrid) -> Self {
        self.boundary_grid = Some(grid);
        self
    }

    /// Adds the soil neighbour grid.
    pub fn with_soil_grid(mut self, grid: &'a NeighborGrid) -> Self {
        self.soil_grid = Some(grid);
        self
    }

    /// The soil neighbour grid, or an error if no active term declared it.
    pub fn soil_grid(&self) -> Result<&'a NeighborGrid, TermError> {
        self.soil_grid.ok_or(TermError::MissingInput("soil neighbour grid"))
    }

    /// Adds the SPH density and pressure fields.
    pub fn with_fluid_fields(mut self, fields: &'a FluidFields) -> Self {
        self.fluid = Some(fields);
        self
    }

    /// The water neighbour grid, or an error if no active term declared it.
    pub fn water_grid(&self) -> Result<&'a NeighborGrid, TermError> {
        self.water_grid.ok_or(TermError::MissingInput("water neighbour grid"))
    }

    /// The boundary neighbour grid, or an error if no active term declared it.
    pub fn boundary_grid(&self) -> Result<&'a NeighborGrid, TermError> {
        self.boundary_grid
            .ok_or(TermError::MissingInput("boundary neighbour grid"))
    }

    /// Density and pressure of the water, or an error if no active term declared it.
    pub fn fluid_fields(&self) -> Result<&'a FluidFields, TermError> {
        self.fluid.ok_or(TermError::MissingInput("fluid density and pressure"))
    }
}

/// Why a term could not compute its forces.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TermError {
    /// The term read an input it did not declare in [`Term::needs`].
    #[error("term input `{0}` was not prepared (missing from `Term::needs`)")]
    MissingInput(&'static str),
    /// An iterative solve stopped at its iteration limit above its tolerance (and the term
    /// was told to stop the run then).
    #[error(
        "the {solve} stopped at its limit of {iterations} iterations with error {error:.3e} (tolerance {tolerance:.3e})"
    )]
    NotConverged {
        /// Which solve (`"constant-density solve"`, `"divergence-free solve"`).
        solve: &'static str,
        /// The iterations taken.
        iterations: u32,
        /// The error reached.
        error: Real,
        /// The tolerance asked for.
        tolerance: Real,
    },
}

/// Access to a term's concrete type (blanket-implemented), so that a backend that runs a
/// term its own way (the GPU) can take the solver's validated term instead of building it
/// again from the scene.
pub trait AsAny {
    /// The term as `Any`, for `downcast_ref`.
    fn as_any(&self) -> &dyn std::any::Any;
}

impl<T: std::any::Any> AsAny for T {
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// How one iterative pressure solve ended (for `run.json` and the checks).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveOutcome {
    /// Iterations taken.
    pub iterations: u32,
    /// The error after the last iteration, in the units of the solve's tolerance.
    pub error: Real,
    /// Whether the error reached the tolerance (false: stopped at the iteration limit).
    pub converged: bool,
}

/// Per water particle, the density summation's kernel sums over the water `Σ_j m_j W_ij`
/// (kg/m³, itself included) and over the walls `Σ_b V_b W_ib` (dimensionless).
pub type KernelSums<'a> = (&'a [Real], &'a [Real]);

/// A pressure projection (incompressible SPH, DFSPH): instead of a pressure force computed
/// from an equation of state, the term corrects the water velocities so that the density stays
/// at rest. The step calls it in two stages of its own (see `docs/ARCHITECTURE.md`):
///
/// * **stage 2b**, after the density of stage 2 and before the forces: [`Projection::begin`]
///   prepares the step's solve and makes the velocities divergence-free; the step's pressure
///   field is then [`Projection::pressure`] (of the last solve);
/// * **stage 4c**, after the implicit forces, with the chosen step: [`Projection::project`]
///   adds the pressure force that brings the predicted density to rest, and the pressure field
///   becomes this solve's.
///
/// A term is a projection by returning `Some` from [`Term::projection`]; the rest of the step
/// treats it as any term (its [`Term::accumulate`] adds its non-pressure forces, e.g. viscosity).
pub trait Projection {
    /// Links the solve to the other ranks of a run over several processes for this step
    /// (`None`: a run in one process), before [`Projection::begin`]. Returns whether the
    /// projection can run over ranks; the default cannot (and says so only for `Some`).
    fn set_ranks(&mut self, ranks: Option<std::sync::Arc<dyn SolveRanks>>) -> bool {
        ranks.is_none()
    }

    /// Stage 2, for a projection that keeps neighbour lists: builds this step's lists on
    /// `ctx`'s water and wall grids and returns, per water particle, the density summation's
    /// kernel sums `Σ_j m_j W_ij` (kg/m³, itself included) and `Σ_b V_b W_ib` (dimensionless),
    /// from which the step core computes the density without a second pass over the grid.
    /// `None` (the default): the core sums the density itself and [`Projection::begin`]
    /// prepares what it needs.
    fn neighbourhoods(&mut self, _ctx: &StepContext<'_>) -> Result<Option<KernelSums<'_>>, TermError> {
        Ok(None)
    }

    /// Stage 2b: prepares this step's solve on the density of stage 2 (`ctx`'s fluid fields)
    /// and corrects `velocity` (m/s, the water's, in the state's order) so that the density
    /// does not change over a step of `previous_dt` (s).
    fn begin(
        &mut self,
        ctx: &StepContext<'_>,
        previous_dt: Real,
        velocity: &mut [Vec3],
    ) -> Result<SolveOutcome, TermError>;

    /// What the projection carries from step to step (its warm start), as numbers for a
    /// checkpoint: after [`Projection::restore_memory`] a resumed run continues bit for bit.
    fn memory(&self) -> Vec<Real>;

    /// Restores what [`Projection::memory`] gave; false, and nothing changed, when it does not
    /// fit the current water.
    fn restore_memory(&mut self, memory: &[Real]) -> bool;

    /// What [`Projection::memory`] holds per water particle, `width` numbers each in the
    /// state's order, as `(width, numbers)`: what goes with a particle to another rank in a run
    /// over several processes. Default: nothing.
    fn particle_memory(&self) -> (usize, Vec<Real>) {
        (0, Vec::new())
    }

    /// Replaces the per-particle memory by `memory` ([`Projection::particle_memory`]'s layout,
    /// for the current water; empty: none, as before a first step), keeping the rest; false,
    /// and nothing changed, when it does not fit.
    fn set_particle_memory(&mut self, memory: &[Real]) -> bool {
        memory.is_empty()
    }

    /// Whether a step whose [`Projection::project`] ends unconverged is to be taken again
    /// with a shorter step (the core then restores [`Projection::memory`] first): `Some` of
    /// the solve's iteration limit when it is. Default: `None`.
    fn retries_unconverged(&self) -> Option<u32> {
        None
    }

    /// The water pressure (Pa) of the last constant-density solve for the densities `density`
    /// (kg/m³), into `out`: what the terms that read a pressure (buoyancy) see; 0 before the
    /// first solve.
    fn pressure(&self, density: &[Real], out: &mut [Real]);

    /// Stage 4c: with the chosen step `dt` (s) and every other force of the step in `forces`,
    /// adds to `forces.water` the pressure force (N) after which the density predicted over
    /// `horizon` (s, ≥ `dt`) is at rest. `horizon` is the step the bounds allowed: a step
    /// shortened to land on an interval's end (a frame) removes the compression at the rate of
    /// a full step, not all of it within a sliver of time (which would ask for unbounded
    /// velocities). Same rules as [`Term::accumulate`].
    fn project(
        &mut self,
        ctx: &StepContext<'_>,
        dt: Real,
        horizon: Real,
        forces: &mut Forces,
    ) -> Result<SolveOutcome, TermError>;
}

/// A pressure solve's link to the other ranks of a run over several processes
/// ([`Projection::set_ranks`]), for one step: which water particles are this rank's own (the
/// others are ghosts, copies of other ranks' particles), the sums over ranks the convergence
/// is judged by, and the ghosts' velocities between iterations, which their owners compute.
/// The operations cannot fail: should a rank stop, the values are left as they are and the
/// step's next operation over ranks reports it.
pub trait SolveRanks: Send + Sync + std::fmt::Debug {
    /// Whether this rank owns water particle `i` (in the state's order).
    fn owns(&self, i: usize) -> bool;
    /// Replaces each of `values` by its sum over the ranks (the same on every rank).
    fn sum(&self, values: &mut [Real]);
    /// Sets the ghosts' entries of `velocity` (m/s, per water particle in the state's order)
    /// to their owners' (every rank calls it at the same point of the solve).
    fn refresh(&self, velocity: &mut [Vec3]);
}

/// A stiff water–soil coupling (the seepage drag) relaxed over the soil's sub-steps.
///
/// When grains take `k` sub-steps in one water step (`[solver] max_soil_substeps`), the
/// coupling is built once from the step's start ([`Term::relaxation`]) and the solver calls
/// [`Relaxation::sub_step`] in each sub-step with the grains' current velocities: the force on
/// each grain is relaxed exactly over the sub-step, and its reaction changes the water's
/// velocity as the coupling sees it (not the water's state, which steps once). At the end,
/// [`Relaxation::water_reaction`] gives the water the sum of the reactions, so the momentum
/// the grains gained is the momentum the water lost, to round-off.
pub trait Relaxation: Send {
    /// Adds to `on_soil` the coupling force (N) on every grain over a sub-step of `dt` (s),
    /// for the grains' velocities `soil_velocity` (m/s), and remembers its reaction.
    fn sub_step(&mut self, soil_velocity: &[Vec3], dt: Real, on_soil: &mut [Vec3]);

    /// Adds to `on_water` the reactions of every sub-step as the constant force (N) over the
    /// water step `dt` (s) that gives each water particle the same change of momentum.
    fn water_reaction(&self, dt: Real, on_water: &mut [Vec3]);
}

/// One physical contribution to the forces on particles.
pub trait Term: AsAny + Send + Sync {
    /// Stable id (see [`TermId`]).
    fn id(&self) -> TermId;

    /// Inputs the solver must prepare for this term.
    fn needs(&self) -> Needs;

    /// Adds this term's force on every particle to `forces` (N).
    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError>;

    /// Pushes the time-step bounds this term imposes now. `forces` are the total forces of
    /// this step (all terms), for force-based criteria.
    fn time_step_bounds(&self, _ctx: &StepContext<'_>, _forces: &Forces, _out: &mut Vec<TimeStepBound>) {}

    /// The particles of `group` were reordered: `new[i] = old[permutation[i]]`. Terms that keep
    /// per-particle history override this.
    fn on_reorder(&mut self, _group: Group, _permutation: &[u32]) {}

    /// What the term carries from step to step besides the state (a contact history), as
    /// numbers for a checkpoint, so that a resumed run continues bit for bit after
    /// [`Term::restore_history`]. Default: nothing.
    fn history(&self) -> Vec<Real> {
        Vec::new()
    }

    /// Restores what [`Term::history`] gave; false, and nothing changed, when it is malformed.
    /// Default: only an empty history fits.
    fn restore_history(&mut self, history: &[Real]) -> bool {
        history.is_empty()
    }

    /// The part of [`Term::history`] about the grains whose ids `keep` accepts, in the same
    /// format, such that the parts of disjoint sets of grains, put one after another, restore
    /// as one: a run over several processes sends each grain's history with it. `None` when the
    /// term has a history it cannot split this way. Default: a term without history has an
    /// empty part; one with history says `None`.
    fn history_of(&self, _keep: &dyn Fn(u32) -> bool) -> Option<Vec<Real>> {
        self.history().is_empty().then(Vec::new)
    }

    /// Largest centre distance (m) at which this term couples two soil grains, or a soil grain
    /// and a boundary particle; the solver sizes the soil and boundary grids from it.
    fn soil_range(&self, _state: &State) -> Real {
        0.0
    }

    /// Stage 4a: called once the step `dt` (s) is chosen, before integration, with the state
    /// the forces were computed from. Terms with history (tangential and rolling springs)
    /// advance it here; nothing else may change.
    fn advance_history(&mut self, _ctx: &StepContext<'_>, _dt: Real) {}

    /// Stage 4b: adds forces that depend on the chosen step `dt` (s) — stiff couplings
    /// integrated implicitly (the seepage drag, ERRATA 16) — and returns `Some` of the outcome.
    /// Called after the step is chosen from the bounds, so such a term imposes no bound. Same
    /// rules as [`Term::accumulate`]. A term without an implicit part keeps the default, `None`:
    /// implementing this method is the one declaration of an implicit part.
    fn accumulate_implicit(
        &self,
        _ctx: &StepContext<'_>,
        _dt: Real,
        _forces: &mut Forces,
    ) -> Option<Result<(), TermError>> {
        None
    }

    /// True when the term's forces act on grains only (between grains, and from the walls on
    /// grains) and read no water state besides the coupling fields' saturation: the DEM
    /// contact and the capillary bridge. Such a term is evaluated in every soil sub-step, and
    /// its bounds set the soil's step, not the water's. The default, `false`, keeps a term in
    /// the water's step.
    fn soil_only(&self) -> bool {
        false
    }

    /// The term's implicit part ([`Term::accumulate_implicit`]) as a [`Relaxation`] over soil
    /// sub-steps, built from the state at the start of the water step; `None` (the default)
    /// for a term without one. An implicit term without a relaxation is applied once over the
    /// water step, its force on the grains held over the sub-steps.
    fn relaxation(&self, _ctx: &StepContext<'_>) -> Option<Result<Box<dyn Relaxation>, TermError>> {
        None
    }

    /// True when [`Term::time_step_bounds`] depends only on the grains' radii and masses and the
    /// term's parameters, not on positions, velocities or forces (the Rayleigh step, the contact
    /// time, the capillary stiffness): a backend that computes forces elsewhere (the GPU)
    /// evaluates such bounds once per upload. Terms with state-dependent bounds that a backend
    /// runs its own way provide them through that backend's registration.
    fn bounds_are_static(&self) -> bool {
        false
    }

    /// The term as a pressure projection ([`Projection`]), or `None` (the default): returning
    /// `Some` is the one declaration of a projection. At most one active term may be one.
    fn projection(&mut self) -> Option<&mut dyn Projection> {
        None
    }

    /// Called once by the solver with the scene's soil bodies, for terms with per-body
    /// parameters; an unknown body name is an error.
    fn bind_soil_bodies(&mut self, _bodies: &[SoilBody]) -> Result<(), crate::ParamError> {
        Ok(())
    }
}
