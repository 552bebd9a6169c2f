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

    /// `w_ik = V_i W_ik / A_k`: the share of grain `k`'s drag taken by a water particle of mass
    /// `water_mass` (kg) at squared distance `r2` (m²), for the water fraction `A_k` around it.
    #[inline]
    fn share(&self, water_mass: Real, r2: Real, water_fraction: Real) -> Real {
        water_mass / self.rest_density * self.kernel.value(r2.sqrt()) / water_fraction
    }

    /// `β_k` of every grain and `Λ_i`, the total drag rate on every water particle (1/s), for
    /// the state of `ctx`.
    fn rates(&self, ctx: &StepContext<'_>) -> Result<(Vec<Real>, Vec<Real>), TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        let f = ctx.coupling()?;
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
        let water_rate: Vec<Real> = (0..water.len())
            .into_par_iter()
            .map(|i| {
                let mut rate = 0.0;
                soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, _, r2| {
                    let k = k as usize;
                    if beta[k] > 0.0 {
                        rate += beta[k] * self.share(water.mass[i], r2, f.soil_water_fraction[k]);
                    }
                });
                rate / water.mass[i]
            })
            .collect();
        Ok((beta, water_rate))
    }

    /// `λ_k = β_k / m_k + max_{i∈N(k)} Λ_i` of grain `k` (1/s): the rate its relative velocity
    /// relaxes at, counting the stiffest water particle it drags on.
    fn grain_rate(
        &self,
        ctx: &StepContext<'_>,
        k: usize,
        beta: &[Real],
        water_rate: &[Real],
    ) -> Result<Real, TermError> {
        let mut stiffest = 0.0;
        ctx.water_grid()?
            .for_each_neighbor(&ctx.state.soil.position[k], self.kernel.support_radius(), |i, _, _| {
                stiffest = Real::max(stiffest, water_rate[i as usize]);
            });
        Ok(beta[k] / ctx.state.soil.mass[k] + stiffest)
    }

    /// The drag on every grain and its reaction on every water particle for a step `dt` (s):
    /// `(on water, on soil)`, N.
    pub fn forces(&self, ctx: &StepContext<'_>, dt: Real) -> Result<(Vec<Vec3>, Vec<Vec3>), TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        if water.is_empty() || soil.is_empty() {
            return Ok((vec![Vec3::zeros(); water.len()], vec![Vec3::zeros(); soil.len()]));
        }
        let f = ctx.coupling()?;
        let soil_grid = ctx.soil_support_grid()?;
        let support_radius = self.kernel.support_radius();
        let (beta, water_rate) = self.rates(ctx)?;
        let on_soil: Vec<Vec3> = (0..soil.len())
            .into_par_iter()
            .map(|k| {
                if beta[k] == 0.0 {
                    return Ok(Vec3::zeros());
                }
                let rate = self.grain_rate(ctx, k, &beta, &water_rate)?;
                Ok(beta[k] * relaxation_factor(rate * dt) * (f.soil_mean_water_velocity[k] - soil.velocity[k]))
            })
            .collect::<Result<_, TermError>>()?;
        let on_water: Vec<Vec3> = (0..water.len())
            .into_par_iter()
            .map(|i| {
                let mut acc = Vec3::zeros();
                soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, _, r2| {
                    let k = k as usize;
                    if beta[k] > 0.0 {
                        acc -= on_soil[k] * self.share(water.mass[i], r2, f.soil_water_fraction[k]);
                    }
                });
                acc
            })
            .collect();
        Ok((on_water, on_soil))
    }

    /// The drag of one water step as a [`Relaxation`] over soil sub-steps, from the state of
    /// `ctx` (the step's start): `β_k`, `λ_k`, `v̄_k` and the pair shares `w_ik` are held; in
    /// each sub-step the grain's drag is relaxed exactly (the factor `φ(λ_k Δt_s)`) towards the
    /// mean water velocity as changed by the reactions of the earlier sub-steps.
    pub fn relax(&self, ctx: &StepContext<'_>) -> Result<DragRelaxation, TermError> {
        let (water, soil) = (&ctx.state.water, &ctx.state.soil);
        let mut relax = DragRelaxation {
            water_mass: water.mass.clone(),
            water_velocity_change: vec![Vec3::zeros(); water.len()],
            ..DragRelaxation::default()
        };
        if water.is_empty() || soil.is_empty() {
            relax.grain_pairs = PairLists::empty(soil.len());
            relax.water_pairs = PairLists::empty(water.len());
            relax.beta = vec![0.0; soil.len()];
            relax.rate = vec![0.0; soil.len()];
            relax.mean_water_velocity = vec![Vec3::zeros(); soil.len()];
            relax.drag = vec![Vec3::zeros(); soil.len()];
            return Ok(relax);
        }
        let f = ctx.coupling()?;
        let (water_grid, soil_grid) = (ctx.water_grid()?, ctx.soil_support_grid()?);
        let support_radius = self.kernel.support_radius();
        let (beta, water_rate) = self.rates(ctx)?;
        relax.rate = (0..soil.len())
            .into_par_iter()
            .map(|k| {
                if beta[k] == 0.0 {
                    Ok(0.0)
                } else {
                    self.grain_rate(ctx, k, &beta, &water_rate)
                }
            })
            .collect::<Result<_, TermError>>()?;
        relax.grain_pairs = PairLists::build(soil.len(), |k, out| {
            if beta[k] > 0.0 {
                water_grid.for_each_neighbor(&soil.position[k], support_radius, |i, _, r2| {
                    let i = i as usize;
                    out.push((i as u32, self.share(water.mass[i], r2, f.soil_water_fraction[k])));
                });
            }
        });
        relax.water_pairs = PairLists::build(water.len(), |i, out| {
            soil_grid.for_each_neighbor(&water.position[i], support_radius, |k, _, r2| {
                let k = k as usize;
                if beta[k] > 0.0 {
                    out.push((k as u32, self.share(water.mass[i], r2, f.soil_water_fraction[k])));
                }
            });
        });
        relax.mean_water_velocity = f.soil_mean_water_velocity.clone();
        relax.drag = vec![Vec3::zeros(); soil.len()];
        relax.beta = beta;
        Ok(relax)
    }
}

/// Lists of `(index, share)` pairs, one list per particle, in one buffer (CSR).
#[derive(Debug, Clone, Default, PartialEq)]
struct PairLists {
    /// The pairs of particle `p` are `pairs[offsets[p]..offsets[p + 1]]`.
    offsets: Vec<usize>,
    pairs: Vec<(u32, Real)>,
}

impl PairLists {
    fn empty(n: usize) -> Self {
        PairLists {
            offsets: vec![0; n + 1],
            pairs: Vec::new(),
        }
    }

    /// The lists of `n` particles, `fill(p, out)` pushing the pairs of particle `p`.
    fn build(n: usize, fill: impl Fn(usize, &mut Vec<(u32, Real)>) + Sync) -> Self {
        let lists: Vec<Vec<(u32, Real)>> = (0..n)
            .into_par_iter()
            .map(|p| {
                let mut out = Vec::new();
                fill(p, &mut out);
                out
            })
            .collect();
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0);
        for l in &lists {
            offsets.push(offsets.last().copied().unwrap_or(0) + l.len());
        }
        PairLists {
            offsets,
            pairs: lists.concat(),
        }
    }

    fn of(&self, p: usize) -> &[(u32, Real)] {
        &self.pairs[self.offsets[p]..self.offsets[p + 1]]
    }
}

/// The seepage drag of one water step relaxed over the soil's sub-steps ([`Drag::relax`]).
///
/// In a sub-step of `Δt_s` the drag on grain `k` is `β_k φ(λ_k Δt_s) (v̄_k + Σ_i w_ik δv_i − v_k)`
/// (the step's exact relaxation, [`relaxation_factor`], over the sub-step), where `δv_i` is the
/// velocity change the reactions of the earlier sub-steps gave water particle `i`:
/// `δv_i ← δv_i − Δt_s Σ_k w_ik F_k / m_i` (eq. 13). With one sub-step this is
/// [`Drag::forces`]; with more, the water's reaction over the water step `Δt_w` is
/// `m_i δv_i / Δt_w`, so `Σ_i m_i δv_i = −Σ_sub-steps Δt_s Σ_k F_k`: the momentum is exchanged.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DragRelaxation {
    /// `β_k`, N s/m.
    beta: Vec<Real>,
    /// `λ_k`, 1/s.
    rate: Vec<Real>,
    /// `v̄_k` at the step's start, m/s.
    mean_water_velocity: Vec<Vec3>,
    /// Per grain: the water particles `i` around it with `w_ik`.
    grain_pairs: PairLists,
    /// Per water particle: the grains `k` it shares the drag of, with `w_ik`.
    water_pairs: PairLists,
    /// `m_i`, kg.
    water_mass: Vec<Real>,
    /// `δv_i`, m/s.
    water_velocity_change: Vec<Vec3>,
    /// The drag on each grain in the last sub-step, N.
    drag: Vec<Vec3>,
}

impl loam_base::Relaxation for DragRelaxation {
    fn sub_step(&mut self, soil_velocity: &[Vec3], dt: Real, on_soil: &mut [Vec3]) {
        let (beta, rate, mean) = (&self.beta, &self.rate, &self.mean_water_velocity);
        let (grain_pairs, dv) = (&self.grain_pairs, &self.water_velocity_change);
        self.drag.par_iter_mut().enumerate().for_each(|(k, d)| {
            *d = if beta[k] == 0.0 {
                Vec3::zeros()
            } else {
                let water_velocity = grain_pairs
                    .of(k)
                    .iter()
                    .fold(mean[k], |v, &(i, w)| v + dv[i as usize] * w);
                beta[k] * relaxation_factor(rate[k] * dt) * (water_velocity - soil_velocity[k])
            };
        });
        on_soil.par_iter_mut().zip(&self.drag).for_each(|(f, d)| *f += d);
        let (water_pairs, drag, mass) = (&self.water_pairs, &self.drag, &self.water_mass);
        self.water_velocity_change
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, dv)| {
                let reaction = water_pairs
                    .of(i)
                    .iter()
                    .fold(Vec3::zeros(), |a, &(k, w)| a - drag[k as usize] * w);
                *dv += reaction * (dt / mass[i]);
            });
    }

    fn water_reaction(&self, dt: Real, on_water: &mut [Vec3]) {
        let mass = &self.water_mass;
        on_water
            .par_iter_mut()
            .zip(&self.water_velocity_change)
            .enumerate()
            .for_each(|(i, (f, dv))| *f += dv * (mass[i] / dt));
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

    fn relaxation(&self, ctx: &StepContext<'_>) -> Option<Result<Box<dyn loam_base::Relaxation>, TermError>> {
        Some(self.relax(ctx).map(|r| Box::new(r) as Box<dyn loam_base::Relaxation>))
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

        /// One sub-step of the drag's relaxation is the drag of the step ([`Drag::forces`]), on
        /// the grains and, through `water_reaction`, on the water.
        #[test]
        fn one_relaxation_substep_is_the_drag((wp, wv, sp, sv) in arb_mixture(), cd in 1e-3..1.0f64, dt in 1e-6..1e-2f64) {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-4);
            let term = drag(cd);
            let (on_water, on_soil) = term.forces(&fx.ctx(), dt).unwrap();
            let mut relax = term.relax(&fx.ctx()).unwrap();
            let mut soil = vec![Vec3::zeros(); on_soil.len()];
            loam_base::Relaxation::sub_step(&mut relax, &fx.state.soil.velocity, dt, &mut soil);
            let mut water = vec![Vec3::zeros(); on_water.len()];
            loam_base::Relaxation::water_reaction(&relax, dt, &mut water);
            let tol = 1e-12 * (scale(&on_water) + scale(&on_soil));
            for (a, b) in soil.iter().zip(&on_soil).chain(water.iter().zip(&on_water)) {
                prop_assert!((a - b).norm() <= tol, "{a:?} vs {b:?}");
            }
        }

        /// Over any number of sub-steps, with the grains moving under the drag alone, the
        /// momentum the grains gain is the momentum the water loses (to round-off), and the
        /// relative motion is damped, not reversed into growth: the kinetic energy of grains
        /// and water does not increase.
        #[test]
        fn relaxation_substeps_exchange_momentum(
            (wp, wv, sp, sv) in arb_mixture(),
            cd in 1e-3..1.0f64,
            dt in 1e-5..1e-2f64,
            substeps in 1usize..40,
        ) {
            let fx = Fixture::new(wp, wv, sp, sv, 1e-4);
            let mut relax = drag(cd).relax(&fx.ctx()).unwrap();
            let (water, soil) = (&fx.state.water, &fx.state.soil);
            let mut v = soil.velocity.clone();
            let h = dt / substeps as Real;
            let mut impulse = Vec3::zeros();
            for _ in 0..substeps {
                let mut f = vec![Vec3::zeros(); v.len()];
                loam_base::Relaxation::sub_step(&mut relax, &v, h, &mut f);
                for k in 0..v.len() {
                    v[k] += f[k] * (h / soil.mass[k]);
                    impulse += f[k] * h;
                }
            }
            let mut on_water = vec![Vec3::zeros(); water.len()];
            loam_base::Relaxation::water_reaction(&relax, dt, &mut on_water);
            let water_impulse = sum(&on_water) * dt;
            let size = impulse.norm() + water_impulse.norm() + 1e-300;
            prop_assert!((impulse + water_impulse).norm() <= 1e-11 * size.max(scale(&on_water) * dt), "{impulse:?} vs {water_impulse:?}");
            let energy = |sv: &[Vec3], wv: &dyn Fn(usize) -> Vec3| {
                (0..sv.len()).map(|k| 0.5 * soil.mass[k] * sv[k].norm_squared()).sum::<Real>()
                    + (0..water.len()).map(|i| 0.5 * water.mass[i] * wv(i).norm_squared()).sum::<Real>()
            };
            let before = energy(&soil.velocity, &|i| water.velocity[i]);
            let after = energy(&v, &|i| water.velocity[i] + on_water[i] * (dt / water.mass[i]));
            prop_assert!(after <= before * (1.0 + 1e-9) + 1e-300, "kinetic energy {before} -> {after}");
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
