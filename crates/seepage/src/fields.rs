//! The coupling pre-pass: porosities, the mean water velocity around each grain and the
//! saturation (paper eq. 9–11, ERRATA 8 and 15), computed once per step for every coupling term.

use crate::formulas::{grain_volume, porosity, saturation};
use loam_base::term::CouplingFields;
use loam_base::{NeighborGrid, ParamError, Real, State, Vec3};
use rayon::prelude::*;
use sph_core::CubicSpline;

/// `[coupling]` in scene files: how the water–soil coupling fields are computed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingParams {
    /// Lower clamp `n_min` of the porosity (ERRATA 15), in (0, 1). The stiff drag stays stable
    /// at any value (it is relaxed exactly, ERRATA 16); the clamp bounds `1/n` in the drag and
    /// the intrinsic density `ρ/n` of the equation of state (default 0.05: packings of spheres
    /// have n ≥ 0.26; the kernel estimate of a dense cluster can dip lower).
    pub min_porosity: Real,
    /// How the equation of state sees water in pores (ERRATA 19).
    pub pore_pressure: PorePressure,
    /// Wetness is remembered: a grain's saturation is the largest it has had (soil stays wet
    /// after the water has gone, as in the paper's Fig. 3–4). `false`: the saturation follows
    /// the water around the grain at every step.
    pub remember_wetness: bool,
}

/// How water in pores is represented (ERRATA 19).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PorePressure {
    /// Default. Water keeps its free-water density among grains (the summed density goes to
    /// the equation of state unchanged, as in the authors' code), i.e. the water overlaps the
    /// grains; the share `1 − n_i` of each water particle that is really grain weighs nothing
    /// (the buoyancy term removes it), so a saturated bed at rest is hydrostatic and each grain
    /// carries its Archimedes force.
    #[default]
    Superficial,
    /// Experimental. The equation of state gets the intrinsic density `ρ_i / n_i` (smoothed
    /// porosity): water spreads out to fill only the pores. Measured in a frozen bed: the
    /// water particles jiggle in the grain-scale ripple of `n` (rms 0.3 m/s at H/dx = 12) and the
    /// pore pressure is 6–18 % off hydrostatic; not for production.
    Intrinsic,
}

impl Default for CouplingParams {
    fn default() -> Self {
        CouplingParams {
            min_porosity: 0.05,
            pore_pressure: PorePressure::Superficial,
            remember_wetness: true,
        }
    }
}

impl CouplingParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<CouplingParams, ParamError> {
        ParamError::in_range("min_porosity", self.min_porosity, 1e-9, 0.999, "in (0, 1)")?;
        Ok(self.clone())
    }
}

/// Computes the coupling fields for `state` into `out`.
///
/// * `kernel`: the water's SPH kernel (support radius `h`); `rest_density`: `ρ_0` (kg/m³);
///   water volumes are `V_j = m_j / ρ_0`, grain volumes `V_k = 4/3 π r_k³`;
/// * `water_grid`, `soil_grid`: grids over the current water and soil positions with cells of at
///   least `h`;
/// * `memory`: the saturation remembered from earlier steps (resized to the soil count; used and
///   updated when `params.remember_wetness`).
///
/// Per water particle `i`: `φ_i = Σ_k V_k W_ik`, `n_i = clamp(1 − φ_i, n_min, 1)` (eq. 10).
/// Per grain `k` with water around it (`A_k = Σ_j V_j W_kj > 0`): `n_k = Σ_j n_j V_j W_kj / A_k`
/// (eq. 11), `v̄_k = Σ_j v_j V_j W_kj / A_k` (eq. 9), `S_k = clamp(A_k / n_k, 0, 1)` (ERRATA 8:
/// water in the pores over the pore fraction; with the superficial pore model the water in the
/// pores is `n_k A_k`, so `S_k = clamp(A_k, 0, 1)`).
/// A dry grain (`A_k = 0`, eq. 11 is 0/0, ERRATA 15) gets the soil-only estimate
/// `n_k = clamp(1 − Σ_k' V_k' W_kk', n_min, 1)` (itself included), `v̄_k = v_k` (so no drag acts)
/// and `S_k = 0`.
#[allow(clippy::too_many_arguments)]
pub fn update_coupling_fields(
    kernel: &CubicSpline,
    rest_density: Real,
    params: &CouplingParams,
    state: &State,
    water_grid: &NeighborGrid,
    soil_grid: &NeighborGrid,
    memory: &mut Vec<Real>,
    out: &mut CouplingFields,
) {
    let (water, soil) = (&state.water, &state.soil);
    let h = kernel.support_radius();
    let n_min = params.min_porosity;
    let solid_fraction_at = |x: &Vec3| {
        let mut phi = 0.0;
        soil_grid.for_each_neighbor(x, h, |k, _, r2| {
            phi += grain_volume(soil.radius[k as usize]) * kernel.value(r2.sqrt());
        });
        phi
    };
    out.water_solid_fraction.clear();
    out.water_solid_fraction
        .par_extend(water.position.par_iter().map(solid_fraction_at));
    out.water_porosity.clear();
    out.water_porosity
        .par_extend(out.water_solid_fraction.par_iter().map(|&phi| porosity(phi, n_min)));

    out.water_displaced_fraction.clear();
    if params.pore_pressure == PorePressure::Superficial {
        out.water_displaced_fraction
            .par_extend(out.water_porosity.par_iter().map(|n| 1.0 - n));
    }
    let water_porosity = &out.water_porosity;
    out.water_porosity_smoothed.clear();
    out.water_porosity_smoothed
        .par_extend(water.position.par_iter().map(|x| {
            let (mut nw, mut w) = (0.0, 0.0);
            water_grid.for_each_neighbor(x, h, |j, _, r2| {
                let wj = water.mass[j as usize] * kernel.value(r2.sqrt());
                nw += water_porosity[j as usize] * wj;
                w += wj;
            });
            if w > 0.0 { nw / w } else { 1.0 }
        }));
    let per_grain: Vec<(Real, Real, Vec3)> = (0..soil.len())
        .into_par_iter()
        .map(|k| {
            let xk = soil.position[k];
            let (mut a, mut b, mut c) = (0.0, 0.0, Vec3::zeros());
            water_grid.for_each_neighbor(&xk, h, |j, _, r2| {
                let j = j as usize;
                let w = water.mass[j] / rest_density * kernel.value(r2.sqrt());
                a += w;
                b += water_porosity[j] * w;
                c += water.velocity[j] * w;
            });
            if a > 0.0 {
                ((b / a).clamp(n_min, 1.0), a, c / a)
            } else {
                (porosity(solid_fraction_at(&xk), n_min), 0.0, soil.velocity[k])
            }
        })
        .collect();
    out.soil_porosity.clear();
    out.soil_water_fraction.clear();
    out.soil_mean_water_velocity.clear();
    out.soil_saturation.clear();
    out.soil_wetted_fraction.clear();
    // Water present in the pores around grain k: A_k with the intrinsic model; with the
    // superficial one the water overlaps grains at full density, so only the share n_k of A_k
    // lies in pores.
    let superficial = params.pore_pressure == PorePressure::Superficial;
    if memory.len() != soil.len() {
        memory.resize(soil.len(), 0.0);
    }
    for (k, (n, a, v)) in per_grain.into_iter().enumerate() {
        let mut s = saturation(if superficial { a * n } else { a }, n);
        out.soil_wetted_fraction.push(s);
        if params.remember_wetness {
            s = s.max(memory[k]);
            memory[k] = s;
        }
        out.soil_porosity.push(n);
        out.soil_water_fraction.push(a);
        out.soil_mean_water_velocity.push(v);
        out.soil_saturation.push(s);
    }
}
