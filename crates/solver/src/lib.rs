//! loam's solver: builds the active terms from their scene ids, prepares only what they need,
//! chooses the time step from their bounds and integrates with symplectic Euler.
//!
//! * [`config`]: the closed [`TermConfig`] enum that wires the stable term ids to the term crates,
//!   and the solver settings;
//! * `solver`: the [`Solver`], the step core every backend shares (settings, statistics,
//!   bounds, the interval loop, the saturation memory) and the backend interface;
//! * `cpu_backend`: the step's stages on the CPU; `gpu_backend` (feature `gpu`): on the GPU;
//! * [`geometry`]: particle sampling of boxes and tank walls;
//! * [`decomposition`]: which rank owns which particles and sees which as ghosts, for a run
//!   over several processes (issue 16: the geometry, no communication);
//! * [`distributed`]: one rank's run over several processes, over any [`distributed::Collective`]
//!   (MPI in `loam`, threads in tests);
//! * [`stats`]: what a run reports (time per stage and per term, dt statistics, active bounds).

pub mod config;
mod cpu_backend;
pub mod decomposition;
pub mod distributed;
pub mod error;
pub mod geometry;
#[cfg(feature = "gpu")]
mod gpu_backend;
mod solver;
pub mod stats;
pub mod watchdog;

pub use config::{BoundViolation, GpuSupport, SolverConfig, SolverSettings, TermConfig, TermEntry};
pub use cpu_backend::integrate;
pub use error::SolverError;
pub use solver::{ExpectedStep, GPU_HISTORY_TAG, Solver, SolverBuilder, StepReport, join_term_histories};
pub use stats::RunStats;
