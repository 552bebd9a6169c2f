//! Reusable set-ups (fixtures) of water in tanks: used by the validation cases, the tests and
//! the benchmarks.

use loam_base::{BoundarySet, ParticleSet, Real, State, Vec3};
use solver::geometry::{self, WallSampling};
use solver::{SolverConfig, SolverSettings, TermConfig};
use sph_core::{AkinciBoundaryParams, DfsphParams, WaterParams, WcsphParams};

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
    /// The water solver.
    pub solver: WaterSolver,
}

/// Which solver a set-up's water uses.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum WaterSolver {
    /// `sph.wcsph`, with the set-up's `viscosity` as its `α` (default).
    #[default]
    Wcsph,
    /// `sph.dfsph` with these parameters (the set-up's `viscosity` is not used).
    Dfsph(DfsphParams),
}

impl WaterSolver {
    /// The short name used in case labels: `"wcsph"` or `"dfsph"`.
    pub fn label(&self) -> &'static str {
        match self {
            WaterSolver::Wcsph => "wcsph",
            WaterSolver::Dfsph(_) => "dfsph",
        }
    }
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
                match &self.solver {
                    WaterSolver::Wcsph => TermConfig::Wcsph(WcsphParams {
                        viscosity: self.viscosity,
                        ..WcsphParams::default()
                    }),
                    WaterSolver::Dfsph(p) => TermConfig::Dfsph(p.clone()),
                },
                TermConfig::AkinciBoundary(AkinciBoundaryParams {
                    friction: self.wall_friction,
                }),
            ],
            coupling: Default::default(),
            soil_bodies: Vec::new(),
            settings: SolverSettings {
                gravity: [0.0, 0.0, -GRAVITY],
                ..SolverSettings::default()
            },
        };
        (config, state)
    }
}

/// The 3D dam break of [Lobovsky 2014] (H = 300 mm): tank 1.61 × 0.15 m (0.6 m walls),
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
        solver: WaterSolver::Wcsph,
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
        solver: WaterSolver::Wcsph,
    }
}

// ---------------------------------------------------------------------------------------------
// Soil fixtures

/// A soil-only configuration: `material`, `dem.contact` with `rayleigh_fraction`, the `extra`
/// terms, no gravity.
pub fn soil_config(material: dem_core::SoilMaterial, rayleigh_fraction: Real, extra: Vec<TermConfig>) -> SolverConfig {
    let mut terms = vec![TermConfig::DemContact(dem_core::ContactParams { rayleigh_fraction })];
    terms.extend(extra);
    SolverConfig {
        water: None,
        soil: Some(material),
        terms,
        coupling: Default::default(),
        soil_bodies: Vec::new(),
        settings: SolverSettings {
            gravity: [0.0; 3],
            ..SolverSettings::default()
        },
    }
}

/// Grains of radius `r` (m) at rest at `positions`, with the material's grain mass.
pub fn soil_state(positions: Vec<Vec3>, r: Real, material: &dem_core::SoilMaterial) -> State {
    let mass = material.validate().expect("valid soil").grain_mass(r);
    State {
        soil: ParticleSet::at_rest(positions, mass, r),
        ..State::default()
    }
}

/// The glass of [Chung 2011] test 1 (E = 48 GPa, ν = 0.2, ρ = 2800 kg/m³), elastic Hertz
/// contact (tests/data/dem_hertz_chung_ooi_analytic.csv).
pub fn chung_ooi_glass() -> dem_core::SoilMaterial {
    dem_core::SoilMaterial {
        density: 2800.0,
        youngs_modulus: 48e9,
        poisson_ratio: 0.2,
        restitution: 1.0,
        contact_law: dem_core::ContactLaw::Hertz,
        ..dem_core::SoilMaterial::default()
    }
}

/// What a two-grain head-on impact measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impact {
    /// Separation speed over approach speed.
    pub restitution: Real,
    /// Largest overlap, m.
    pub max_overlap: Real,
    /// Time in contact, s (zero-overlap crossings interpolated linearly within their steps).
    pub contact_time: Real,
    /// Steps taken.
    pub steps: u64,
    /// Wall time of the physics loop, s.
    pub wall_seconds: Real,
}

/// Two equal grains of radius `r` approach head-on at ±`speed` (m/s), starting 1 % of `r`
/// apart, with the automatic step (`rayleigh_fraction`) or a fixed one.
pub fn two_grain_impact(
    material: &dem_core::SoilMaterial,
    r: Real,
    speed: Real,
    rayleigh_fraction: Real,
    fixed_dt: Option<Real>,
) -> Result<Impact, solver::SolverError> {
    two_grain_impact_on(material, r, speed, rayleigh_fraction, fixed_dt, |_, _| Ok(()))
}

/// [`two_grain_impact`] with `backend` applied to the solver before the first step (e.g. to
/// move it to the GPU).
pub fn two_grain_impact_on(
    material: &dem_core::SoilMaterial,
    r: Real,
    speed: Real,
    rayleigh_fraction: Real,
    fixed_dt: Option<Real>,
    backend: impl FnOnce(&mut solver::Solver, &SolverConfig) -> Result<(), solver::SolverError>,
) -> Result<Impact, solver::SolverError> {
    let mut state = soil_state(
        vec![Vec3::new(-r * 1.01, 0.0, 0.0), Vec3::new(r * 1.01, 0.0, 0.0)],
        r,
        material,
    );
    state.soil.velocity[0] = Vec3::new(speed, 0.0, 0.0);
    state.soil.velocity[1] = Vec3::new(-speed, 0.0, 0.0);
    let mut cfg = soil_config(material.clone(), rayleigh_fraction, vec![]);
    cfg.settings.fixed_dt = fixed_dt;
    cfg.settings.min_dt = 1e-15;
    let mut solver = solver::Solver::new(&cfg, &mut state)?;
    backend(&mut solver, &cfg)?;
    let (mut max_overlap, mut t_in, mut t_out) = (0.0f64, None, None);
    let order = |s: &State| if s.soil.id[0] == 0 { (0, 1) } else { (1, 0) };
    let mut prev = -0.02 * r;
    while t_out.is_none() {
        let t0 = state.time;
        solver.step(&mut state)?;
        let (a, b) = order(&state);
        let overlap = 2.0 * r - (state.soil.position[b] - state.soil.position[a]).norm();
        max_overlap = max_overlap.max(overlap);
        // Crossings of zero overlap, linearly interpolated inside the step.
        let crossing = || t0 + (state.time - t0) * prev / (prev - overlap);
        if overlap > 0.0 && t_in.is_none() {
            t_in = Some(crossing());
        }
        if overlap <= 0.0 && t_in.is_some() {
            t_out = Some(crossing());
        }
        prev = overlap;
        if state.step > 10_000_000 {
            break;
        }
    }
    let (a, b) = order(&state);
    let restitution = (state.soil.velocity[b].x - state.soil.velocity[a].x) / (2.0 * speed);
    Ok(Impact {
        restitution,
        max_overlap,
        contact_time: t_out.unwrap_or(state.time) - t_in.unwrap_or(0.0),
        steps: solver.stats().steps,
        wall_seconds: solver.stats().physics_seconds(),
    })
}

/// A square floor of boundary particles at height `z`, spacing `spacing`, half-width `half` (m).
pub fn floor(half: Real, spacing: Real, z: Real) -> BoundarySet {
    let n = (half / spacing).ceil() as i32;
    let mut p = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            p.push(Vec3::new(i as Real * spacing, j as Real * spacing, z));
        }
    }
    BoundarySet::new(p)
}

/// A block of `n` grains of radius `r` (m) on a jittered lattice of spacing `2.1 r` in a
/// closed box of boundary particles, for the DEM benchmark.
pub fn benchmark_soil_box(n: usize, r: Real) -> (SolverConfig, State) {
    let side = (n as Real).cbrt().ceil();
    let spacing = 2.1 * r;
    let hi = Vec3::repeat(side * spacing);
    let mut positions = geometry::fill_box(Vec3::zeros(), hi, spacing);
    positions.truncate(n);
    geometry::jitter(&mut positions, 0.08 * r, 1);
    let material = dem_core::SoilMaterial::default();
    let mut state = soil_state(positions, r, &material);
    let walls = geometry::box_walls(
        Vec3::repeat(-r),
        hi + Vec3::new(r, r, 4.0 * r),
        WallSampling {
            open_top: false,
            ..WallSampling::open_tank(2.0 * r)
        },
    );
    state.boundary = BoundarySet::new(walls);
    let mut cfg = soil_config(
        material,
        0.2,
        vec![TermConfig::CapillaryBridge(capillary::BridgeParams::dry(0.15))],
    );
    cfg.settings.gravity = [0.0, 0.0, -GRAVITY];
    (cfg, state)
}

// ---------------------------------------------------------------------------------------------
// Coupled fixture

/// A tank of water over a bed of free grains (the lower 40 %) that the water overlaps, with every
/// coupled term of the paper (WCSPH, Akinci walls, DEM contact, capillary bridges Γ(S), seepage
/// drag, buoyancy, adhesion; Table 2, Example 4 parameters), about `total` moving particles of
/// radius `r` (m). For the coupled-step benchmark: every term has work everywhere.
pub fn benchmark_coupled(total: usize, r: Real) -> (SolverConfig, State) {
    let spacing = 2.0 * r;
    // water L³/(2r)³ plus grains 0.4 L³/(2.1 r)³ = total
    let per_volume = 1.0 / spacing.powi(3) + 0.4 / (2.1 * r).powi(3);
    let side = (total as Real / per_volume).cbrt();
    let water_pos = geometry::fill_box(Vec3::zeros(), Vec3::repeat(side), spacing);
    let mut grains = geometry::fill_box(Vec3::zeros(), Vec3::new(side, side, 0.4 * side), 2.1 * r);
    geometry::jitter(&mut grains, 0.05 * r, 3);
    let water = WaterParams::new(r, 10.0 * (2.0 * GRAVITY * side).sqrt());
    let mass = water.validate().expect("valid").particle_mass();
    let material = dem_core::SoilMaterial::default();
    let grain_mass = material.validate().expect("valid").grain_mass(r);
    let walls = geometry::box_walls(
        Vec3::zeros(),
        Vec3::new(side, side, 1.3 * side),
        WallSampling::open_tank(spacing),
    );
    let state = State {
        water: ParticleSet::at_rest(water_pos, mass, r),
        soil: ParticleSet::at_rest(grains, grain_mass, r),
        boundary: BoundarySet::new(walls),
        ..State::default()
    };
    let config = SolverConfig {
        water: Some(water),
        soil: Some(material),
        terms: vec![
            TermConfig::Wcsph(WcsphParams::default()),
            TermConfig::AkinciBoundary(AkinciBoundaryParams { friction: 0.0 }),
            TermConfig::DemContact(dem_core::ContactParams::default()),
            TermConfig::CapillaryBridge(capillary::BridgeParams {
                gamma_mc: Some(1.0),
                gamma_sat: Some(0.1),
                ..capillary::BridgeParams::dry(0.6)
            }),
            TermConfig::SeepageDrag(seepage::DragParams {
                drag_coefficient: 0.05,
                by_body: Default::default(),
            }),
            TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default()),
            TermConfig::Adhesion(adhesion::AdhesionParams {
                beta_0: 1.0,
                beta_mc: 1.2,
                beta_sat: 0.3,
                optimum_saturation: 0.1,
            }),
        ],
        coupling: Default::default(),
        soil_bodies: Vec::new(),
        settings: SolverSettings {
            gravity: [0.0, 0.0, -GRAVITY],
            ..SolverSettings::default()
        },
    };
    (config, state)
}
