//! Shared helpers of loam's integration tests (the fixtures themselves live in
//! `validation::setups`, shared with the benchmarks).

use loam_base::{ParticleSet, State, Vec3};
use solver::{SolverConfig, SolverSettings, TermConfig};
use sph_core::{AkinciBoundaryParams, WaterParams, WcsphParams};

/// A water-only configuration (WCSPH + Akinci boundary) with particle radius `r` and speed of sound `c`.
pub fn water_config(r: f64, c: f64) -> SolverConfig {
    SolverConfig {
        water: Some(WaterParams::new(r, c)),
        soil: None,
        terms: vec![
            TermConfig::Wcsph(WcsphParams::default()),
            TermConfig::AkinciBoundary(AkinciBoundaryParams { friction: 0.0 }),
        ],
        coupling: Default::default(),
        soil_bodies: Vec::new(),
        settings: SolverSettings::default(),
    }
}

/// A state with the given water positions at rest (mass of a `2r` lattice cell of water).
pub fn water_state(positions: Vec<Vec3>, r: f64) -> State {
    let mass = 1000.0 * (2.0 * r).powi(3);
    State {
        water: ParticleSet::at_rest(positions, mass, r),
        ..State::default()
    }
}

/// Total linear momentum of the water, kg m/s.
pub fn water_momentum(state: &State) -> Vec3 {
    state
        .water
        .velocity
        .iter()
        .zip(&state.water.mass)
        .map(|(v, m)| v * *m)
        .sum()
}

pub use validation::setups::{soil_config, soil_state};

/// Kinetic energy of the soil, J.
pub fn soil_kinetic_energy(state: &State) -> f64 {
    state
        .soil
        .velocity
        .iter()
        .zip(&state.soil.mass)
        .map(|(v, m)| 0.5 * m * v.norm_squared())
        .sum()
}

/// Total linear momentum of the soil, kg m/s.
pub fn soil_momentum(state: &State) -> Vec3 {
    state
        .soil
        .velocity
        .iter()
        .zip(&state.soil.mass)
        .map(|(v, m)| v * *m)
        .sum()
}

/// Checks that water and soil together kept the momentum `before` (kg m/s) to 1e-9 of their
/// momenta in `state`, and that the coupling did exchange some: the grains were pulled along the
/// water (+x, as the coupled mixtures stream) from their momentum `soil_before`.
pub fn assert_momentum_exchanged(before: Vec3, soil_before: Vec3, state: &State) {
    let after = water_momentum(state) + soil_momentum(state);
    let scale = water_momentum(state).norm() + soil_momentum(state).norm();
    assert!(
        (after - before).norm() < 1e-9 * scale,
        "momentum drift {:?} of {scale}",
        after - before
    );
    let soil = soil_momentum(state);
    assert!(soil.x > soil_before.x + 1e-3 * scale, "{soil_before:?} → {soil:?}");
}

/// Water and grains mixed in a free cube (no walls), zero gravity: the water streams along x
/// through grains that drift along −y. `incompressible`: `sph.dfsph` instead of `sph.wcsph`.
pub fn substep_mixture(incompressible: bool, max_soil_substeps: u32) -> (SolverConfig, State) {
    let (mut cfg, mut state) = validation::setups::benchmark_coupled(3000, 0.001);
    state.boundary = Default::default();
    cfg.settings.gravity = [0.0; 3];
    cfg.settings.max_soil_substeps = max_soil_substeps;
    cfg.coupling.min_porosity = 0.05;
    cfg.terms.retain(|t| !matches!(t, TermConfig::AkinciBoundary(_)));
    if incompressible {
        for t in cfg.terms.iter_mut() {
            if matches!(t, TermConfig::Wcsph(_)) {
                *t = TermConfig::Dfsph(sph_core::DfsphParams::default());
            }
        }
    }
    for (i, v) in state.water.velocity.iter_mut().enumerate() {
        *v = Vec3::new(0.3, 0.0, 0.05 * ((i % 7) as f64 - 3.0));
    }
    for v in state.soil.velocity.iter_mut() {
        *v = Vec3::new(0.0, -0.2, 0.0);
    }
    (cfg, state)
}
