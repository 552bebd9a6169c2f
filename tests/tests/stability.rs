//! Stability on stiff and extreme inputs (VALIDATION §8).

use integration_tests::{water_config, water_state};
use loam_base::{BoundarySet, ParticleSet, State, Vec3};
use solver::geometry::{self, WallSampling};
use solver::{BoundViolation, Solver, SolverError};

#[test]
fn isolated_particle_falls_ballistically() {
    let r = 0.01;
    let mut state = water_state(vec![Vec3::new(0.0, 0.0, 1.0)], r);
    state.water.velocity[0] = Vec3::new(0.3, 0.0, 0.0);
    let config = water_config(r, 20.0);
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let t = 0.3;
    solver.advance_to(&mut state, t).unwrap();
    let g = 9.81;
    let x = state.water.position[0];
    // Symplectic Euler on constant gravity: z_n = z0 - g t²/2 - g t Δt/2 exactly for a constant
    // step; with a shortened last step the deviation is bounded by g t Δt_max / 2.
    let bound = 0.5 * g * t * solver.stats().dt_max + 1e-12;
    assert!(
        (x.z - (1.0 - 0.5 * g * t * t)).abs() <= bound,
        "z = {}, bound {bound}",
        x.z
    );
    assert!((x.x - 0.3 * t).abs() < 1e-12);
    assert!((state.water.velocity[0].z + g * t).abs() < 1e-9);
    // With no neighbour the density is the self term m W(0).
    let w = solver.water().unwrap();
    assert!((solver.fluid_fields().density[0] - w.particle_mass() * w.kernel.value_at_zero()).abs() < 1e-9);
}

#[test]
fn coincident_particles_stay_finite() {
    let r = 0.01;
    let p = Vec3::new(0.1, 0.2, 0.3);
    let mut state = water_state(vec![p, p, p + Vec3::new(0.005, 0.0, 0.0)], r);
    // a boundary particle at the same place as a water particle
    state.boundary = BoundarySet::new(vec![p, p + Vec3::new(0.0, 0.0, -0.02)]);
    state.water.velocity[1] = Vec3::new(0.0, 0.0, -1.0);
    let mut config = water_config(r, 20.0);
    config.settings.gravity = [0.0; 3];
    let mut solver = Solver::new(&config, &mut state).unwrap();
    // The coincident particles are blown apart faster than this water's speed of sound allows:
    // the run either goes on finite or the watchdog stops it naming the check (never NaN).
    for _ in 0..200 {
        match solver.step(&mut state) {
            Ok(_) => {}
            Err(solver::SolverError::Watchdog { check, .. }) => {
                assert_eq!(check, "mach");
                break;
            }
            Err(e) => panic!("{e}"),
        }
    }
    for x in state.water.position.iter().chain(&state.water.velocity) {
        assert!(x.iter().all(|c| c.is_finite()));
    }
}

/// A 30 m/s jet of water at a wall: with the adaptive step (CFL on c + |v|max) no particle
/// passes through the wall. The speed of sound is 10× the jet speed, as WCSPH requires for a
/// density error of about 1 %.
#[test]
fn fast_jet_does_not_tunnel_through_a_wall() {
    let r = 0.005;
    let spacing = 2.0 * r;
    // A 6×6×10-particle slug moving at +30 m/s towards the wall x = 0.3 of a closed box.
    let jet = geometry::fill_box(Vec3::new(0.05, 0.05, 0.05), Vec3::new(0.15, 0.11, 0.11), spacing);
    let mut state = water_state(jet, r);
    for v in &mut state.water.velocity {
        *v = Vec3::new(30.0, 0.0, 0.0);
    }
    let walls = geometry::box_walls(
        Vec3::zeros(),
        Vec3::new(0.3, 0.16, 0.16),
        WallSampling {
            open_top: false,
            ..WallSampling::open_tank(spacing)
        },
    );
    state.boundary = BoundarySet::new(walls);
    let mut config = water_config(r, 300.0);
    config.settings.gravity = [0.0; 3];
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let mut max_x: f64 = 0.0;
    while state.time < 0.03 {
        solver.step(&mut state).unwrap();
        max_x = state.water.position.iter().map(|x| x.x).fold(max_x, f64::max);
    }
    // The wall's boundary layer sits at x = 0.3 + 0.6 Δx; no particle centre may cross it.
    let wall = 0.3 + geometry::WALL_OFFSET * spacing;
    assert!(max_x < wall, "a particle reached x = {max_x} (wall layer at {wall})");
    // The jet has hit and turned: the mean x-velocity is no longer +30 m/s.
    let mean_vx = state.water.velocity.iter().map(|v| v.x).sum::<f64>() / state.water.len() as f64;
    assert!(mean_vx < 10.0, "mean vx = {mean_vx}");
    // The CFL bound on c + |v| was the active one at least once.
    assert!(solver.stats().active_bound_counts.get("sph.cfl").copied().unwrap_or(0) > 0);
}

#[test]
fn forced_step_above_the_bound_is_reported_and_the_state_kept() {
    let r = 0.01;
    let positions = geometry::fill_box(Vec3::zeros(), Vec3::repeat(0.1), 2.0 * r);
    let mut state = water_state(positions, r);
    let mut config = water_config(r, 20.0);
    // The CFL bound is 0.4 r / c = 2e-4 s; force 1e-3 s.
    config.settings.fixed_dt = Some(1e-3);
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let before = state.clone();
    let err = solver.step(&mut state).unwrap_err();
    match &err {
        SolverError::StepAboveBound {
            bound,
            dt,
            max_dt,
            step,
            ..
        } => {
            assert_eq!(*bound, "sph.cfl");
            assert_eq!(*dt, 1e-3);
            assert!(*max_dt < 2.1e-4 && *max_dt > 1.9e-4, "{max_dt}");
            assert_eq!(*step, 0);
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("fixed_dt"));
    assert_eq!(state.water.position.len(), before.water.position.len());
    // The reorder stage may have permuted the particles; the set of states is unchanged.
    let mut a: Vec<(u32, [f64; 3])> = state
        .water
        .id
        .iter()
        .zip(&state.water.position)
        .map(|(i, x)| (*i, [x.x, x.y, x.z]))
        .collect();
    a.sort_by_key(|k| k.0);
    let b: Vec<(u32, [f64; 3])> = before
        .water
        .id
        .iter()
        .zip(&before.water.position)
        .map(|(i, x)| (*i, [x.x, x.y, x.z]))
        .collect();
    assert_eq!(a, b);
    assert_eq!(state.time, 0.0);

    // With `record`, the step is taken and counted.
    config.settings.bound_violation = BoundViolation::Record;
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.step(&mut state).unwrap();
    assert_eq!(solver.stats().bound_violations, 1);
}

#[test]
fn soil_only_state_without_terms_falls_freely() {
    // No term: nothing is prepared, grains fall under gravity.
    let mut state = State {
        soil: ParticleSet::at_rest(vec![Vec3::zeros(); 3], 1e-3, 0.005),
        ..State::default()
    };
    let config = solver::SolverConfig::default();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.1).unwrap();
    assert!(state.soil.velocity.iter().all(|v| (v.z + 0.981).abs() < 1e-9));
    assert!(!solver.stats().stage_seconds.contains_key("neighbour_search"));
    assert!(!solver.stats().stage_seconds.contains_key("density"));
}
