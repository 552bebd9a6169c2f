//! `"adhesion.akinci"`: water–soil adhesion (paper eq. 16–17, ERRATA 20 and 22).

use crate::spline::adhesion_spline;
use capillary::bezier::BezierCurve;
use loam_base::term::Needs;
use loam_base::{Forces, ParamError, Real, StepContext, Term, TermError, TermId, Vec3, sphere_volume};
use rayon::prelude::*;
use sph_core::{CubicSpline, Water};

/// Parameters of `"adhesion.akinci"`: the adhesion coefficient along the saturation curve
/// (paper §4.3, Table 2: β_0/β_mc/β_sat = 1.0/1.2/0.3 in Examples 3–5, 2.0/2.2/1.0 in Example 2),
/// in m⁴ kg⁻¹ s⁻² (the force is `β m_i m_k A(r)` with `A` in m⁻³).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdhesionParams {
    /// `β_0` at `S = 0`.
    pub beta_0: Real,
    /// `β_mc` at the optimum saturation.
    pub beta_mc: Real,
    /// `β_sat` at `S = 1`.
    pub beta_sat: Real,
    /// The optimum saturation `S_mc` in (0, 1) (default 0.1, as the capillary curve).
    #[serde(default = "default_optimum")]
    pub optimum_saturation: Real,
}

fn default_optimum() -> Real {
    0.1
}

impl AdhesionParams {
    /// Checks the parameters against the water material.
    pub fn validate(&self, water: &Water) -> Result<Adhesion, ParamError> {
        let b0 = ParamError::non_negative("beta_0", self.beta_0)?;
        let bmc = ParamError::non_negative("beta_mc", self.beta_mc)?;
        let bsat = ParamError::non_negative("beta_sat", self.beta_sat)?;
        let smc = ParamError::in_range("optimum_saturation", self.optimum_saturation, 1e-3, 0.999, "in (0, 1)")?;
        Ok(Adhesion {
            kernel: water.kernel,
            curve: BezierCurve {
                initial: b0,
                optimum_saturation: smc,
                optimum: bmc,
                saturated: bsat,
            },
        })
    }

    /// True when every β is zero: the term would do nothing and is left out of the run.
    pub fn is_inert(&self) -> bool {
        self.beta_0 == 0.0 && self.beta_mc == 0.0 && self.beta_sat == 0.0
    }
}

/// The validated term.
///
/// On water `i` (eq. 16, attractive, ERRATA 20): `F_i = −m_i Σ_k Γ(S_k) m_k A(|x_ik|) x̂_ik`
/// (the paper's `x_ik/(|x_ik| + η)`; `A = 0` for `r ≤ h/2`, so coincident particles need no `η`).
/// On grain `k` (eq. 17 with the minus sign, ERRATA 22): `F_k = −Σ_j F_j V_k W_kj / Σ_k' V_k' W_jk'`,
/// so `Σ_k F_k = −Σ_j F_j` (each water particle's force is shared out with weights summing to one).
#[derive(Debug, Clone, PartialEq)]
pub struct Adhesion {
    kernel: CubicSpline,
    curve: BezierCurve,
}

impl Adhesion {
    /// Stable id in scene files.
    pub const ID: TermId = "adhesion.akinci";

    /// The curve `Γ(S)` (m⁴ kg⁻¹ s⁻²).
    pub fn curve(&self) -> BezierCurve {
        self.curve
    }

    /// `Γ(S)` (m⁴ kg⁻¹ s⁻²).
    pub fn coefficient(&self, saturation: Real) -> Real {
        self.curve.value(saturation)
    }
}

impl Term for Adhesion {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            water_neighbors: true,
            coupling: true,
            ..Needs::NONE
        }
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        if water.is_empty() || soil.is_empty() {
            return Ok(());
        }
        let f = ctx.coupling()?;
        let water_grid = ctx.water_grid()?;
        let soil_grid = ctx.soil_support_grid()?;
        let support_radius = self.kernel.support_radius();
        let gamma: Vec<Real> = f.soil_saturation.par_iter().map(|&s| self.coefficient(s)).collect();
        let on_water: Vec<Vec3> = (0..water.len())
            .into_par_iter()
            .map(|i| {
                let mut acc = Vec3::zeros();
                soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, d, r2| {
                    let k = k as usize;
                    let r = r2.sqrt();
                    let a = adhesion_spline(r, support_radius);
                    if a > 0.0 {
                        // d = x_i − x_k: the force points along −x̂_ik, towards the grain.
                        acc -= d * (gamma[k] * soil.mass[k] * a / r);
                    }
                });
                acc * water.mass[i]
            })
            .collect();
        forces.soil.par_iter_mut().enumerate().for_each(|(k, fk)| {
            let vk = sphere_volume(soil.radius[k]);
            let mut acc = Vec3::zeros();
            water_grid.for_each_neighbor(&soil.position[k], support_radius, |j, _, r2| {
                let j = j as usize;
                let solid = f.water_solid_fraction[j];
                if solid > 0.0 {
                    acc -= on_water[j] * (vk * self.kernel.value(r2.sqrt()) / solid);
                }
            });
            *fk += acc;
        });
        forces.water.par_iter_mut().zip(&on_water).for_each(|(fw, a)| *fw += a);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use seepage::fixture::{Fixture, arb_mixture};

    fn table2(fx: &Fixture) -> Adhesion {
        AdhesionParams {
            beta_0: 1.0,
            beta_mc: 1.2,
            beta_sat: 0.3,
            optimum_saturation: 0.1,
        }
        .validate(&fx.water)
        .unwrap()
    }

    proptest! {
        /// Newton's third law (eq. 17 with the minus sign, ERRATA 22): the adhesion on the soil
        /// sums to minus the adhesion on the water, to round-off.
        #[test]
        fn third_law((wp, wv, sp, sv) in arb_mixture()) {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-3);
            let f = fx.forces_of(&table2(&fx), 1e-4);
            let sum = |v: &[Vec3]| v.iter().fold(Vec3::zeros(), |a, b| a + b);
            let scale: Real = f.water.iter().chain(&f.soil).map(|x| x.norm()).sum::<Real>() + 1e-300;
            prop_assert!((sum(&f.water) + sum(&f.soil)).norm() <= 1e-12 * scale);
            prop_assert!(f.water.iter().chain(&f.soil).all(|x| x.iter().all(|c| c.is_finite())));
        }
    }

    /// One water particle and one grain: the water is pulled towards the grain (attractive,
    /// ERRATA 20), the grain towards the water, only for h/2 < r ≤ h.
    #[test]
    fn attractive_and_only_in_the_spline_support() {
        let x = Vec3::new(0.005, 0.005, 0.005);
        let probe = Fixture::new(vec![x], vec![Vec3::zeros()], vec![x], vec![Vec3::zeros()], 1e-3);
        let support_radius = probe.water.kernel.support_radius();
        for q in [0.0, 0.3, 0.5, 0.6, 0.75, 0.9, 0.999, 1.2] {
            let xw = x + Vec3::new(q * support_radius, 0.0, 0.0);
            let fx = Fixture::new(vec![xw], vec![Vec3::zeros()], vec![x], vec![Vec3::zeros()], 1e-3);
            let f = fx.forces_of(&table2(&fx), 1e-4);
            if q > 0.5 && q < 1.0 {
                assert!(
                    f.water[0].x < 0.0,
                    "q = {q}: water pulled towards the grain, {:?}",
                    f.water[0]
                );
                assert!(f.soil[0].x > 0.0, "q = {q}: grain pulled towards the water");
                assert!((f.water[0] + f.soil[0]).norm() <= 1e-15 * f.water[0].norm());
            } else {
                assert_eq!(f.water[0], Vec3::zeros(), "q = {q}");
                assert_eq!(f.soil[0], Vec3::zeros(), "q = {q}");
            }
        }
    }

    #[test]
    fn coefficient_follows_the_saturation_curve_and_params_are_checked() {
        let probe = Fixture::new(
            vec![Vec3::zeros()],
            vec![Vec3::zeros()],
            vec![Vec3::zeros()],
            vec![Vec3::zeros()],
            1e-3,
        );
        let a = table2(&probe);
        assert_eq!(a.coefficient(0.0), 1.0);
        assert_eq!(a.coefficient(0.1), 1.2);
        assert!((a.coefficient(1.0) - 0.3).abs() < 1e-15);
        let bad = AdhesionParams {
            beta_0: -1.0,
            beta_mc: 0.0,
            beta_sat: 0.0,
            optimum_saturation: 0.1,
        };
        assert!(bad.validate(&probe.water).unwrap_err().to_string().contains("beta_0"));
    }
}
