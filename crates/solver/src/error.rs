//! Errors of the solver.

use loam_base::{Group, ParamError, Real, TermError};

// Causes are part of each message and never also exposed as `source()`, so `{e:#}` (anyhow's
// chain) prints each cause once.

/// Why the solver could not be built or could not take a step. Whenever a step fails, the state
/// is left as it was before that step (the last good state).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolverError {
    /// A parameter is invalid.
    #[error("invalid parameter: {0}")]
    Param(ParamError),
    /// The configuration contradicts itself (a term listed twice, a `by_body` entry naming no
    /// soil body, a term that needs water in a scene without a water material).
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A term failed.
    #[error("term `{id}` failed: {cause}")]
    Term {
        /// The term's id.
        id: &'static str,
        /// What went wrong.
        cause: TermError,
    },
    /// A non-finite value appeared.
    #[error(
        "step {step} (t = {time:.6} s): the {quantity} of {group} particle {particle_id} is not finite ({value}) \
         after `{term}`; the state before this step is kept"
    )]
    NonFinite {
        /// Step index that failed.
        step: u64,
        /// Simulated time at the start of the failed step, s.
        time: Real,
        /// The particle's group.
        group: Group,
        /// The particle's stable id.
        particle_id: u32,
        /// The quantity (force, density, position, velocity).
        quantity: &'static str,
        /// The value found.
        value: String,
        /// The term or stage that produced it.
        term: &'static str,
    },
    /// A fixed time step exceeds a stability bound.
    #[error(
        "step {step} (t = {time:.6} s): the fixed time step {dt:e} s exceeds the `{bound}` bound {max_dt:e} s; \
         lower `fixed_dt` or remove it to use the adaptive step"
    )]
    StepAboveBound {
        /// Step index.
        step: u64,
        /// Simulated time, s.
        time: Real,
        /// The forced step, s.
        dt: Real,
        /// The violated bound.
        bound: &'static str,
        /// Its value, s.
        max_dt: Real,
    },
    /// The adaptive step fell below `min_dt`.
    #[error("step {step} (t = {time:.6} s): the time step collapsed to {dt:e} s (< min_dt), limited by `{bound}`")]
    TimeStepCollapsed {
        /// Step index.
        step: u64,
        /// Simulated time, s.
        time: Real,
        /// The step, s.
        dt: Real,
        /// The active bound.
        bound: &'static str,
    },
    /// The GPU backend cannot run this scene: a term without a GPU kernel, an option the
    /// kernels do not have, a group of particles without the term that steps it there.
    #[error("GPU backend: {0}")]
    GpuUnsupported(String),
    /// The GPU failed (no adapter, a buffer over the adapter's limits, a wgpu error).
    #[cfg(feature = "gpu")]
    #[error("GPU backend: {0}")]
    Gpu(gpu::GpuError),
    /// The physical watchdog stopped the run ([`crate::watchdog`]).
    #[error("step {step} (t = {time:.6} s): watchdog `{check}`: {message}")]
    Watchdog {
        /// The check (`escaped`, `mach`, `compression`).
        check: &'static str,
        /// Steps taken.
        step: u64,
        /// Simulated time, s.
        time: Real,
        /// What was seen (the particle, the value) and what to change.
        message: String,
    },
    /// The interrupt flag ([`crate::Solver::set_interrupt`]) was set: the interval ended
    /// between two steps, the state is the one after the last whole step.
    #[error("interrupted at step {step} (t = {time:.6} s)")]
    Interrupted {
        /// Steps taken.
        step: u64,
        /// Simulated time reached, s.
        time: Real,
    },
    /// A run over several processes cannot go on: another rank stopped (its message is
    /// given), a message between ranks is not what a rank sends, or the scene uses what a run
    /// over ranks does not support yet.
    #[error("run over several ranks: {0}")]
    Ranks(String),
    /// The initial state is unusable.
    #[error("invalid initial state: {0}")]
    State(String),
}

impl From<ParamError> for SolverError {
    fn from(e: ParamError) -> Self {
        SolverError::Param(e)
    }
}

#[cfg(feature = "gpu")]
impl From<gpu::GpuError> for SolverError {
    fn from(e: gpu::GpuError) -> Self {
        match e {
            gpu::GpuError::Unsupported(_) => SolverError::GpuUnsupported(e.to_string()),
            e => SolverError::Gpu(e),
        }
    }
}
