//! Soil sub-steps (`[solver] max_soil_substeps`): grains take several steps of their own in
//! one water step when their bounds are below the water's. Momentum is exchanged, not
//! created; one sub-step per step is the plain step to the bit; the sub-stepped grains follow
//! the grains of a run where everything takes the soil's step.

use integration_tests::{assert_momentum_exchanged, soil_momentum, substep_mixture as mixture, water_momentum};
use loam_base::State;
use solver::{Solver, SolverConfig};

fn run(cfg: &SolverConfig, mut state: State, t_end: f64) -> (State, solver::RunStats) {
    let mut solver = Solver::new(cfg, &mut state).unwrap();
    solver.advance_to(&mut state, t_end).unwrap();
    (state, solver.stats().clone())
}

#[test]
fn substeps_exchange_momentum_without_creating_it() {
    let (cfg, mut state) = mixture(true, 32);
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let p0 = water_momentum(&state) + soil_momentum(&state);
    let soil0 = soil_momentum(&state);
    for _ in 0..15 {
        solver.step(&mut state).unwrap();
    }
    let stats = solver.stats();
    assert!(
        stats.soil_substeps_max > 1 && stats.soil_substeps > stats.steps,
        "no sub-steps were taken: {stats:?}"
    );
    assert_momentum_exchanged(p0, soil0, &state);
    // The soil's own bound set the sub-steps, and run.json's figures add up.
    assert!(
        stats
            .soil_active_bound_counts
            .keys()
            .any(|b| b.starts_with("dem.") || b.starts_with("capillary.")),
        "{:?}",
        stats.soil_active_bound_counts
    );
    assert_eq!(stats.soil_active_bound_counts.values().sum::<u64>(), stats.steps);
    assert!(stats.stage_seconds.contains_key("soil_substeps"));
}

/// Where the water's step is below the soil's bounds (WCSPH, bound by a high speed of
/// sound), sub-steps allowed or not give the same run, to the bit.
#[test]
fn one_substep_is_the_plain_step_to_the_bit() {
    let soften = |(mut cfg, state): (SolverConfig, State)| {
        // A stiffer equation of state: the speed of sound sets a step below the soil's bounds.
        if let Some(water) = cfg.water.as_mut() {
            water.material.speed_of_sound *= 4.0;
        }
        (cfg, state)
    };
    let (with, state) = soften(mixture(false, 32));
    let (without, _) = soften(mixture(false, 1));
    let (a, stats) = run(&with, state.clone(), 2e-3);
    let (b, plain) = run(&without, state, 2e-3);
    assert!(stats.steps > 10);
    assert_eq!(stats.soil_substeps, stats.steps, "k > 1 somewhere: {stats:?}");
    assert_eq!(plain.soil_substeps, 0);
    assert_eq!(stats.steps, plain.steps);
    for (x, y) in a
        .soil
        .position
        .iter()
        .chain(&a.water.position)
        .zip(b.soil.position.iter().chain(&b.water.position))
    {
        assert_eq!(x, y);
    }
}

/// The grains sub-stepped in DFSPH water's long steps follow the grains of the same run with
/// every step at the soil's bound (max_soil_substeps = 1): the drag drives them towards the
/// water's velocity at the same rate.
#[test]
fn substepped_grains_follow_the_small_step_run() {
    let (sub, state) = mixture(true, 32);
    let (plain, _) = mixture(true, 1);
    let t_end = 0.02;
    let (a, stats) = run(&sub, state.clone(), t_end);
    let (b, small) = run(&plain, state.clone(), t_end);
    assert!(
        stats.soil_substeps_max > 1 && small.steps > 2 * stats.steps,
        "{stats:?} vs {small:?}"
    );
    let mean = |s: &State| soil_momentum(s) / s.soil.mass.iter().sum::<f64>();
    let (va, vb, v0) = (mean(&a), mean(&b), mean(&state));
    // Both moved the grains well away from their start; they agree to 1 % of that (measured:
    // 0.26 %, with up to 14 sub-steps, 41 water steps against 536 steps).
    assert!((vb - v0).norm() > 0.05, "{v0:?} → {vb:?}");
    assert!(
        (va - vb).norm() < 0.01 * (vb - v0).norm(),
        "sub-steps {va:?}, small steps {vb:?}, start {v0:?}"
    );
}

/// A scene whose water comes later (poured by an emitter, as in the chess and bunny scenes)
/// has no water at its start: the grains take sub-steps from the first step on, with the
/// water step set by `max_soil_substeps` soil steps.
#[test]
fn grains_take_substeps_before_the_water_arrives() {
    let (cfg, mut state) = mixture(true, 32);
    state.water = Default::default();
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let report = solver.step(&mut state).unwrap();
    assert!(report.soil_substeps > 1, "no sub-steps without water: {report:?}");
    let stats = solver.stats();
    assert_eq!(stats.soil_substeps, u64::from(report.soil_substeps));
}
