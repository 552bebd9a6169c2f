//! loam's validation harness: each case runs at three or more resolutions, records the wall
//! time of the physics loop and the error against a reference that loam did not produce
//! (experiments, analytic solutions), and the report shows error against run time.
//!
//! * [`setups`]: water-in-tank fixtures shared with the tests and benchmarks;
//! * [`cases`]: the validation cases (water); [`soil_cases`]: soil and capillary;
//! * [`reference`]: the embedded reference data (copied into `tests/data/` with their sources);
//! * [`report`]: `report.md`, `report.json` and one PNG plot per case.

pub mod cases;
pub mod example_cases;
mod ranks;
pub mod reference;
pub mod report;
pub mod seepage_cases;
pub mod setups;
pub mod soil_cases;

/// The levels of a case: `quick`, then `full` too with `--full`.
pub(crate) fn levels(mode: Mode, quick: &[f64], full: &[f64]) -> Vec<f64> {
    let mut v = quick.to_vec();
    if mode.full {
        v.extend_from_slice(full);
    }
    v
}

/// Named figures of a level, for [`Level::details`].
pub(crate) fn details(pairs: &[(&str, f64)]) -> serde_json::Map<String, serde_json::Value> {
    pairs
        .iter()
        .map(|(k, v)| ((*k).to_owned(), serde_json::json!(v)))
        .collect()
}

/// How much to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mode {
    /// Add the finer (slow) levels.
    pub full: bool,
    /// Run the paper's example scenes (the funnels, the bunny, the chess flood, the dams, the
    /// valley) over this many ranks (threads of this process, `ranks`); 1: in one process.
    pub ranks: usize,
}

/// One resolution level of a case.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Level {
    /// Human-readable resolution, e.g. `"H/dx = 16"`.
    pub label: String,
    /// Characteristic spacing of this level (m, or a dimensionless spacing), for the observed order.
    pub spacing: f64,
    /// Number of particles (water + boundary), or quadrature points.
    pub particles: usize,
    /// Time steps taken.
    pub steps: u64,
    /// Wall time of the physics loop, s (no set-up, sampling or output).
    pub wall_seconds: f64,
    /// Error against the reference (the case's metric).
    pub error: f64,
    /// Extra figures of this level (case-specific, named).
    pub details: serde_json::Map<String, serde_json::Value>,
}

/// A curve for a case's second plot (e.g. front position against time).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    /// Reference data (drawn as points) rather than a loam result (drawn as a line).
    pub reference: bool,
}

/// The outcome of one case. A case fills what it measured and leaves the rest to
/// `..CaseResult::default()`; [`CaseResult::finish`] computes the order, the gate and the verdict.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CaseResult {
    /// Stable case name (file names, filters).
    pub case: String,
    /// Title.
    pub title: String,
    /// The reference compared with, and where it comes from.
    pub reference: String,
    /// What the error measures.
    pub metric: String,
    /// Threshold on the error at the finest level of the quick run.
    pub threshold: f64,
    /// Why that threshold (literature).
    pub threshold_reason: String,
    /// Levels, coarse to fine.
    pub levels: Vec<Level>,
    /// Least-squares slope of log(error) against log(spacing).
    pub observed_order: Option<f64>,
    /// Error at the finest quick level ≤ threshold (and every error finite).
    pub passed: bool,
    /// Threads used by the physics loop.
    pub threads: usize,
    /// Axis labels and curves of the case's second plot, if it has one.
    pub curves: Option<(String, String, Vec<Curve>)>,
    /// A detail key holding a second error of every level (e.g. against a numerical reference),
    /// drawn next to the gated error in the error-vs-time plot.
    pub secondary_error: Option<String>,
    /// The observed order of the secondary error (set by [`CaseResult::finish`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub secondary_order: Option<f64>,
    /// The case this one is the other solver's twin of (`dam_break_2d_martin_moyce` for
    /// `dam_break_2d_martin_moyce_dfsph`): the error-vs-time plot draws both, and the report
    /// lists them side by side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub companion: Option<String>,
    /// Index of the level whose error is gated (set by [`CaseResult::finish`]).
    #[serde(default)]
    pub gated_level: Option<usize>,
}

impl CaseResult {
    /// Fills `observed_order` and `passed` from the levels; `quick_levels` is the number of
    /// levels that a quick run has (the threshold applies to the last of them).
    pub fn finish(mut self, quick_levels: usize) -> Self {
        self.observed_order = observed_order(&self.levels);
        self.secondary_order = self.secondary_error.as_ref().and_then(|key| {
            let levels: Vec<Level> = self
                .levels
                .iter()
                .filter_map(|l| {
                    let error = l.details.get(key)?.as_f64()?;
                    Some(Level { error, ..l.clone() })
                })
                .collect();
            observed_order(&levels)
        });
        let index = quick_levels.min(self.levels.len()).saturating_sub(1);
        self.gated_level = (!self.levels.is_empty()).then_some(index);
        let gate = self.levels.get(index);
        self.passed =
            self.levels.iter().all(|l| l.error.is_finite()) && gate.is_some_and(|l| l.error <= self.threshold);
        self.threads = rayon::current_num_threads();
        self
    }
}

/// Least-squares slope of `ln error` against `ln spacing` over the levels with positive error.
pub fn observed_order(levels: &[Level]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = levels
        .iter()
        .filter(|l| l.error > 0.0 && l.error.is_finite() && l.spacing > 0.0)
        .map(|l| (l.spacing.ln(), l.error.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Linear interpolation of `(x, y)` samples (x increasing) at `at`; `None` outside the range.
pub fn interpolate(x: &[f64], y: &[f64], at: f64) -> Option<f64> {
    if x.is_empty() || at < x[0] || at > x[x.len() - 1] {
        return None;
    }
    let k = x.partition_point(|&v| v < at);
    if k == 0 {
        return Some(y[0]);
    }
    let (x0, x1, y0, y1) = (x[k - 1], x[k], y[k - 1], y[k]);
    Some(if x1 > x0 {
        y0 + (y1 - y0) * (at - x0) / (x1 - x0)
    } else {
        y1
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level(spacing: f64, error: f64) -> Level {
        Level {
            label: String::new(),
            spacing,
            particles: 0,
            steps: 0,
            wall_seconds: 0.0,
            error,
            details: Default::default(),
        }
    }

    #[test]
    fn order_of_a_second_order_sequence_is_two() {
        let levels: Vec<Level> = [0.1, 0.05, 0.025].iter().map(|&h| level(h, 3.0 * h * h)).collect();
        assert!((observed_order(&levels).unwrap() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn interpolation_inside_and_outside() {
        let (x, y) = ([0.0, 1.0, 2.0], [0.0, 10.0, 30.0]);
        assert_eq!(interpolate(&x, &y, 1.5), Some(20.0));
        assert_eq!(interpolate(&x, &y, 2.5), None);
        assert_eq!(interpolate(&x, &y, 0.0), Some(0.0));
    }
}
