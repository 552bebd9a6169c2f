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
}

impl Needs {
    /// Nothing to prepare.
    pub const NONE: Needs = Needs {
        water_neighbors: false,
        boundary_neighbors: false,
        fluid_density: false,
        soil_neighbors: false,
    };

    /// What either `self` or `other` needs.
    pub fn union(self, other: Needs) -> Needs {
        Needs {
            water_neighbors: self.water_neighbors || other.water_neighbors,
            boundary_neighbors: self.boundary_neighbors || other.boundary_neighbors,
            fluid_density: self.fluid_density || other.fluid_density,
            soil_neighbors: self.soil_neighbors || other.soil_neighbors,
        }
    }

    /// Adds what the declared inputs imply (density needs the neighbour grids).
    pub fn closure(self) -> Needs {
        let mut n = self;
        if n.fluid_density {
            n.water_neighbors = true;
            n.boundary_neighbors = true;
        }
        n
    }
}

/// SPH fields of the water particles computed by the density pre-pass.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FluidFields {
    /// Density of each water particle, kg/m³ (water and boundary contributions).
    pub density: Vec<Real>,
    /// Pressure of each water particle from the equation of state, Pa.
    pub pressure: Vec<Real>,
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
        }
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
}

/// One physical contribution to the forces on particles.
pub trait Term: Send + Sync {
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

    /// Largest centre distance (m) at which this term couples two soil grains, or a soil grain
    /// and a boundary particle; the solver sizes the soil and boundary grids from it.
    fn soil_range(&self, _state: &State) -> Real {
        0.0
    }

    /// Called once the step `dt` (s) is chosen, before integration, with the state the forces
    /// were computed from: terms with history (tangential springs) advance it here.
    fn prepare_integration(&mut self, _ctx: &StepContext<'_>, _dt: Real) {}
}
