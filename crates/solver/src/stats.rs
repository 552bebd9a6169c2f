//! Run statistics: what a run reports in `run.json` and benchmark output.

use crate::watchdog::Warning;
use loam_base::Real;
use std::collections::BTreeMap;
use std::time::Duration;

/// Accumulated statistics of a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    /// Steps taken.
    pub steps: u64,
    /// Smallest step taken, s, not counting steps shortened to land on a requested time
    /// (`end_of_interval`, e.g. frame times).
    pub dt_min: f64,
    /// Largest step taken, s.
    pub dt_max: f64,
    /// Sum of the steps, s.
    pub dt_sum: f64,
    /// How many steps each bound limited (by bound name; `"max_dt"`, `"fixed_dt"` and `"end_of_interval"` included).
    pub active_bound_counts: BTreeMap<String, u64>,
    /// Steps where a fixed step exceeded a bound (with `bound_violation = "record"`).
    pub bound_violations: u64,
    /// Wall time of each solver stage, s.
    pub stage_seconds: BTreeMap<String, f64>,
    /// Wall time of each term's `accumulate`, s.
    pub term_seconds: BTreeMap<String, f64>,
    /// GPU backend, where the adapter has timestamp queries: device time of each kernel group
    /// (the terms, and the shared stages, `gpu::group`), s, summed over the
    /// `gpu_profiled_steps` steps timed (one in [`GPU_PROFILE_EVERY`]); not part of the wall time.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub gpu_kernel_seconds: BTreeMap<String, f64>,
    /// Steps timed on the device (see `gpu_kernel_seconds`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub gpu_profiled_steps: u64,
    /// Sub-steps the grains took, over every step, when they may take them
    /// (`[solver] max_soil_substeps`; equal to `steps` when the water's step never exceeded
    /// the soil's bounds); 0 when the grains always step with the water.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub soil_substeps: u64,
    /// The most sub-steps in one step.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub soil_substeps_max: u32,
    /// How many steps each bound set the grains' step (by bound name: a soil bound when they
    /// took sub-steps, else the water's active bound).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub soil_active_bound_counts: BTreeMap<String, u64>,
    /// The pressure projection's solves (`sph.dfsph`), when the scene has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projection: Option<ProjectionStats>,
    /// The watchdog's warnings ([`crate::watchdog`]), the first of each check.
    #[serde(default)]
    pub warnings: Vec<Warning>,
    /// Particles removed because they left the domain (`[solver] escaped = "remove"`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub escaped_removed: u64,
    /// Emitter slots left out because a water particle was already there (the nozzle was
    /// blocked by water coming back; [`crate::Solver::stats_mut`] for the scene's emitters).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub emission_blocked: u64,
}

/// What the two solves of a pressure projection did over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProjectionStats {
    /// The constant-density solve (stage 4c).
    pub density: SolveStats,
    /// The divergence-free solve (stage 2b; not run in the first step).
    pub divergence: SolveStats,
    /// Attempts of a step handed back because their constant-density solve ended at its
    /// iteration limit, each taken again with half the step (not counted in `density`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub retried_steps: u64,
}

/// One solve over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveStats {
    /// Solves run.
    pub solves: u64,
    /// Iterations over all of them.
    pub iterations: u64,
    /// The most iterations of one solve.
    pub max_iterations: u32,
    /// Solves that stopped at the iteration limit above the tolerance.
    pub unconverged: u64,
    /// The largest error a solve ended with (in the units of its tolerance).
    pub max_error: f64,
}

impl SolveStats {
    /// Mean iterations per solve.
    pub fn mean_iterations(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.iterations as f64 / self.solves as f64
        }
    }

    /// Adds one solve; returns true when it is the first that did not converge.
    pub(crate) fn record(&mut self, outcome: &loam_base::SolveOutcome) -> bool {
        self.solves += 1;
        self.iterations += outcome.iterations as u64;
        self.max_iterations = self.max_iterations.max(outcome.iterations);
        if outcome.error.is_finite() {
            self.max_error = self.max_error.max(outcome.error);
        }
        if !outcome.converged {
            self.unconverged += 1;
            return self.unconverged == 1;
        }
        false
    }
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

fn is_zero_u32(n: &u32) -> bool {
    *n == 0
}

/// The GPU backend times one step in this many on the device.
pub const GPU_PROFILE_EVERY: u64 = 50;

impl RunStats {
    /// Whether the check has warned in this run.
    pub fn has_warned(&self, check: &str) -> bool {
        self.warnings.iter().any(|w| w.check == check)
    }

    /// Records a warning of `check` unless one was recorded already (once per check a run),
    /// and says it on the log (stderr in `loam`).
    pub fn warn(&mut self, check: &str, step: u64, time: Real, message: String) {
        if self.has_warned(check) {
            return;
        }
        tracing::warn!("step {step} (t = {time:.6} s): watchdog `{check}`: {message}");
        self.warnings.push(Warning {
            check: check.to_owned(),
            step,
            time,
            message,
        });
    }

    /// Mean step, s.
    pub fn dt_mean(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.dt_sum / self.steps as f64
        }
    }

    pub(crate) fn record_dt(&mut self, dt: f64, bound: &str) {
        if bound != "end_of_interval" {
            let first = self.steps == self.active_bound_counts.get("end_of_interval").copied().unwrap_or(0);
            if first {
                self.dt_min = dt;
                self.dt_max = dt;
            } else {
                self.dt_min = self.dt_min.min(dt);
                self.dt_max = self.dt_max.max(dt);
            }
        }
        self.steps += 1;
        self.dt_sum += dt;
        *self.active_bound_counts.entry(bound.to_owned()).or_default() += 1;
    }

    pub(crate) fn record_soil_substeps(&mut self, substeps: u32, bound: &str) {
        self.soil_substeps += u64::from(substeps);
        self.soil_substeps_max = self.soil_substeps_max.max(substeps);
        *self.soil_active_bound_counts.entry(bound.to_owned()).or_default() += 1;
    }

    pub(crate) fn add_stage(&mut self, stage: &str, d: Duration) {
        *self.stage_seconds.entry(stage.to_owned()).or_default() += d.as_secs_f64();
    }

    pub(crate) fn add_term(&mut self, id: &str, d: Duration) {
        *self.term_seconds.entry(id.to_owned()).or_default() += d.as_secs_f64();
    }

    #[cfg_attr(not(feature = "gpu"), allow(dead_code))]
    pub(crate) fn add_gpu_profile(&mut self, kernels: &[(&str, f64)]) {
        for (group, seconds) in kernels {
            *self.gpu_kernel_seconds.entry((*group).to_owned()).or_default() += seconds;
        }
        self.gpu_profiled_steps += 1;
    }

    /// Total wall time of the physics loop, s (sum of the stages).
    pub fn physics_seconds(&self) -> f64 {
        self.stage_seconds.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shortened_steps_are_counted_but_not_in_the_range() {
        let mut s = RunStats::default();
        s.record_dt(1e-7, "end_of_interval");
        s.record_dt(2e-4, "sph.cfl");
        s.record_dt(1e-4, "sph.force");
        s.record_dt(3e-9, "end_of_interval");
        assert_eq!((s.dt_min, s.dt_max, s.steps), (1e-4, 2e-4, 4));
        assert_eq!(s.active_bound_counts["end_of_interval"], 2);
        assert!((s.dt_sum - (1e-7 + 3e-4 + 3e-9)).abs() < 1e-18);
    }
}
