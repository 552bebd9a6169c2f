//! The density/pressure pre-pass: SPH density summation with [Akinci 2012] boundaries,
//!
//! `ρ_i = Σ_j m_j W_ij + Σ_b Ψ_b W_ib`,  `Ψ_b = ρ0 V_b`  ([Akinci 2012], eq. 5),
//!
//! the sum over water neighbours `j` (including `i` itself) and boundary neighbours `b`, then the
//! pressure from the Tait equation ([`crate::eos`]). kg/m³ and Pa.

use crate::params::Water;
use loam_base::term::FluidFields;
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real};
use rayon::prelude::*;

/// Fills `fields` with the density and pressure of every water particle.
///
/// `boundary` may be `None` when there is no boundary particle. With `porosity` (the water
/// porosity `n_i` of each particle among soil grains, seepage eq. 10), the summed water density
/// is the superficial density `n_i ρ`: the equation of state gets the intrinsic density
/// `ρ_w,i / n_i + ρ_wall,i` (walls stand for water at its intrinsic density) and `fields.density`
/// holds the superficial `n_i` times that (paper ERRATA 19).
pub fn update_fluid_fields(
    water: &Water,
    particles: &ParticleSet,
    water_grid: &NeighborGrid,
    boundary: Option<(&BoundarySet, &NeighborGrid)>,
    porosity: Option<&[Real]>,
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
            let mut volume_sum: Real = 0.0;
            if let Some((b, grid)) = boundary {
                grid.for_each_neighbor(xi, support, |k, _, r2| {
                    volume_sum += b.volume[k as usize] * kernel.value(r2.sqrt());
                });
            }
            (*rho, *p) = density_and_pressure(water, sum, volume_sum, porosity.map(|n| n[i]));
        });
}

/// The density (kg/m³) and pressure (Pa) of one water particle from its kernel sums: over the
/// water `Σ_j m_j W_ij` (kg/m³, itself included) and over the walls `Σ_b V_b W_ib`
/// (dimensionless), `ρ = Σ_j m_j W_ij + ρ0 Σ_b V_b W_ib` ([Akinci 2012] eq. 5) and the Tait
/// pressure of it. With the water porosity `n_i`, the density is the superficial `n_i ρ̃` of
/// the intrinsic `ρ̃ = Σ_j m_j W_ij / n_i + ρ_wall` (walls stand for water at its intrinsic
/// density), and the pressure is that of `ρ̃` (ERRATA 19).
pub fn density_and_pressure(
    water: &Water,
    water_sum: Real,
    wall_volume_sum: Real,
    porosity: Option<Real>,
) -> (Real, Real) {
    let wall = water.rest_density * wall_volume_sum;
    match porosity {
        Some(n) => {
            let intrinsic = water_sum / n + wall;
            (n * intrinsic, water.pressure(intrinsic))
        }
        None => (water_sum + wall, water.pressure(water_sum + wall)),
    }
}

/// [`update_fluid_fields`] from kernel sums computed elsewhere (the neighbour lists of a
/// pressure projection, [`crate::dfsph::Neighbourhoods`]), with the same arithmetic: `fields`
/// gets [`density_and_pressure`] of each particle's sums.
pub fn fluid_fields_from_sums(
    water: &Water,
    water_sums: &[Real],
    wall_volume_sums: &[Real],
    porosity: Option<&[Real]>,
    fields: &mut FluidFields,
) {
    let n = water_sums.len();
    fields.density.resize(n, 0.0);
    fields.pressure.resize(n, 0.0);
    fields
        .density
        .par_iter_mut()
        .zip(fields.pressure.par_iter_mut())
        .enumerate()
        .for_each(|(i, (rho, p))| {
            (*rho, *p) = density_and_pressure(water, water_sums[i], wall_volume_sums[i], porosity.map(|n| n[i]));
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::WaterParams;
    use loam_base::Vec3;
    use proptest::prelude::*;

    fn fields(water: &Water, positions: Vec<Vec3>) -> FluidFields {
        let set = ParticleSet::at_rest(positions, water.particle_mass(), water.particle_radius);
        let mut grid = NeighborGrid::new(water.kernel.support_radius());
        grid.rebuild(&set.position);
        let mut f = FluidFields::default();
        update_fluid_fields(water, &set, &grid, None, None, &mut f);
        f
    }

    proptest! {
        /// The density includes the self term, does not depend on the particle order, and the
        /// pressure is the equation of state of the density.
        #[test]
        fn self_term_order_and_eos(pts in proptest::collection::vec(proptest::array::uniform3(0.0..0.1f64), 1..60)) {
            let water = WaterParams::new(0.01, 20.0).validate().unwrap();
            let positions: Vec<Vec3> = pts.iter().map(|p| Vec3::from(*p)).collect();
            let a = fields(&water, positions.clone());
            let mut reversed = positions.clone();
            reversed.reverse();
            let b = fields(&water, reversed);
            let self_term = water.particle_mass() * water.kernel.value_at_zero();
            for i in 0..positions.len() {
                prop_assert!(a.density[i] >= self_term * (1.0 - 1e-12));
                let j = positions.len() - 1 - i;
                prop_assert!((a.density[i] - b.density[j]).abs() <= 1e-12 * a.density[i]);
                prop_assert_eq!(a.pressure[i], water.pressure(a.density[i]));
            }
        }
    }

    /// Inside a lattice block the summed density is the rest density to the lattice's
    /// partition of unity (Σ V W = 0.99997 at support 2Δx, see the kernel validation case).
    #[test]
    fn lattice_interior_is_at_rest_density() {
        let water = WaterParams::new(0.01, 20.0).validate().unwrap();
        let s = water.spacing();
        let mut pts = Vec::new();
        for i in 0..9 {
            for j in 0..9 {
                for k in 0..9 {
                    pts.push(Vec3::new(i as f64, j as f64, k as f64) * s);
                }
            }
        }
        let centre = 4 + 9 * (4 + 9 * 4);
        let f = fields(&water, pts);
        assert!((f.density[centre] / 1000.0 - 1.0).abs() < 1e-4, "{}", f.density[centre]);
        assert!(f.pressure[centre].abs() < 1e-3 * water.stiffness);
    }
}
