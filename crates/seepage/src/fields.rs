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
    /// at any value (it is relaxed exactly, ERRATA 16); the clamp only bounds `1/n`.
    pub min_porosity: Real,
    /// Wetness is remembered: a grain's saturation is the largest it has had (soil stays wet
    /// after the water has gone, as in the paper's Fig. 3–4). `false`: the saturation follows
    /// the water around the grain at every step.
    pub remember_wetness: bool,
}

impl Default for CouplingParams {
    fn default() -> Self {
        CouplingParams {
            min_porosity: 1e-3,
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
/// (eq. 11), `v̄_k = Σ_j v_j V_j W_kj / A_k` (eq. 9), `S_k = clamp(A_k / n_k, 0, 1)` (ERRATA 8).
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

    let water_porosity = &out.water_porosity;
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
    if memory.len() != soil.len() {
        memory.resize(soil.len(), 0.0);
    }
    for (k, (n, a, v)) in per_grain.into_iter().enumerate() {
        let mut s = saturation(a, n);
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
