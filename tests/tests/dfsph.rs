//! Incompressible water (`sph.dfsph`) in the whole step: at rest, momentum, the refusals, and
//! the stiff and extreme inputs of VALIDATION §8 (a 20 m column, a 30 m/s jet, a tolerance of
//! 1e-5).

use integration_tests::{water_momentum, water_state};
use loam_base::{BoundarySet, Real, State, TermError, Vec3};
use solver::geometry::{self, WallSampling};
use solver::{Solver, SolverConfig, SolverError, SolverSettings, TermConfig};
use sph_core::{AkinciBoundaryParams, DfsphParams, OnIterationLimit, WaterParams};
use validation::setups::{GRAVITY, WaterInTank, WaterSolver};

/// A water-only configuration with `sph.dfsph` (parameters `p`) and the walls.
fn dfsph_config(r: Real, p: DfsphParams) -> SolverConfig {
    SolverConfig {
        water: Some(WaterParams::new(r, 20.0)),
        terms: vec![
            TermConfig::Dfsph(p),
            TermConfig::AkinciBoundary(AkinciBoundaryParams { friction: 0.0 }),
        ],
        settings: SolverSettings::default(),
        ..SolverConfig::default()
    }
}

/// A `depth`-deep block of water filling a tank of that width, with `sph.dfsph`.
fn tank(depth: Real, spacing: Real, p: DfsphParams) -> (SolverConfig, State) {
    WaterInTank {
        tank: Vec3::new(depth, depth, 1.5 * depth),
        water_lo: Vec3::zeros(),
        water_hi: Vec3::new(depth, depth, depth),
        spacing,
        speed_of_sound: 20.0,
        viscosity: 0.0,
        wall_friction: 0.0,
        walls: WallSampling::open_tank(spacing),
        solver: WaterSolver::Dfsph(p),
    }
    .build()
}

fn max_speed(state: &State) -> Real {
    state.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max)
}

fn all_finite(state: &State) -> bool {
    state
        .water
        .position
        .iter()
        .chain(&state.water.velocity)
        .all(|x| x.iter().all(|c| c.is_finite()))
}

/// Water at rest in a tank stays at rest with steps set by the flow (not a speed of sound), its
/// density within the solve's tolerance, and the pressure the projection reports is the
/// hydrostatic `ρ g (H − z)` in the interior (the reference is the formula, not the code).
#[test]
fn water_at_rest_in_a_tank_has_the_hydrostatic_pressure() {
    let (depth, spacing) = (0.2, 0.02);
    let (config, mut state) = tank(depth, spacing, DfsphParams::default());
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.6).unwrap();
    let stats = solver.stats();
    assert!(stats.steps < 400, "{} steps for 0.6 s", stats.steps);
    // At rest to a few percent of √(g H) = 1.4 m/s (the solve's tolerance leaves a little noise).
    assert!(max_speed(&state) < 0.1, "{} m/s", max_speed(&state));
    let projection = stats.projection.as_ref().expect("projection stats");
    assert_eq!(projection.density.unconverged, 0);
    assert!(projection.density.max_error <= 5e-4 + 1e-12);
    // Pressure against depth in the interior (away from walls and the surface by a support).
    let (pressure, support) = (&solver.fluid_fields().pressure, 2.0 * spacing);
    let (mut err, mut n) = (0.0, 0);
    for (x, p) in state.water.position.iter().zip(pressure) {
        let interior = [x.x, x.y].iter().all(|c| *c > support && *c < depth - support) && x.z > support;
        let below = depth - x.z;
        if interior && below > support {
            err += (p - 1000.0 * GRAVITY * below).abs() / (1000.0 * GRAVITY * depth);
            n += 1;
        }
    }
    assert!(n > 20, "{n} interior particles");
    let mean = err / n as Real;
    assert!(mean < 0.1, "mean pressure error {mean} of ρgH over {n} particles");
}

/// Steps shortened to land on close-spaced times (frames, samples) leave slivers of a step; the
/// constant-density solve then removes the compression at the rate of a full step, so water at
/// rest stays at rest (solving over the sliver itself asks for unbounded velocities).
#[test]
fn slivers_of_a_step_leave_water_at_rest() {
    let (config, mut state) = tank(0.2, 0.02, DfsphParams::default());
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.3).unwrap();
    for k in 1..=200 {
        // A step of the bound, then a sliver of 1e-7 s, and so on.
        let t = state.time + if k % 2 == 0 { 1e-7 } else { 2e-3 };
        solver.advance_to(&mut state, t).unwrap();
    }
    assert!(max_speed(&state) < 0.1, "{} m/s", max_speed(&state));
}

/// Without walls and gravity the pressure solves and the viscosity only exchange momentum
/// between particles: the total is kept to round-off through compressions and collisions.
#[test]
fn the_projection_exchanges_momentum_and_creates_none() {
    let r = 0.01;
    let spacing = 2.0 * r;
    // Two blocks, one 3 % compressed, colliding at 2 m/s.
    let mut positions = geometry::fill_box(Vec3::zeros(), Vec3::repeat(0.12), 0.97 * spacing);
    let second = geometry::fill_box(Vec3::new(0.14, 0.0, 0.0), Vec3::new(0.22, 0.12, 0.12), spacing);
    let first = positions.len();
    positions.extend(second);
    let mut state = water_state(positions, r);
    for v in &mut state.water.velocity[first..] {
        *v = Vec3::new(-2.0, 0.3, 0.0);
    }
    let mut config = dfsph_config(
        r,
        DfsphParams {
            viscosity: 1e-2,
            ..DfsphParams::default()
        },
    );
    config.settings.gravity = [0.0; 3];
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let before = water_momentum(&state);
    let scale: Real = state
        .water
        .velocity
        .iter()
        .zip(&state.water.mass)
        .map(|(v, m)| v.norm() * m)
        .sum();
    for _ in 0..40 {
        solver.step(&mut state).unwrap();
    }
    let after = water_momentum(&state);
    assert!((after - before).norm() <= 1e-10 * scale, "{before:?} → {after:?}");
    assert!(solver.stats().projection.as_ref().unwrap().density.iterations > 40);
}

#[test]
fn two_water_solvers_are_refused() {
    let r = 0.01;
    let mut config = dfsph_config(r, DfsphParams::default());
    config.terms.push(TermConfig::Wcsph(Default::default()));
    let mut state = water_state(vec![Vec3::zeros()], r);
    let e = Solver::new(&config, &mut state).unwrap_err().to_string();
    assert!(
        e.contains("two solvers") && e.contains("sph.wcsph") && e.contains("sph.dfsph"),
        "{e}"
    );
}

#[test]
fn the_intrinsic_pore_model_is_refused_with_dfsph() {
    let r = 0.01;
    let mut config = dfsph_config(r, DfsphParams::default());
    config.soil = Some(Default::default());
    config.terms.push(TermConfig::SeepageBuoyancy(Default::default()));
    config.coupling.pore_pressure = seepage::PorePressure::Intrinsic;
    let mut state = water_state(vec![Vec3::zeros()], r);
    let e = Solver::new(&config, &mut state).unwrap_err().to_string();
    assert!(e.contains("intrinsic") && e.contains("sph.dfsph"), "{e}");
}

/// A 20 m column of water (0.2 m particles) falling into its tank: the pressure at the bottom
/// (~2 bar) needs no speed of sound; the run stays finite, no particle leaves through the floor,
/// the density stays within a percent, and the pressure of its bottom fifth, averaged over the
/// last second, is hydrostatic within 40 % (measured 1.25×; WCSPH with c = 200 m/s gives 1.35× at
/// 3 s on this coarse 5-particle-wide column, whose lattice rearranges under 2 bar).
#[test]
fn a_20_m_column_stays_stable() {
    let spacing = 0.4;
    let (config, mut state) = WaterInTank {
        tank: Vec3::new(2.0, 2.0, 22.0),
        water_lo: Vec3::zeros(),
        water_hi: Vec3::new(2.0, 2.0, 20.0),
        spacing,
        speed_of_sound: 20.0,
        viscosity: 0.0,
        wall_friction: 0.0,
        walls: WallSampling::open_tank(spacing),
        solver: WaterSolver::Dfsph(DfsphParams::default()),
    }
    .build();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 2.0).unwrap();
    // The pressure of the bottom fifth against `ρ g (H − z)`, averaged over the steps of the
    // last second (one step's pressure is noisy: the solve's stiffness also removes the leftover
    // compression, at a rate set by the step).
    let (mut p_sum, mut hydrostatic_sum) = (0.0, 0.0);
    while state.time < 3.0 {
        solver.step(&mut state).unwrap();
        let surface = state.water.position.iter().map(|x| x.z).fold(Real::MIN, Real::max);
        for (x, p) in state.water.position.iter().zip(&solver.fluid_fields().pressure) {
            if x.z < 0.2 * surface {
                p_sum += p;
                hydrostatic_sum += 1000.0 * GRAVITY * (surface - x.z);
            }
        }
    }
    assert!(all_finite(&state));
    let lowest = state.water.position.iter().map(|x| x.z).fold(Real::INFINITY, Real::min);
    assert!(lowest > -0.5 * spacing, "a particle reached z = {lowest}");
    let rho = &solver.fluid_fields().density;
    let compression = rho.iter().fold(0.0 as Real, |a, r| a.max(*r)) / 1000.0 - 1.0;
    assert!(compression < 0.01, "largest compression {compression}");
    // The lattice rearranges under 2 bar (WCSPH with c = 200 m/s does the same, mean speed
    // 1.3 m/s at 3 s), but no particle comes near the free-fall speed √(2 g H) ≈ 20 m/s.
    assert!(max_speed(&state) < 5.0, "{} m/s", max_speed(&state));
    let ratio = p_sum / hydrostatic_sum;
    assert!((ratio - 1.0).abs() < 0.4, "bottom pressure {ratio} × hydrostatic");
}

/// A 30 m/s jet of water at a wall: the flow's CFL bound keeps every particle on the near side
/// of the wall, and nothing becomes non-finite (no speed of sound is needed for the impact).
#[test]
fn a_30_m_s_jet_does_not_tunnel_through_a_wall() {
    let r = 0.005;
    let spacing = 2.0 * r;
    let jet = geometry::fill_box(Vec3::new(0.05, 0.05, 0.05), Vec3::new(0.15, 0.11, 0.11), spacing);
    let mut state = water_state(jet, r);
    for v in &mut state.water.velocity {
        *v = Vec3::new(30.0, 0.0, 0.0);
    }
    let closed = WallSampling {
        open_top: false,
        ..WallSampling::open_tank(spacing)
    };
    state.boundary = BoundarySet::new(geometry::box_walls(Vec3::zeros(), Vec3::new(0.3, 0.16, 0.16), closed));
    let mut config = dfsph_config(r, DfsphParams::default());
    config.settings.gravity = [0.0; 3];
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let mut max_x: Real = 0.0;
    while state.time < 0.03 {
        solver.step(&mut state).unwrap();
        max_x = state.water.position.iter().map(|x| x.x).fold(max_x, Real::max);
    }
    assert!(all_finite(&state));
    // The wall's boundary layer sits at x = 0.3 + 0.6 Δx; no particle centre may cross it.
    let wall = 0.3 + geometry::WALL_OFFSET * spacing;
    assert!(max_x < wall, "a particle reached x = {max_x} (wall layer at {wall})");
    // The jet has hit and turned: the mean x-velocity is no longer +30 m/s.
    let mean_vx = state.water.velocity.iter().map(|v| v.x).sum::<Real>() / state.water.len() as Real;
    assert!(mean_vx < 10.0, "mean vx = {mean_vx}");
    assert!(max_speed(&state) < 40.0, "{} m/s", max_speed(&state));
}

/// A density tolerance of 1e-5 with few iterations: by default the run goes on and counts the
/// solves that stopped at the limit; told to stop, it stops with the error naming the solve, the
/// iterations and the error reached. Never a non-finite state.
#[test]
fn a_tolerance_of_1e_5_ends_stable_or_with_a_named_error() {
    let strict = |on_iteration_limit| DfsphParams {
        density_tolerance: 1e-5,
        max_iterations: 4,
        on_iteration_limit,
        ..DfsphParams::default()
    };
    let (config, mut state) = tank(0.16, 0.02, strict(OnIterationLimit::Warn));
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.2).unwrap();
    assert!(all_finite(&state));
    let density = &solver.stats().projection.as_ref().unwrap().density;
    assert!(density.unconverged > 0 && density.max_iterations == 4, "{density:?}");
    // The first solve at the limit is the watchdog's warning, once, naming the tolerance.
    let warned: Vec<_> = solver
        .stats()
        .warnings
        .iter()
        .filter(|w| w.check == "density_solve")
        .collect();
    assert_eq!(warned.len(), 1, "{:?}", solver.stats().warnings);
    assert!(warned[0].message.contains("density_tolerance"), "{}", warned[0].message);

    let (config, mut state) = tank(0.16, 0.02, strict(OnIterationLimit::Stop));
    let mut solver = Solver::new(&config, &mut state).unwrap();
    match solver.advance_to(&mut state, 0.2) {
        Err(SolverError::Term {
            id: "sph.dfsph",
            cause:
                TermError::NotConverged {
                    iterations: 4,
                    error,
                    tolerance,
                    ..
                },
        }) => assert!(error > tolerance && error.is_finite()),
        other => panic!("expected the iteration limit, got {other:?}"),
    }
    assert!(all_finite(&state));

    // With the iterations it needs, the strict tolerance is reached.
    let (config, mut state) = tank(
        0.16,
        0.02,
        DfsphParams {
            density_tolerance: 1e-5,
            max_iterations: 1000,
            ..DfsphParams::default()
        },
    );
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.2).unwrap();
    let density = &solver.stats().projection.as_ref().unwrap().density;
    assert_eq!(density.unconverged, 0, "{density:?}");
    assert!(density.max_error <= 1e-5);
    assert!(solver.stats().warnings.iter().all(|w| w.check != "density_solve"));
}

/// A step whose constant-density solve stops at its iteration limit is taken again with half
/// the step, and the attempt handed back leaves nothing behind: the step taken is, to the bit,
/// the first step of the same run with that step as its largest. The steps after it are held
/// by `sph.density_solve`; every accepted solve converged, and the water stays at rest.
#[test]
fn an_unconverged_step_is_taken_again_with_half_the_step() {
    // The first step from rest at `max_dt` needs more than 4 iterations for 0.005 %.
    let few = DfsphParams {
        max_iterations: 4,
        density_tolerance: 5e-5,
        ..DfsphParams::default()
    };
    let (config, mut state) = tank(0.4, 0.02, few.clone());
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let first = solver.step(&mut state).unwrap();
    let projection = solver.stats().projection.clone().unwrap();
    assert_eq!(first.active_bound, "sph.density_solve");
    assert!(first.dt < config.settings.max_dt, "{first:?}");
    assert!(projection.retried_steps >= 1, "{projection:?}");
    assert_eq!((projection.density.solves, projection.density.unconverged), (1, 0));

    let mut held = config.clone();
    held.settings.max_dt = first.dt;
    let (_, mut same) = tank(0.4, 0.02, few.clone());
    let mut direct = Solver::new(&held, &mut same).unwrap();
    assert_eq!(direct.step(&mut same).unwrap().dt, first.dt);
    assert_eq!(same.water.position, state.water.position);
    assert_eq!(same.water.velocity, state.water.velocity);
    assert_eq!(direct.stats().projection.as_ref().unwrap().retried_steps, 0);

    solver.advance_to(&mut state, 0.1).unwrap();
    let stats = solver.stats();
    assert!(all_finite(&state));
    let projection = stats.projection.as_ref().unwrap();
    assert_eq!(projection.density.unconverged, 0, "{projection:?}");
    assert!(stats.active_bound_counts["sph.density_solve"] > 0, "{stats:?}");
    // The settling column's noise (≈ 0.3 m/s at this spacing with the default tolerance).
    let settling = 0.25 * (GRAVITY * 0.4).sqrt();
    assert!(max_speed(&state) < settling, "{} m/s", max_speed(&state));

    // Resumed from its step memory (a checkpoint's), the run goes on bit for bit: the bound
    // is part of it.
    let mut resumed = Solver::new(&config, &mut state.clone()).unwrap();
    resumed.restore_step_memory(&solver.step_memory()).unwrap();
    let mut copy = state.clone();
    for _ in 0..3 {
        let (a, b) = (solver.step(&mut state).unwrap(), resumed.step(&mut copy).unwrap());
        assert_eq!((a.dt, a.active_bound), (b.dt, b.active_bound));
    }
    assert_eq!(copy.water.position, state.water.position);

    // Told to go on instead, the same run accepts solves far above the tolerance.
    let warn = DfsphParams {
        on_iteration_limit: OnIterationLimit::Warn,
        ..few
    };
    let (config, mut state) = tank(0.4, 0.02, warn);
    let mut solver = Solver::new(&config, &mut state).unwrap();
    solver.advance_to(&mut state, 0.1).unwrap();
    let density = &solver.stats().projection.as_ref().unwrap().density;
    assert!(
        density.unconverged > 0 && density.max_error > 10.0 * 5e-5,
        "{density:?}"
    );
}
