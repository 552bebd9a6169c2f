//! [Akinci 2012] ("Versatile rigid-fluid coupling for incompressible SPH", ACM TOG 31(4))
//! boundary particles: volume from boundary neighbours, pressure and friction on water.
//!
//! * boundary volume (eq. 4): `V_b = 1 / Σ_b' W_bb'` (m³), over boundary neighbours including
//!   `b`, so that sparsely and densely sampled walls push equally;
//! * pressure (eq. 10): `F_i = −m_i Σ_b Ψ_b (p_i / ρ_i²) ∇W_ib`, `Ψ_b = ρ0 V_b` (N);
//! * friction (eq. 11–13): `F_i = −m_i Σ_b Ψ_b Π_ib ∇W_ib` with the static boundary's
//!   `Π_ib = −ν (v_i · x_ib) / (|x_ib|² + ε ℓ²)` for `v_i · x_ib < 0`, `ν = σ ℓ c / (2 ρ_i)`.

use crate::params::Water;
use crate::{kernel::CubicSpline, viscosity};
use loam_base::{
    Forces, NeighborGrid, ParamError, Real, StepContext, Term, TermError, TermId, TimeStepBound, Vec3, term::Needs,
};
use rayon::prelude::*;

/// Akinci boundary volumes `V_b = 1 / Σ_b' W_bb'` (eq. 4), m³. `grid` must be built on `positions`.
pub fn boundary_volumes(kernel: &CubicSpline, positions: &[Vec3], grid: &NeighborGrid) -> Vec<Real> {
    positions
        .par_iter()
        .map(|x| {
            let mut sum = 0.0;
            grid.for_each_neighbor(x, kernel.support_radius(), |_, _, r2| sum += kernel.value(r2.sqrt()));
            // `sum` includes the particle itself, so it is at least W(0) > 0.
            1.0 / sum
        })
        .collect()
}

/// User parameters of the boundary term (`"sph.akinci_boundary"`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AkinciBoundaryParams {
    /// Friction (viscosity) coefficient `σ` of the walls, dimensionless, ≥ 0 (0: free slip).
    #[serde(default)]
    pub friction: Real,
}

impl AkinciBoundaryParams {
    /// Checks the parameters and binds them to the water material.
    pub fn validate(&self, water: &Water) -> Result<AkinciBoundary, ParamError> {
        Ok(AkinciBoundary {
            water: *water,
            friction: ParamError::non_negative("friction", self.friction)?,
            wall_pressure: true,
        })
    }
}

/// The boundary term: pressure and friction of static boundary particles on water.
#[derive(Debug, Clone)]
pub struct AkinciBoundary {
    water: Water,
    friction: Real,
    /// Whether the term adds the walls' pressure (eq. 10); false when a pressure projection
    /// (`sph.dfsph`) has the walls inside its solves.
    wall_pressure: bool,
}

impl AkinciBoundary {
    /// Stable id in scene files.
    pub const ID: TermId = "sph.akinci_boundary";
}

impl Term for AkinciBoundary {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            boundary_neighbors: true,
            fluid_density: true,
            ..Needs::NONE
        }
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let boundary = &ctx.state.boundary;
        if boundary.is_empty() || !(self.wall_pressure || self.friction > 0.0) {
            return Ok(());
        }
        let fields = ctx.fluid_fields()?;
        let grid = ctx.boundary_grid()?;
        let water = &ctx.state.water;
        let kernel = self.water.kernel;
        let support = kernel.support_radius();
        let ell = kernel.smoothing_length();
        let (rho0, c, sigma) = (self.water.rest_density, self.water.speed_of_sound, self.friction);
        forces.water.par_iter_mut().enumerate().for_each(|(i, f)| {
            let (xi, vi) = (&water.position[i], &water.velocity[i]);
            let (rho_i, p_i) = (fields.density[i], fields.pressure[i]);
            let pressure_term = if self.wall_pressure { p_i / (rho_i * rho_i) } else { 0.0 };
            let mut acc = Vec3::zeros();
            grid.for_each_neighbor(xi, support, |b, d, r2| {
                let psi = rho0 * boundary.volume[b as usize];
                let grad = kernel.gradient(&d, r2);
                let mut coefficient = pressure_term;
                if sigma > 0.0 {
                    coefficient += viscosity::monaghan_pi(vi.dot(&d), r2, ell, c, rho_i, rho_i, 0.5 * sigma);
                }
                acc -= grad * (psi * coefficient);
            });
            *f += acc * water.mass[i];
        });
        Ok(())
    }

    fn time_step_bounds(&self, _ctx: &StepContext<'_>, _forces: &Forces, out: &mut Vec<TimeStepBound>) {
        self.bounds(out);
    }
}

impl AkinciBoundary {
    /// The term without the walls' pressure (eq. 10), only their friction: for incompressible
    /// water (`sph.dfsph`), whose solves push the water off the walls themselves.
    pub fn friction_only(mut self) -> Self {
        self.wall_pressure = false;
        self
    }

    /// Whether the term adds the walls' pressure (false with `sph.dfsph`).
    pub fn adds_wall_pressure(&self) -> bool {
        self.wall_pressure
    }

    /// The wall friction `σ`.
    pub fn friction(&self) -> Real {
        self.friction
    }

    /// The bound of this term (`sph.boundary_viscous`); it depends on no state.
    pub fn bounds(&self, out: &mut Vec<TimeStepBound>) {
        let ell = self.water.kernel.smoothing_length();
        // The wall friction acts like the artificial viscosity with α = σ/2 (ν = σ ℓ c / (2ρ) above).
        let nu = viscosity::effective_kinematic_viscosity(0.5 * self.friction, ell, self.water.speed_of_sound);
        out.push(TimeStepBound {
            name: "sph.boundary_viscous",
            max_dt: crate::time_step::viscous_bound(ell, nu),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn volumes(kernel: &CubicSpline, pts: &[Vec3]) -> Vec<Real> {
        let mut grid = NeighborGrid::new(kernel.support_radius());
        grid.rebuild(pts);
        boundary_volumes(kernel, pts, &grid)
    }

    proptest! {
        /// Eq. 4: positive, at most 1/W(0) (the particle alone), smaller where sampling is denser.
        #[test]
        fn volumes_are_positive_bounded_and_shrink_with_density(pts in proptest::collection::vec(proptest::array::uniform3(0.0..0.1f64), 1..80)) {
            let k = CubicSpline::new(0.04);
            let p: Vec<Vec3> = pts.iter().map(|x| Vec3::from(*x)).collect();
            let v = volumes(&k, &p);
            for vb in &v {
                prop_assert!(*vb > 0.0 && *vb <= 1.0 / k.value_at_zero() * (1.0 + 1e-12));
            }
            // Doubling every particle (coincident copies) halves every volume.
            let doubled: Vec<Vec3> = p.iter().chain(p.iter()).copied().collect();
            let v2 = volumes(&k, &doubled);
            for (a, b) in v.iter().zip(&v2) {
                prop_assert!((b / a - 0.5).abs() < 1e-9);
            }
        }
    }

    /// A regular plane of spacing s: Σ V_b W over the plane is what a wall contributes, and it
    /// is the same for two samplings (the point of Akinci's volumes): the wall density at a
    /// point one support radius / 2 above the plane differs by < 2 % between s = Δx and s = Δx/2.
    #[test]
    fn wall_contribution_is_insensitive_to_sampling() {
        let k = CubicSpline::new(0.04);
        let contribution = |s: Real| {
            let n = (0.4 / s) as i64;
            let pts: Vec<Vec3> = (-n..=n)
                .flat_map(|i| (-n..=n).map(move |j| Vec3::new(i as Real * s, j as Real * s, 0.0)))
                .collect();
            let v = volumes(&k, &pts);
            let probe = Vec3::new(0.0031, 0.0017, 0.5 * k.support_radius());
            pts.iter()
                .zip(&v)
                .map(|(x, vb)| vb * k.value((probe - x).norm()))
                .sum::<Real>()
        };
        let (a, b) = (contribution(0.02), contribution(0.01));
        assert!((a / b - 1.0).abs() < 0.02, "{a} vs {b}");
    }
}
