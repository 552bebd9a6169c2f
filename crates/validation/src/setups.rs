//! Reusable set-ups (fixtures) of water in tanks: used by the validation cases, the tests and
//! the benchmarks.

use loam_base::{BoundarySet, ParticleSet, Real, State, Vec3};
use solver::geometry::{self, WallSampling};
use solver::{SolverConfig, SolverSettings, TermConfig};
use sph_core::{AkinciBoundaryParams, WaterParams, WcsphParams};

/// Standard gravity, m/s².
pub const GRAVITY: Real = 9.81;

/// A block of water at rest in an open rectangular tank with Akinci walls.
#[derive(Debug, Clone, PartialEq)]
pub struct WaterInTank {
    /// Inside of the tank, m (its lower corner is the origin).
    pub tank: Vec3,
    /// The water block `[lo, hi]`, m.
    pub water_lo: Vec3,
    /// Upper corner of the water block, m.
    pub water_hi: Vec3,
    /// Particle spacing `2r`, m.
    pub spacing: Real,
    /// Speed of sound, m/s.
    pub speed_of_sound: Real,
    /// Artificial viscosity `α`.
    pub viscosity: Real,
    /// Wall friction `σ`.
    pub wall_friction: Real,
    /// Wall sampling (spacing, layers, jitter).
    pub walls: WallSampling,
}

impl WaterInTank {
    /// The solver configuration and initial state.
    pub fn build(&self) -> (SolverConfig, State) {
        let water = WaterParams::new(0.5 * self.spacing, self.speed_of_sound);
        let mass = water.validate().expect("set-up parameters are valid").particle_mass();
        let positions = geometry::fill_box(self.water_lo, self.water_hi, self.spacing);
        let walls = geometry::box_walls(Vec3::zeros(), self.tank, self.walls);
        let state = State {
            water: ParticleSet::at_rest(positions, mass, 0.5 * self.spacing),
            boundary: BoundarySet::new(walls),
            ..State::default()
        };
        let config = SolverConfig {
            water: Some(water),
            soil: None,
            terms: vec![
                TermConfig::Wcsph(WcsphParams {
                    viscosity: self.viscosity,
                    ..WcsphParams::default()
                }),
                TermConfig::AkinciBoundary(AkinciBoundaryParams {
                    friction: self.wall_friction,
                }),
            ],
            settings: SolverSettings {
                gravity: [0.0, 0.0, -GRAVITY],
                ..SolverSettings::default()
            },
        };
        (config, state)
    }
}

/// The 3D dam break of Lobovsky et al. 2014 (H = 300 mm): tank 1.61 × 0.15 m (0.6 m walls),
/// column 0.6 long × 0.15 wide × 0.3 m high against the left wall, sensors on the far wall.
pub fn lobovsky_dam_break(spacing: Real) -> WaterInTank {
    let height = 0.3;
    WaterInTank {
        tank: Vec3::new(1.61, 0.15, 0.6),
        water_lo: Vec3::zeros(),
        water_hi: Vec3::new(0.6, 0.15, height),
        spacing,
        speed_of_sound: 20.0 * (GRAVITY * height).sqrt(),
        viscosity: 0.02,
        wall_friction: 0.0,
        walls: WallSampling::open_tank(spacing),
    }
}

/// A 3D dam break sized for benchmarks: a column `0.4 × 0.4 × 0.8` of the tank's length,
/// scaled so that it holds about `particles` water particles of radius `particle_radius`.
pub fn benchmark_dam_break(particles: usize, particle_radius: Real) -> WaterInTank {
    let spacing = 2.0 * particle_radius;
    // column a × a × 2a  →  2 a³ / spacing³ = particles
    let a = (particles as Real / 2.0).cbrt() * spacing;
    WaterInTank {
        tank: Vec3::new(4.0 * a, a, 2.5 * a),
        water_lo: Vec3::zeros(),
        water_hi: Vec3::new(a, a, 2.0 * a),
        spacing,
        speed_of_sound: 20.0 * (GRAVITY * 2.0 * a).sqrt(),
        viscosity: 0.02,
        wall_friction: 0.0,
        walls: WallSampling::open_tank(spacing),
    }
}
