//! The composite quadratic Bézier coefficient `Γ(S)` of paper eq. 7 (drawn in Fig. 7b, defined
//! in ERRATA 7): two quadratic segments joined at `P_mc = (S_mc, γ_mc)` with a horizontal
//! tangent, each with its middle control point at the x-midpoint of its segment (so `x(t)` is
//! linear in `t` and no root finding is needed):
//!
//! * `S ≤ S_mc`: `t = S / S_mc`, `Γ = γ_mc + (1 − t)² (γ_0 − γ_mc)`;
//! * `S > S_mc`: `t = (S − S_mc)/(1 − S_mc)`, `Γ = γ_mc + t² (γ_sat − γ_mc)`.
//!
//! C¹ at `S_mc`, equal to the control values at 0, `S_mc` and 1. `S` is clamped to [0, 1].
//! The same curve with β values drives adhesion (paper §4.3). Dimensionless.

/// Control values of the curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BezierCurve {
    /// Value at `S = 0` (γ_0 or β_0).
    pub initial: f64,
    /// Optimum saturation `S_mc`, in (0, 1).
    pub optimum_saturation: f64,
    /// Value at `S_mc` (γ_mc or β_mc).
    pub optimum: f64,
    /// Value at `S = 1` (γ_sat or β_sat).
    pub saturated: f64,
}

impl BezierCurve {
    /// `Γ(S)`.
    pub fn value(&self, saturation: f64) -> f64 {
        let s = saturation.clamp(0.0, 1.0);
        let smc = self.optimum_saturation;
        if s <= smc {
            let t = s / smc;
            self.optimum + (1.0 - t).powi(2) * (self.initial - self.optimum)
        } else {
            let t = (s - smc) / (1.0 - smc);
            self.optimum + t * t * (self.saturated - self.optimum)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_curve() -> impl Strategy<Value = BezierCurve> {
        (0.0..1.0f64, 0.01..0.99f64, 0.0..1.0f64, 0.0..1.0f64).prop_map(|(a, s, b, c)| BezierCurve {
            initial: a,
            optimum_saturation: s,
            optimum: b,
            saturated: c,
        })
    }

    proptest! {
        #[test]
        fn passes_through_its_control_points(c in arb_curve()) {
            prop_assert!((c.value(0.0) - c.initial).abs() < 1e-12);
            prop_assert!((c.value(c.optimum_saturation) - c.optimum).abs() < 1e-12);
            prop_assert!((c.value(1.0) - c.saturated).abs() < 1e-12);
        }

        #[test]
        fn stays_within_its_control_values(c in arb_curve(), s in -0.5..1.5f64) {
            let v = c.value(s);
            let lo = c.initial.min(c.optimum).min(c.saturated);
            let hi = c.initial.max(c.optimum).max(c.saturated);
            prop_assert!(v >= lo - 1e-12 && v <= hi + 1e-12);
        }

        /// C¹ at S_mc: both one-sided slopes vanish.
        #[test]
        fn smooth_at_the_optimum(c in arb_curve()) {
            let (s, e) = (c.optimum_saturation, 1e-6);
            let left = (c.value(s) - c.value(s - e)) / e;
            let right = (c.value(s + e) - c.value(s)) / e;
            let scale = 1.0 / s.min(1.0 - s);
            prop_assert!(left.abs() < 1e-4 * scale && right.abs() < 1e-4 * scale, "{} {}", left, right);
        }
    }

    #[test]
    fn figure_7b_example() {
        // γ_0 = 0.8, S_mc = 0.1, γ_mc = 1.0, γ_sat = 0.1 (paper Fig. 7b): maximum at S_mc.
        let c = BezierCurve {
            initial: 0.8,
            optimum_saturation: 0.1,
            optimum: 1.0,
            saturated: 0.1,
        };
        let max = (0..=1000).map(|k| c.value(k as f64 / 1000.0)).fold(f64::MIN, f64::max);
        assert!((max - 1.0).abs() < 1e-12);
        assert!(c.value(0.05) > 0.8 && c.value(0.05) < 1.0);
    }
}
