//! loam's solver: builds the active terms from their scene ids, prepares only what they need,
//! chooses the time step from their bounds and integrates with symplectic Euler.
//!
//! * [`config`]: the closed [`TermConfig`] enum that wires the stable term ids to the term crates,
//!   and the solver settings;
//! * [`solver`]: the [`Solver`] and its step, written as labelled stages;
//! * [`geometry`]: particle sampling of boxes and tank walls;
//! * [`stats`]: what a run reports (time per stage and per term, dt statistics, active bounds).

pub mod config;
pub mod error;
pub mod geometry;
#[cfg(feature = "gpu")]
mod gpu_backend;
pub mod solver;
pub mod stats;

pub use config::{BoundViolation, SolverConfig, SolverSettings, TermConfig};
pub use error::SolverError;
pub use solver::{Solver, StepReport};
pub use stats::RunStats;
