//! A hand-made water–soil state with everything a coupling term reads, for property tests of
//! this crate and of the adhesion crate (feature `fixture`).

use crate::fields::{CouplingParams, update_coupling_fields};
use loam_base::term::{CouplingFields, FluidFields};
use loam_base::{Forces, NeighborGrid, ParticleSet, Real, State, StepContext, Term, Vec3};
use proptest::prelude::*;
use sph_core::{Water, WaterParams};

/// Everything a coupling term reads, for a hand-made state.
pub struct Fixture {
    /// The particles.
    pub state: State,
    /// The water material (r = 1 mm).
    pub water: Water,
    /// Water grid (cell = support).
    pub water_grid: NeighborGrid,
    /// Soil grid (cell = support).
    pub soil_grid: NeighborGrid,
    /// Plausible densities and pressures.
    pub fluid: FluidFields,
    /// The coupling fields of the state.
    pub coupling: CouplingFields,
}

impl Fixture {
    /// Water and grains (radius 1 mm, ρ_s = 2700) at the given positions and velocities, the
    /// coupling fields with porosity clamp `min_porosity` (no wetness memory).
    pub fn new(
        water_pos: Vec<Vec3>,
        water_vel: Vec<Vec3>,
        soil_pos: Vec<Vec3>,
        soil_vel: Vec<Vec3>,
        min_porosity: Real,
    ) -> Self {
        let r = 0.001;
        let water = WaterParams::new(r, 20.0).validate().unwrap();
        let mut w = ParticleSet::at_rest(water_pos, water.particle_mass(), r);
        w.velocity = water_vel;
        let mut s = ParticleSet::at_rest(soil_pos, 2700.0 * loam_base::sphere_volume(r), r);
        s.velocity = soil_vel;
        let state = State {
            water: w,
            soil: s,
            ..State::default()
        };
        let h = water.kernel.support_radius();
        let mut water_grid = NeighborGrid::new(h);
        water_grid.rebuild(&state.water.position);
        let mut soil_grid = NeighborGrid::new(h);
        soil_grid.rebuild(&state.soil.position);
        // Arbitrary but plausible densities and pressures.
        let fluid = FluidFields {
            density: (0..state.water.len()).map(|i| 950.0 + (i % 7) as Real * 20.0).collect(),
            pressure: (0..state.water.len()).map(|i| 100.0 + (i % 5) as Real * 37.0).collect(),
        };
        let mut coupling = CouplingFields::default();
        let params = CouplingParams {
            min_porosity,
            remember_wetness: false,
            ..CouplingParams::default()
        };
        update_coupling_fields(
            &water.kernel,
            water.rest_density,
            &params,
            &state,
            &water_grid,
            &soil_grid,
            &mut Vec::new(),
            &mut coupling,
        );
        Fixture {
            state,
            water,
            water_grid,
            soil_grid,
            fluid,
            coupling,
        }
    }

    /// The step context with every coupling input.
    pub fn ctx(&self) -> StepContext<'_> {
        StepContext::new(&self.state, Vec3::new(0.0, 0.0, -9.81))
            .with_water_grid(&self.water_grid)
            .with_fluid_fields(&self.fluid)
            .with_coupling(&self.coupling, &self.soil_grid)
    }

    /// The forces of `term` alone (explicit and implicit parts) for a step `dt` (s).
    pub fn forces_of(&self, term: &dyn Term, dt: Real) -> Forces {
        let mut f = Forces::default();
        f.reset(&self.state);
        let ctx = self.ctx();
        term.accumulate(&ctx, &mut f).unwrap();
        if let Some(implicit) = term.accumulate_implicit(&ctx, dt, &mut f) {
            implicit.unwrap();
        }
        f
    }
}

/// Water and grains mixed in a 1 cm box with random velocities.
pub fn arb_mixture() -> impl Strategy<Value = (Vec<Vec3>, Vec<Vec3>, Vec<Vec3>, Vec<Vec3>)> {
    let p = || (0.0..0.01f64, 0.0..0.01f64, 0.0..0.01f64).prop_map(|(x, y, z)| Vec3::new(x, y, z));
    let v = || (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| Vec3::new(x, y, z));
    (1usize..40, 1usize..40).prop_flat_map(move |(nw, ns)| {
        (
            proptest::collection::vec(p(), nw),
            proptest::collection::vec(v(), nw),
            proptest::collection::vec(p(), ns),
            proptest::collection::vec(v(), ns),
        )
    })
}
