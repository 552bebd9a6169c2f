//! Solver behaviour: error reporting, pruning, determinism, conservation.

use integration_tests::{water_config, water_momentum, water_state};
use loam_base::{Forces, Needs, StepContext, Term, TermError, TermId, Vec3};
use solver::{Solver, SolverError, SolverSettings};
use validation::setups;

/// A term that produces NaN on one particle (by id) after a given step.
struct PoisonTerm {
    target_id: u32,
    from_step: u64,
}

impl Term for PoisonTerm {
    fn id(&self) -> TermId {
        "test.poison"
    }
    fn needs(&self) -> Needs {
        Needs::NONE
    }
    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        if ctx.state.step >= self.from_step {
            for (i, id) in ctx.state.water.id.iter().enumerate() {
                if *id == self.target_id {
                    forces.water[i].x = f64::NAN;
                }
            }
        }
        Ok(())
    }
}

#[test]
fn nan_names_the_particle_the_term_and_the_step_and_keeps_the_state() {
    let (config, mut state) = setups::lobovsky_dam_break(0.05).build();
    let mut solver = Solver::builder(&config)
        .term(Box::new(PoisonTerm {
            target_id: 17,
            from_step: 3,
        }))
        .build(&mut state)
        .unwrap();
    for _ in 0..3 {
        solver.step(&mut state).unwrap();
    }
    let before = state.clone();
    let err = solver.step(&mut state).unwrap_err();
    match &err {
        SolverError::NonFinite {
            step,
            particle_id,
            term,
            quantity,
            ..
        } => {
            assert_eq!((*step, *particle_id, *term, *quantity), (3, 17, "test.poison", "force"));
        }
        other => panic!("unexpected error: {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("water particle 17") && msg.contains("test.poison") && msg.contains("step 3"),
        "{msg}"
    );
    assert_eq!(state.time, before.time);
    assert_eq!(state.step, before.step);
    // Positions and velocities by id are those before the failed step.
    let by_id = |s: &loam_base::State| {
        let mut v: Vec<(u32, Vec3, Vec3)> = (0..s.water.len())
            .map(|i| (s.water.id[i], s.water.position[i], s.water.velocity[i]))
            .collect();
        v.sort_by_key(|t| t.0);
        v
    };
    assert_eq!(by_id(&state), by_id(&before));
}

/// A term that reads the water grid without declaring it.
struct Undeclared;

impl Term for Undeclared {
    fn id(&self) -> TermId {
        "test.undeclared"
    }
    fn needs(&self) -> Needs {
        Needs::NONE
    }
    fn accumulate(&self, ctx: &StepContext<'_>, _forces: &mut Forces) -> Result<(), TermError> {
        ctx.water_grid().map(|_| ())
    }
}

#[test]
fn reading_an_undeclared_input_is_an_error() {
    let mut state = water_state(vec![Vec3::zeros()], 0.01);
    let mut solver = Solver::builder(&solver::SolverConfig::default())
        .term(Box::new(Undeclared))
        .build(&mut state)
        .unwrap();
    let err = solver.step(&mut state).unwrap_err();
    assert!(
        matches!(
            err,
            SolverError::Term {
                id: "test.undeclared",
                cause: TermError::MissingInput(_)
            }
        ),
        "{err}"
    );
}

#[test]
fn invalid_initial_states_and_configs_are_rejected_clearly() {
    let mut state = water_state(vec![Vec3::zeros(), Vec3::new(f64::NAN, 0.0, 0.0)], 0.01);
    let err = Solver::new(&water_config(0.01, 20.0), &mut state)
        .unwrap_err()
        .to_string();
    assert!(err.contains("water particle 1") && err.contains("non-finite"), "{err}");

    let mut state = water_state(vec![Vec3::zeros()], 0.01);
    let mut config = water_config(0.01, 20.0);
    config.terms.push(config.terms[0].clone());
    let err = Solver::new(&config, &mut state).unwrap_err().to_string();
    assert!(err.contains("listed twice"), "{err}");

    let mut config = water_config(0.01, 20.0);
    config.settings = SolverSettings {
        max_dt: -1.0,
        ..SolverSettings::default()
    };
    let err = Solver::new(&config, &mut state).unwrap_err().to_string();
    assert!(err.contains("max_dt"), "{err}");

    let mut config = water_config(0.01, 20.0);
    config.water.as_mut().unwrap().particle_radius = 0.0;
    let err = Solver::new(&config, &mut state).unwrap_err().to_string();
    assert!(err.contains("particle_radius"), "{err}");
}

#[test]
fn only_what_the_terms_need_is_prepared() {
    let (mut config, mut state) = setups::lobovsky_dam_break(0.05).build();
    let solver = Solver::new(&config, &mut state).unwrap();
    assert!(solver.needs().water_neighbors && solver.needs().fluid_density && solver.needs().boundary_neighbors);
    config.terms.clear();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    assert_eq!(solver.needs(), Needs::NONE);
    solver.step(&mut state).unwrap();
    assert!(
        solver.fluid_fields().density.is_empty(),
        "no density without a term that needs it"
    );
    assert!(!solver.stats().stage_seconds.contains_key("neighbour_search"));
}

#[test]
fn wcsph_conserves_momentum_to_round_off() {
    // A jittered blob with random velocities, no gravity, no walls: pair forces cancel.
    let r = 0.01;
    let mut rng = solver::geometry::SplitMix64(3);
    let positions: Vec<Vec3> = solver::geometry::fill_box(Vec3::zeros(), Vec3::repeat(0.16), 2.0 * r)
        .into_iter()
        .map(|x| x + rng.next_centred() * r)
        .collect();
    let mut state = water_state(positions, r);
    for v in &mut state.water.velocity {
        *v = rng.next_centred();
    }
    let mut config = water_config(r, 20.0);
    config.settings.gravity = [0.0; 3];
    let p0 = water_momentum(&state);
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let mut impulse_scale = 0.0;
    for _ in 0..20 {
        let m_before: f64 = state
            .water
            .velocity
            .iter()
            .zip(&state.water.mass)
            .map(|(v, m)| v.norm() * m)
            .sum();
        solver.step(&mut state).unwrap();
        impulse_scale += m_before;
    }
    let drift = (water_momentum(&state) - p0).norm();
    assert!(
        drift <= 1e-12 * impulse_scale,
        "momentum drift {drift:e} (scale {impulse_scale:e})"
    );
}

fn run_positions(threads: usize, reorder_interval: u32) -> Vec<(u32, [u64; 3])> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let (mut config, mut state) = setups::lobovsky_dam_break(0.04).build();
        config.settings.reorder_interval = reorder_interval;
        let mut solver = Solver::new(&config, &mut state).unwrap();
        for _ in 0..40 {
            solver.step(&mut state).unwrap();
        }
        let mut v: Vec<(u32, [u64; 3])> = state
            .water
            .id
            .iter()
            .zip(&state.water.position)
            .map(|(i, x)| (*i, [x.x.to_bits(), x.y.to_bits(), x.z.to_bits()]))
            .collect();
        v.sort_by_key(|t| t.0);
        v
    })
}

#[test]
fn parallel_equals_serial_bit_for_bit() {
    assert_eq!(run_positions(1, 25), run_positions(2, 25));
    assert_eq!(run_positions(1, 25), run_positions(3, 25));
}

#[test]
fn reordering_changes_only_the_summation_order() {
    let a = run_positions(2, 0);
    let b = run_positions(2, 1);
    let max_diff = a
        .iter()
        .zip(&b)
        .map(|((ia, xa), (ib, xb))| {
            assert_eq!(ia, ib);
            (0..3)
                .map(|k| (f64::from_bits(xa[k]) - f64::from_bits(xb[k])).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(max_diff < 1e-9, "positions differ by {max_diff} m");
}
