//! Shared base of loam, below every physics-term crate.
//!
//! * [`particles`]: the particle groups (water, soil grains, rigid boundary) stored as
//!   structure-of-arrays, and the force buffers terms add into.
//! * [`grid`]: the uniform-grid neighbour search after [Green 2010] (counting sort by cell,
//!   rows of cells contiguous), and the Morton (Z-curve) order used to reorder particles.
//! * [`term`]: the interface every physical contribution implements ([`term::Term`]), what a
//!   term asks the solver to prepare ([`term::Needs`]) and what it may read ([`term::StepContext`]).
//! * [`error`]: parameter-validation errors shared by the term crates.
//!
//! Units are SI throughout: metres, seconds, kilograms, newtons, pascals.

pub mod error;
pub mod grid;
pub mod particles;
pub mod term;

/// Floating-point type of the CPU state.
pub type Real = f64;
/// A 3-vector of [`Real`] (position in m, velocity in m/s, force in N, …).
pub type Vec3 = nalgebra::Vector3<Real>;

pub use error::ParamError;
pub use grid::NeighborGrid;
pub use particles::{BoundarySet, Forces, Group, ParticleSet, State};
pub use term::{
    CouplingFields, KernelSums, Needs, Projection, Relaxation, SoilBody, SolveOutcome, SolveRanks, StepContext, Term,
    TermError, TermId, TimeStepBound,
};

/// Volume of a sphere of radius `radius` (m): `4/3 π r³`, m³ (a soil grain's volume `V_k`).
#[inline]
pub fn sphere_volume(radius: Real) -> Real {
    4.0 / 3.0 * std::f64::consts::PI * radius * radius * radius
}
