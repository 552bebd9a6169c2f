//! Water and soil together, through the solver: momentum is exchanged, not created, by the
//! coupling terms; pruned terms are reported; wetness is remembered; the stiff drag stays stable.

use integration_tests::{assert_momentum_exchanged, soil_momentum, water_momentum};
use loam_base::{ParticleSet, State, Vec3};
use solver::{Solver, TermConfig};

/// Water and grains mixed in a free cube (no walls), zero gravity, the given velocities.
fn mixture(min_porosity: f64, terms: Vec<TermConfig>) -> (solver::SolverConfig, State) {
    let (mut cfg, mut state) = validation::setups::benchmark_coupled(3000, 0.001);
    state.boundary = Default::default();
    cfg.settings.gravity = [0.0; 3];
    cfg.coupling.min_porosity = min_porosity;
    cfg.terms.retain(|t| !matches!(t, TermConfig::AkinciBoundary(_)));
    cfg.terms.extend(terms);
    // Water streams through the grains along x; the grains drift along y.
    for (i, v) in state.water.velocity.iter_mut().enumerate() {
        *v = Vec3::new(0.3, 0.0, 0.05 * ((i % 7) as f64 - 3.0));
    }
    for v in state.soil.velocity.iter_mut() {
        *v = Vec3::new(0.0, -0.2, 0.0);
    }
    (cfg, state)
}

fn total_momentum(s: &State) -> Vec3 {
    water_momentum(s) + soil_momentum(s)
}

#[test]
fn coupling_exchanges_momentum_without_creating_it() {
    let (cfg, mut state) = mixture(0.05, vec![]);
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let p0 = total_momentum(&state);
    let soil0 = soil_momentum(&state);
    for _ in 0..40 {
        solver.step(&mut state).unwrap();
    }
    assert_momentum_exchanged(p0, soil0, &state);
    // Every coupling term ran and took time.
    for id in [
        "seepage.drag",
        "seepage.buoyancy",
        "adhesion.akinci",
        "capillary.bridge",
    ] {
        assert!(
            solver.stats().term_seconds.get(id).is_some_and(|t| *t > 0.0),
            "{id} did not run"
        );
    }
}

#[test]
fn stiff_drag_at_tiny_porosity_stays_bounded() {
    // Grains packed four times denser than touching, so that n hits its clamp 1e-4 around them.
    let (cfg, mut state) = mixture(1e-4, vec![]);
    let c = state.soil.position.iter().fold(Vec3::zeros(), |a, x| a + x) / state.soil.len() as f64;
    for x in state.soil.position.iter_mut() {
        *x = c + (*x - c) * 0.25;
    }
    // Contacts would blast the packed grains apart: only the coupling acts here.
    let mut cfg = cfg;
    cfg.terms
        .retain(|t| !matches!(t, TermConfig::DemContact(_) | TermConfig::CapillaryBridge(_)));
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let v_max0 = state
        .water
        .velocity
        .iter()
        .chain(&state.soil.velocity)
        .map(|v| v.norm())
        .fold(0.0, f64::max);
    for _ in 0..30 {
        solver.step(&mut state).unwrap();
    }
    assert!(
        solver.coupling_fields().water_porosity.iter().any(|n| *n <= 1.0001e-4),
        "the clamp was not reached"
    );
    let v_max = state
        .water
        .velocity
        .iter()
        .chain(&state.soil.velocity)
        .map(|v| v.norm())
        .fold(0.0, f64::max);
    assert!(
        v_max.is_finite() && v_max < 10.0 * v_max0 + 1.0,
        "velocities grew to {v_max}"
    );
}

#[test]
fn inert_terms_are_pruned_and_reported() {
    let (mut cfg, mut state) = mixture(0.05, vec![]);
    for t in cfg.terms.iter_mut() {
        if let TermConfig::Adhesion(a) = t {
            (a.beta_0, a.beta_mc, a.beta_sat) = (0.0, 0.0, 0.0);
        }
    }
    let solver = Solver::new(&cfg, &mut state).unwrap();
    assert!(!solver.term_ids().contains(&"adhesion.akinci"));
    let pruned = solver.pruned_terms();
    assert_eq!(pruned.len(), 1);
    assert_eq!(pruned[0].0, "adhesion.akinci");
    assert!(pruned[0].1.contains("β"));
    // A soil-only state with the coupling terms listed: they are pruned (no water), and the
    // solver computes no coupling field.
    let (mut cfg, _) = mixture(0.05, vec![]);
    cfg.water = None;
    cfg.terms.retain(|t| !matches!(t, TermConfig::Wcsph(_)));
    let mut soil_only = State {
        soil: ParticleSet::at_rest(vec![Vec3::zeros()], 1e-5, 0.001),
        ..State::default()
    };
    let solver = Solver::new(&cfg, &mut soil_only).unwrap();
    assert_eq!(solver.term_ids(), vec!["dem.contact", "capillary.bridge"]);
    assert!(!solver.needs().coupling);
    assert_eq!(solver.pruned_terms().len(), 3);
}

#[test]
fn wetness_is_remembered_unless_switched_off() {
    for remember in [true, false] {
        let (mut cfg, mut state) = mixture(0.05, vec![]);
        cfg.coupling.remember_wetness = remember;
        // Move the water far away after a first step: the grains dry unless remembered.
        let mut solver = Solver::new(&cfg, &mut state).unwrap();
        solver.step(&mut state).unwrap();
        let wet = solver.coupling_fields().soil_saturation.iter().sum::<f64>();
        assert!(wet > 0.0);
        for x in state.water.position.iter_mut() {
            *x += Vec3::new(10.0, 0.0, 0.0);
        }
        solver.step(&mut state).unwrap();
        let after = solver.coupling_fields().soil_saturation.iter().sum::<f64>();
        if remember {
            assert_eq!(after, wet, "remembered wetness changed");
        } else {
            assert_eq!(after, 0.0, "dry grains kept a saturation");
        }
    }
}
