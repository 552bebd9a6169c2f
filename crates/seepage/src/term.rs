//! The seepage terms `"seepage.drag"` and `"seepage.buoyancy"` (paper eq. 12–15).

use crate::formulas::{STANDARD_GRAVITY, drag_coefficient, grain_volume, relaxation_factor};
use loam_base::term::Needs;
use loam_base::{Forces, ParamError, Real, StepContext, Term, TermError, TermId, Vec3};
use rayon::prelude::*;
use sph_core::{CubicSpline, Water};

/// Parameters of `"seepage.drag"`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DragParams {
    /// The paper's drag coefficient `C_d`, m/s (it replaces the Kozeny–Carman constant of eq. 8;
    /// Table 2: 0.015–0.1). Low `C_d`: strong drag, water hardly seeps; high `C_d`: weak drag.
    pub drag_coefficient: Real,
    /// `C_d` of particular soil bodies, by body name (paper Table 2, Example 5: one value per
    /// dam); the other bodies use `drag_coefficient`.
    #[serde(default)]
    pub by_body: std::collections::BTreeMap<String, Real>,
}

/// `"seepage.drag"`: the linear seepage drag between each grain and the water around it.
///
/// On grain `k` (eq. 12 × `V_k`, sign of eq. 8; ERRATA 13): `F_k = β_k (v̄_k − v_k)` with
/// `β_k = s_k V_k γ_w (1 − n_k)² / (C_d n_k)`, `γ_w = ρ_0 g_n`, where `s_k` is the grain's
/// wetted fraction, its saturation now (`CouplingFields::soil_wetted_fraction`, 1 inside
/// saturated soil). The paper applies the full drag to a grain with a single water particle in
/// its support; with the wetted fraction each water particle feels the drag of the grains around
/// it whether they are inside the water body or at its edge, so a water body among grains gets
/// the bulk drag (`seepage_darcy_column`: without it the grains along the walls and ends of the
/// column added 34–70 % to the drag). On water `i` (eq. 13 with the minus
/// sign, ERRATA 14): `F_i = −Σ_k F_k V_i W_ik / Σ_j V_j W_kj`, so `Σ_i F_i = −Σ_k F_k` (the
/// weights of each grain sum to one). A grain without water neighbours feels no drag.
///
/// **Stiffness (ERRATA 16).** `β_k` grows without bound as `n → 0`; the explicit drag diverges
/// once `Δt λ > 2`. The drag is therefore added after the step is chosen
/// ([`Term::accumulate_implicit`]) with `β_k` scaled by the exact exponential-relaxation factor
/// `φ(λ_k Δt) = (1 − e^{−λ_k Δt})/(λ_k Δt)`, where `λ_k = β_k / m_k + max_{i∈N(k)} Λ_i` and
/// `Λ_i = Σ_k β_k w_ik / m_i` is the total drag rate on water particle `i`. Each particle's
/// velocity change from the drag is then at most its relative velocity (factor `1 − e^{−λΔt}` < 1)
/// whatever `n` is; for `λ Δt ≪ 1`, `φ = 1` and the drag is the explicit eq. 12. The scaling is
/// the same on both sides of every pair, so Newton's third law still holds to round-off.
#[derive(Debug, Clone, PartialEq)]
pub struct Drag {
    kernel: CubicSpline,
    rest_density: Real,
    unit_weight: Real,
    drag_coefficient: Real,
    by_body: std::collections::BTreeMap<String, Real>,
    /// `C_d` of each grain when bodies have their own (empty: all `drag_coefficient`).
    per_grain: Vec<Real>,
}

impl DragParams {
    /// Checks the parameters against the water material.
    pub fn validate(&self, water: &Water) -> Result<Drag, ParamError> {
        let cd = ParamError::positive("drag_coefficient", self.drag_coefficient)?;
        for v in self.by_body.values() {
            ParamError::positive("by_body", *v)?;
        }
        Ok(Drag {
            kernel: water.kernel,
            rest_density: water.rest_density,
            unit_weight: water.rest_density * STANDARD_GRAVITY,
            drag_coefficient: cd,
            by_body: self.by_body.clone(),
            per_grain: Vec::new(),
        })
    }
}

impl Drag {
    /// Stable id in scene files.
    pub const ID: TermId = "seepage.drag";

    /// `C_d` of grain `k` (m/s): its body's own, or the term's.
    pub fn grain_drag_coefficient(&self, k: usize) -> Real {
        self.per_grain.get(k).copied().unwrap_or(self.drag_coefficient)
    }

    /// `γ_w = ρ_0 g_n`, the unit weight of water in eq. 12, N/m³.
    pub fn unit_weight(&self) -> Real {
        self.unit_weight
    }

    /// `β_k` of grain `k` (N s/m): eq. 12 × `V_k`, times the grain's wetted fraction (its
    /// saturation now); 0 for a dry grain.
    fn grain_beta(&self, k: usize, radius: Real, porosity: Real, water_fraction: Real, wetted: Real) -> Real {
        if water_fraction > 0.0 {
            let cd = self.grain_drag_coefficient(k);
            wetted * drag_coefficient(grain_volume(radius), porosity, self.unit_weight, cd)
        } else {
            0.0
        }
    }

    /// The drag on every grain and its reaction on every water particle for a step `dt` (s):
    /// `(on water, on soil)`, N.
    pub fn forces(&self, ctx: &StepContext<'_>, dt: Real) -> Result<(Vec<Vec3>, Vec<Vec3>), TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        if water.is_empty() || soil.is_empty() {
            return Ok((vec![Vec3::zeros(); water.len()], vec![Vec3::zeros(); soil.len()]));
        }
        let f = ctx.coupling()?;
        let water_grid = ctx.water_grid()?;
        let soil_grid = ctx.soil_support_grid()?;
        let support_radius = self.kernel.support_radius();
        let beta: Vec<Real> = (0..soil.len())
            .into_par_iter()
            .map(|k| {
                self.grain_beta(
                    k,
                    soil.radius[k],
                    f.soil_porosity[k],
                    f.soil_water_fraction[k],
                    f.soil_wetted_fraction[k],
                )
            })
            .collect();
        // w_ik = V_i W_ik / A_k, the share of grain k's drag taken by water particle i.
        let share = |i: usize, k: usize, r2: Real| {
            water.mass[i] / self.rest_density * self.kernel.value(r2.sqrt()) / f.soil_water_fraction[k]
        };
        // Λ_i: the total drag rate on water particle i (1/s).
        let water_rate: Vec<Real> = (0..water.len())
            .into_par_iter()
            .map(|i| {
                let mut rate = 0.0;
                soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, _, r2| {
                    let k = k as usize;
                    if beta[k] > 0.0 {
                        rate += beta[k] * share(i, k, r2);
                    }
                });
                rate / water.mass[i]
            })
            .collect();
        let on_soil: Vec<Vec3> = (0..soil.len())
            .into_par_iter()
            .map(|k| {
                if beta[k] == 0.0 {
                    return Vec3::zeros();
                }
                let mut stiffest = 0.0;
                water_grid.for_each_neighbor(&soil.position[k], support_radius, |i, _, _| {
                    stiffest = Real::max(stiffest, water_rate[i as usize]);
                });
                let rate = beta[k] / soil.mass[k] + stiffest;
                beta[k] * relaxation_factor(rate * dt) * (f.soil_mean_water_velocity[k] - soil.velocity[k])
            })
            .collect();
        let on_water: Vec<Vec3> = (0..water.len())
            .into_par_iter()
            .map(|i| {
                let mut acc = Vec3::zeros();
                soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, _, r2| {
                    let k = k as usize;
                    if beta[k] > 0.0 {
                        acc -= on_soil[k] * share(i, k, r2);
                    }
                });
                acc
            })
            .collect();
        Ok((on_water, on_soil))
    }
}

impl Term for Drag {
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

    fn accumulate(&self, _ctx: &StepContext<'_>, _forces: &mut Forces) -> Result<(), TermError> {
        Ok(())
    }

    fn bind_soil_bodies(&mut self, bodies: &[loam_base::SoilBody]) -> Result<(), ParamError> {
        if self.by_body.is_empty() {
            return Ok(());
        }
        if let Some(name) = self.by_body.keys().find(|n| !bodies.iter().any(|b| &b.name == *n)) {
            return Err(ParamError::Inconsistent(format!(
                "`by_body` names `{name}`, which is not a soil body of the scene; soil bodies: {}",
                bodies.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        let total = bodies.iter().map(|b| b.first + b.count).max().unwrap_or(0);
        self.per_grain = vec![self.drag_coefficient; total];
        for b in bodies {
            if let Some(cd) = self.by_body.get(&b.name) {
                self.per_grain[b.first..b.first + b.count].fill(*cd);
            }
        }
        Ok(())
    }

    fn accumulate_implicit(
        &self,
        ctx: &StepContext<'_>,
        dt: Real,
        forces: &mut Forces,
    ) -> Option<Result<(), TermError>> {
        Some(self.forces(ctx, dt).map(|(on_water, on_soil)| {
            forces.water.par_iter_mut().zip(&on_water).for_each(|(f, d)| *f += d);
            forces.soil.par_iter_mut().zip(&on_soil).for_each(|(f, d)| *f += d);
        }))
    }
}

/// Parameters of `"seepage.buoyancy"` (none yet; the table keeps scene files uniform).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuoyancyParams {}

/// `"seepage.buoyancy"`: the pressure of the water on the grains (paper eq. 14–15).
///
/// On grain `k`: `F_k = −s_k V_k ∇p(x_k)` (eq. 14 with `s_k` the grain's wetted fraction, 1 in
/// the water: without it every grain in the support of the last water particle at a wetting
/// front would load that particle with a full buoyancy reaction), where `∇p(x_k)` is the Shepard average over the
/// water around the grain of each water particle's SPH pressure gradient — the very gradient
/// the water's momentum sees, `(∇p)_j = ρ_j Σ_i m_i (p_j/ρ_j² + p_i/ρ_i²) ∇W_ji` plus the Akinci
/// boundary part. In still water each particle's pressure force balances its weight, so a grain
/// feels exactly `ρ_0 g V_k` (Archimedes, `seepage_archimedes`); the printed eq. 14 (a kernel
/// sum of `p_j` itself) is off by a large fraction at a few supports' depth, and even the
/// difference form `Σ_j V_j (p_j − p̄_k) ∇W` by 8–12 % in settled, disordered water.
///
/// On water `j` (eq. 15 as the reaction of eq. 14, ERRATA 18): `F_j = −Σ_k F_k V_j W_jk / Σ_i V_i W_ki`,
/// the grain's force shared out with weights that sum to one, so `Σ_j F_j = −Σ_k F_k` (for a
/// smooth pressure, `V_j (1 − n_j) ∇p`).
///
/// With the default superficial pore model the water overlaps the grains at its free-water
/// density, so the term also removes the weight of the grain share of each water particle,
/// `+m_j (1 − n_j) (−g)` (an external force, not a pair force). Per volume the water then feels
/// `−∇p + (1 − n)∇p + n ρ_0 g = n (ρ_0 g − ∇p)`: a saturated bed at rest is hydrostatic
/// (`seepage_saturated_bed_at_rest`).
#[derive(Debug, Clone, PartialEq)]
pub struct Buoyancy {
    kernel: CubicSpline,
    rest_density: Real,
}

impl BuoyancyParams {
    /// Builds the term for the water material.
    pub fn validate(&self, water: &Water) -> Result<Buoyancy, ParamError> {
        Ok(Buoyancy {
            kernel: water.kernel,
            rest_density: water.rest_density,
        })
    }
}

impl Buoyancy {
    /// Stable id in scene files.
    pub const ID: TermId = "seepage.buoyancy";
}

impl Term for Buoyancy {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            water_neighbors: true,
            boundary_neighbors: true,
            fluid_density: true,
            coupling: true,
            ..Needs::NONE
        }
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        if water.is_empty() || soil.is_empty() {
            return Ok(());
        }
        let fluid = ctx.fluid_fields()?;
        let coupling = ctx.coupling()?;
        let water_grid = ctx.water_grid()?;
        let soil_grid = ctx.soil_support_grid()?;
        let walls = if ctx.state.boundary.is_empty() {
            None
        } else {
            Some((&ctx.state.boundary, ctx.boundary_grid()?))
        };
        let support_radius = self.kernel.support_radius();
        let (rho, p) = (&fluid.density, &fluid.pressure);
        // (∇p)_j of every water particle that has grains around it (Pa/m).
        let gradient: Vec<Vec3> = (0..water.len())
            .into_par_iter()
            .map(|j| {
                if coupling.water_solid_fraction[j] <= 0.0 {
                    return Vec3::zeros();
                }
                let xj = &water.position[j];
                let pj = p[j] / (rho[j] * rho[j]);
                let mut acc = Vec3::zeros();
                water_grid.for_each_neighbor(xj, support_radius, |i, d, r2| {
                    let i = i as usize;
                    if r2 > 0.0 {
                        acc += self.kernel.gradient(&d, r2) * (water.mass[i] * (pj + p[i] / (rho[i] * rho[i])));
                    }
                });
                if let Some((b, grid)) = walls {
                    grid.for_each_neighbor(xj, support_radius, |w, d, r2| {
                        acc += self.kernel.gradient(&d, r2) * (self.rest_density * b.volume[w as usize] * pj);
                    });
                }
                acc * rho[j]
            })
            .collect();
        // F_k = −s_k V_k ∇p(x_k) (s_k the wetted fraction: a grain half in the water feels half
        // the buoyancy) and the normaliser Σ_i V_i W_ki of its reaction.
        let per_grain: Vec<(Vec3, Real)> = (0..soil.len())
            .into_par_iter()
            .map(|k| {
                let (mut g, mut w, mut cap) = (Vec3::zeros(), 0.0, 0.0);
                water_grid.for_each_neighbor(&soil.position[k], support_radius, |j, _, r2| {
                    let j = j as usize;
                    let wk = water.mass[j] / rho[j] * self.kernel.value(r2.sqrt());
                    g += gradient[j] * wk;
                    w += wk;
                    // Where overlapping grains sum to a solid fraction above 1 − n_min, their
                    // buoyancy is scaled down so that the reaction on the water stays that of
                    // the clamped solid fraction (otherwise it exceeds the water's own pressure
                    // force and the water runs away).
                    let phi = coupling.water_solid_fraction[j];
                    cap += wk
                        * if phi > 0.0 {
                            ((1.0 - coupling.water_porosity[j]) / phi).min(1.0)
                        } else {
                            1.0
                        };
                });
                if w > 0.0 {
                    let scale = grain_volume(soil.radius[k]) * coupling.soil_wetted_fraction[k] * (cap / w);
                    (-(g / w) * scale, w)
                } else {
                    (Vec3::zeros(), 0.0)
                }
            })
            .collect();
        forces
            .soil
            .par_iter_mut()
            .zip(&per_grain)
            .for_each(|(f, (fk, _))| *f += fk);
        let displaced = &coupling.water_displaced_fraction;
        forces.water.par_iter_mut().enumerate().for_each(|(j, f)| {
            let vj = water.mass[j] / rho[j];
            let mut acc = Vec3::zeros();
            soil_grid.for_each_neighbor(&water.position[j], support_radius, |k, _, r2| {
                let (fk, norm) = &per_grain[k as usize];
                if *norm > 0.0 {
                    acc -= fk * (vj * self.kernel.value(r2.sqrt()) / norm);
                }
            });
            // Superficial pore model: the grain share of the particle weighs nothing.
            if let Some(phi) = displaced.get(j) {
                acc -= ctx.gravity * (water.mass[j] * phi);
            }
            *f += acc;
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{Fixture, arb_mixture};
    use proptest::prelude::*;
    use sph_core::WaterParams;

    fn sum(v: &[Vec3]) -> Vec3 {
        v.iter().fold(Vec3::zeros(), |a, b| a + b)
    }

    fn scale(v: &[Vec3]) -> Real {
        v.iter().map(|x| x.norm()).sum::<Real>().max(1e-300)
    }

    fn drag(cd: Real) -> Drag {
        DragParams {
            drag_coefficient: cd,
            by_body: Default::default(),
        }
        .validate(&WaterParams::new(0.001, 20.0).validate().unwrap())
        .unwrap()
    }

    proptest! {
        /// Newton's third law (ERRATA 14): the drag on the water sums to minus the drag on the
        /// soil, to round-off, whatever the step (stiff or not).
        #[test]
        fn drag_third_law((wp, wv, sp, sv) in arb_mixture(), cd in 1e-3..1.0f64, dt in 1e-6..1e-2f64) {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-4);
            let f = fx.forces_of(&drag(cd), dt);
            let (w, s) = (sum(&f.water), sum(&f.soil));
            prop_assert!((w + s).norm() <= 1e-12 * (scale(&f.water) + scale(&f.soil)), "{w:?} vs {s:?}");
            prop_assert!(f.water.iter().chain(&f.soil).all(|x| x.iter().all(|c| c.is_finite())));
        }

        /// The drag on a grain points along v̄_k − v_k (opposes the relative motion) and
        /// vanishes when grain and water move together.
        #[test]
        fn drag_opposes_relative_motion((wp, _wv, sp, sv) in arb_mixture(), u in (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)) {
            let u = Vec3::new(u.0, u.1, u.2);
            let n = wp.len();
            let fx = Fixture::new(wp.clone(), vec![u; n], sp.clone(), sv, 1e-3);
            let f = fx.forces_of(&drag(0.05), 1e-4);
            for k in 0..sp.len() {
                let rel = fx.coupling.soil_mean_water_velocity[k] - fx.state.soil.velocity[k];
                prop_assert!(f.soil[k].dot(&rel) >= 0.0);
                prop_assert!(f.soil[k].cross(&rel).norm() <= 1e-9 * f.soil[k].norm() * rel.norm() + 1e-300);
            }
            // Everything moving together: no drag at all.
            let ns = sp.len();
            let fx = Fixture::new(wp, vec![u; n], sp, vec![u; ns], 1e-3);
            let f = fx.forces_of(&drag(0.05), 1e-4);
            prop_assert!(f.soil.iter().chain(&f.water).all(|x| x.norm() <= 1e-12 * u.norm().max(1.0)));
        }

        /// Buoyancy pair forces are exactly opposite: the sums cancel to round-off, once the
        /// external weight correction of the superficial pore model (`−g m_j (1 − n_j)` on each
        /// water particle) is taken out.
        #[test]
        fn buoyancy_third_law((wp, wv, sp, sv) in arb_mixture()) {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-3);
            let b = BuoyancyParams::default().validate(&fx.water).unwrap();
            let f = fx.forces_of(&b, 1e-4);
            let g = fx.ctx().gravity;
            let external = fx.coupling.water_displaced_fraction.iter().zip(&fx.state.water.mass)
                .fold(Vec3::zeros(), |a, (phi, m)| a - g * (m * phi));
            let (w, s) = (sum(&f.water) - external, sum(&f.soil));
            prop_assert!((w + s).norm() <= 1e-12 * (scale(&f.water) + scale(&f.soil)), "{w:?} vs {s:?}");
        }

        /// The coupling fields stay in range for any arrangement.
        #[test]
        fn fields_in_range((wp, wv, sp, sv) in arb_mixture(), nmin in 1e-6..0.3f64) {
            let fx = Fixture::new(wp, wv, sp, sv, nmin);
            let c = &fx.coupling;
            prop_assert!(c.water_porosity.iter().chain(&c.soil_porosity).all(|n| (nmin..=1.0).contains(n)));
            prop_assert!(c.soil_saturation.iter().all(|s| (0.0..=1.0).contains(s)));
            prop_assert!(c.soil_mean_water_velocity.iter().all(|v| v.iter().all(|x| x.is_finite())));
        }
    }

    /// Per-body drag coefficients: unknown body names are errors that list the bodies; the
    /// named body's grains get its C_d (a tight body drags harder), the others the default.
    #[test]
    fn per_body_drag_coefficients() {
        let water = WaterParams::new(0.001, 20.0).validate().unwrap();
        let bodies = [
            loam_base::SoilBody {
                name: "left".into(),
                first: 0,
                count: 1,
            },
            loam_base::SoilBody {
                name: "right".into(),
                first: 1,
                count: 1,
            },
        ];
        let params = |name: &str| DragParams {
            drag_coefficient: 0.05,
            by_body: [(name.to_owned(), 0.01)].into(),
        };
        let mut bad = params("middle").validate(&water).unwrap();
        let e = bad.bind_soil_bodies(&bodies).unwrap_err().to_string();
        assert!(e.contains("`middle`") && e.contains("left, right"), "{e}");
        let mut d = params("right").validate(&water).unwrap();
        d.bind_soil_bodies(&bodies).unwrap();
        // Two grains side by side in the same moving water: the `right` one (C_d = 0.01) feels
        // five times the drag of the `left` one (0.05), up to their slightly different porosity.
        let x = Vec3::new(0.005, 0.005, 0.005);
        let wp: Vec<Vec3> = (0..27)
            .map(|q| x + Vec3::new((q % 3) as Real, ((q / 3) % 3) as Real, (q / 9) as Real) * 0.002)
            .collect();
        let sp = vec![x + Vec3::new(0.001, 0.002, 0.002), x + Vec3::new(0.003, 0.002, 0.002)];
        let fx = Fixture::new(wp, vec![Vec3::new(0.1, 0.0, 0.0); 27], sp, vec![Vec3::zeros(); 2], 1e-3);
        let f = fx.forces_of(&d, 1e-7);
        let ratio = f.soil[1].x / f.soil[0].x;
        assert!((ratio - 5.0).abs() < 0.5, "drag ratio {ratio}");
    }

    /// Isolated particles, coincident particles, n at its clamp and n = 1: finite everything.
    #[test]
    fn degenerate_arrangements_are_finite() {
        let x = Vec3::new(0.005, 0.005, 0.005);
        let far = Vec3::new(1.0, 1.0, 1.0);
        let v = Vec3::new(0.1, 0.0, 0.0);
        let cases = [
            // a lone grain (dry) and a lone water particle far away: nothing acts
            (vec![far], vec![v], vec![x], vec![Vec3::zeros()]),
            // coincident water particle and grain
            (vec![x], vec![v], vec![x], vec![Vec3::zeros()]),
            // 30 grains on one spot with one water particle: n clamped at n_min
            (vec![x], vec![v], vec![x; 30], vec![Vec3::zeros(); 30]),
        ];
        for (i, (wp, wv, sp, sv)) in cases.into_iter().enumerate() {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-4);
            for term in [
                &drag(0.02) as &dyn Term,
                &BuoyancyParams::default().validate(&fx.water).unwrap(),
            ] {
                let f = fx.forces_of(term, 1e-3);
                assert!(
                    f.water.iter().chain(&f.soil).all(|x| x.iter().all(|c| c.is_finite())),
                    "case {i}, {}",
                    term.id()
                );
            }
            if i == 0 {
                let f = fx.forces_of(&drag(0.02), 1e-3);
                assert_eq!(f.soil[0], Vec3::zeros(), "a dry grain feels no drag");
                assert_eq!(fx.coupling.soil_saturation[0], 0.0);
                assert_eq!(fx.coupling.water_porosity[0], 1.0, "n = 1 away from soil");
            }
            if i == 2 {
                assert_eq!(fx.coupling.water_porosity[0], 1e-4, "clamped at n_min");
            }
        }
    }

    /// ERRATA 16: at n = 1e-4 the drag rate is ~10⁹ 1/s; one relaxed step removes at most the
    /// relative velocity of the grain and of the water (no overshoot, no sign flip).
    #[test]
    fn stiff_drag_at_tiny_porosity_does_not_overshoot() {
        let x = Vec3::new(0.005, 0.005, 0.005);
        let u = Vec3::new(0.3, 0.0, 0.0);
        // Twenty grains stacked around one point and a few water particles: n → n_min = 1e-4.
        let sp: Vec<Vec3> = (0..20).map(|k| x + Vec3::new(0.0, 0.0, 1e-5 * k as Real)).collect();
        let wp: Vec<Vec3> = (0..4).map(|k| x + Vec3::new(1e-4 * k as Real, 0.0, 0.0)).collect();
        let fx = Fixture::new(wp, vec![u; 4], sp, vec![Vec3::zeros(); 20], 1e-4);
        assert!(
            fx.coupling.soil_porosity.iter().all(|&n| (n - 1e-4).abs() < 1e-12),
            "{:?}",
            fx.coupling.soil_porosity
        );
        let d = drag(0.01);
        for dt in [1e-6, 1e-4, 1e-2] {
            let f = fx.forces_of(&d, dt);
            for k in 0..20 {
                // grain: Δv = F dt/m must not exceed the relative velocity u
                let dv = f.soil[k] * dt / fx.state.soil.mass[k];
                assert!(dv.x > 0.0 && dv.x <= u.x * (1.0 + 1e-12), "dt {dt}: grain Δv {dv:?}");
            }
            for i in 0..4 {
                let dv = f.water[i] * dt / fx.state.water.mass[i];
                assert!(dv.x < 0.0 && -dv.x <= u.x * (1.0 + 1e-12), "dt {dt}: water Δv {dv:?}");
            }
        }
    }
}

#[cfg(test)]
mod continuum_tests {
    use super::*;
    use crate::fixture::Fixture;

    /// A grain lattice (spacing 2.1 r) overlapped by water at its free-water spacing (the
    /// superficial pore model) with a prescribed hydrostatic pressure `p = ρ g (H − z)`: in the
    /// bulk each grain feels `ρ g V_k` upwards (Archimedes) and the water's net coupling force
    /// (reaction `−V_j (1 − n) ρ g` plus the weight correction `+m_j (1 − n) g`) vanishes.
    #[test]
    fn bulk_buoyancy_in_a_prescribed_hydrostatic_field() {
        let r = 0.001;
        let gs = 2.1 * r;
        let ws = 2.0 * r;
        let side = 0.03;
        let lattice = |s: Real| {
            let m = (side / s) as usize;
            let mut v = Vec::new();
            for k in 0..m {
                for j in 0..m {
                    for i in 0..m {
                        v.push(Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * s);
                    }
                }
            }
            v
        };
        let (wp, sp) = (lattice(ws), lattice(gs));
        let (nw, ns) = (wp.len(), sp.len());
        let mut fx = Fixture::new(wp, vec![Vec3::zeros(); nw], sp, vec![Vec3::zeros(); ns], 1e-3);
        let rho_g = 1000.0 * 9.81;
        fx.fluid.density = vec![1000.0; nw];
        fx.fluid.pressure = fx.state.water.position.iter().map(|x| rho_g * (side - x.z)).collect();
        let b = BuoyancyParams::default().validate(&fx.water).unwrap();
        let f = fx.forces_of(&b, 1e-4);
        let support_radius = fx.water.kernel.support_radius();
        let inside = |x: &Vec3| (0..3).all(|a| x[a] > 1.5 * support_radius && x[a] < side - 1.5 * support_radius);
        let (mut gs_sum, mut gn) = (0.0, 0);
        for (x, fk) in fx.state.soil.position.iter().zip(&f.soil) {
            if inside(x) {
                gs_sum += fk.z / (rho_g * loam_base::sphere_volume(r));
                gn += 1;
            }
        }
        let (mut ws_sum, mut wn) = (0.0, 0);
        let weight_share = fx.state.water.mass[0] * (1.0 - fx.coupling.water_porosity[nw / 2]) * 9.81;
        for (x, fw) in fx.state.water.position.iter().zip(&f.water) {
            if inside(x) {
                ws_sum += fw.z / weight_share;
                wn += 1;
            }
        }
        let (grain, water) = (gs_sum / gn as Real, ws_sum / wn as Real);
        // The SPH gradient of a linear field on this lattice (support 2Δx) is 2 % high.
        assert!((grain - 1.0).abs() < 0.03, "grain buoyancy / Archimedes = {grain}");
        assert!(water.abs() < 0.05, "net water force / grain-share weight = {water}");
    }
}
