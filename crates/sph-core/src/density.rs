//! The density/pressure pre-pass: SPH density summation with Akinci et al. 2012 boundaries,
//!
//! `ρ_i = Σ_j m_j W_ij + Σ_b Ψ_b W_ib`,  `Ψ_b = ρ0 V_b`  (Akinci et al. 2012, eq. 5),
//!
//! the sum over water neighbours `j` (including `i` itself) and boundary neighbours `b`, then the
//! pressure from the Tait equation ([`crate::eos`]). kg/m³ and Pa.

use crate::params::Water;
use loam_base::term::FluidFields;
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real};
use rayon::prelude::*;

/// Fills `fields` with the density and pressure of every water particle.
///
/// `boundary` may be `None` when there is no boundary particle.
pub fn update_fluid_fields(
    water: &Water,
    particles: &ParticleSet,
    water_grid: &NeighborGrid,
    boundary: Option<(&BoundarySet, &NeighborGrid)>,
    fields: &mut FluidFields,
) {
    let n = particles.len();
    fields.density.resize(n, 0.0);
    fields.pressure.resize(n, 0.0);
    let kernel = water.kernel;
    let support = kernel.support_radius();
    fields
        .density
        .par_iter_mut()
        .zip(fields.pressure.par_iter_mut())
        .enumerate()
        .for_each(|(i, (rho, p))| {
            let xi = &particles.position[i];
            let mut sum: Real = 0.0;
            water_grid.for_each_neighbor(xi, support, |j, _, r2| {
                sum += particles.mass[j as usize] * kernel.value(r2.sqrt());
            });
            if let Some((b, grid)) = boundary {
                let mut sum_b: Real = 0.0;
                grid.for_each_neighbor(xi, support, |k, _, r2| {
                    sum_b += b.volume[k as usize] * kernel.value(r2.sqrt());
                });
                sum += water.rest_density * sum_b;
            }
            *rho = sum;
            *p = water.pressure(sum);
        });
}
