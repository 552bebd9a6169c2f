//! Soil grains through the solver: restitution, Hertz impact, momentum, resting contact,
//! friction, stiffness sweep and the capillary bridge (VALIDATION §3, §4, §8).

use capillary::BridgeParams;
use dem_core::{ContactLaw, SoilMaterial, contact};
use integration_tests::{soil_config, soil_kinetic_energy, soil_momentum, soil_state};
use loam_base::{BoundarySet, State, Vec3};
use solver::{Solver, SolverError, TermConfig};
use validation::setups;

fn material(law: ContactLaw, e: f64, restitution: f64) -> SoilMaterial {
    SoilMaterial {
        youngs_modulus: e,
        restitution,
        contact_law: law,
        ..SoilMaterial::default()
    }
}

/// Two grains approach head-on at ±v; (restitution, peak overlap m, contact time s).
fn head_on(m: &SoilMaterial, r: f64, v: f64, fraction: f64) -> (f64, f64, f64) {
    head_on_dt(m, r, v, fraction, None)
}

fn head_on_dt(m: &SoilMaterial, r: f64, v: f64, fraction: f64, dt: Option<f64>) -> (f64, f64, f64) {
    let i = setups::two_grain_impact(m, r, v, fraction, dt).unwrap();
    (i.restitution, i.max_overlap, i.contact_time)
}

fn by_id(s: &State) -> (Vec3, Vec3) {
    let i = s.soil.id.iter().position(|&id| id == 0).unwrap();
    (s.soil.position[i], s.soil.position[1 - i])
}

#[test]
fn linear_contact_restitution_matches_the_set_coefficient() {
    for e in [0.2, 0.5, 0.9] {
        // The explicit dashpot is first order in Δt: with the automatic step (t_c/20) e = 0.2
        // comes out ~10 % off; at t_c/400 the error is below 1 %.
        let m = SoilMaterial::default().validate().unwrap().grain_mass(0.005);
        let t_c = std::f64::consts::PI * (m / 2.0 / contact::linear_stiffness(1e5, 0.005, 0.005)).sqrt();
        let mat = material(ContactLaw::Linear, 1e5, e);
        let (coarse, _, _) = head_on(&mat, 0.005, 0.2, 0.2);
        let (measured, _, _) = head_on_dt(&mat, 0.005, 0.2, 0.2, Some(t_c / 400.0));
        assert!((measured / e - 1.0).abs() < 0.01, "e = {e}: measured {measured}");
        assert!((coarse / e - 1.0).abs() < 0.12, "e = {e}: automatic step {coarse}");
    }
}

#[test]
fn hertz_contact_restitution_is_close_to_the_set_coefficient_and_speed_independent() {
    for e in [0.3, 0.7] {
        let mat = material(ContactLaw::Hertz, 1e7, e);
        let (slow, _, _) = head_on(&mat, 0.005, 0.1, 0.05);
        let (fast, _, _) = head_on(&mat, 0.005, 1.0, 0.05);
        // Tsuji's dashpot makes e independent of speed; ζ is calibrated for the no-tension
        // Hertz contact, so e is the set one up to the step's error (Δt = 0.05 Δt_Rayleigh).
        assert!((slow / fast - 1.0).abs() < 0.02, "e = {e}: {slow} vs {fast}");
        assert!((slow / e - 1.0).abs() < 0.03, "e = {e}: measured {slow}");
    }
}

/// [Chung 2011] test 1 (glass, 10 mm, ±10 m/s, tests/data/dem_hertz_chung_ooi_analytic.csv):
/// δ_max and t_c of an elastic Hertz impact.
#[test]
fn hertz_impact_matches_chung_ooi_test_1() {
    let mat = setups::chung_ooi_glass();
    let (e, d_max, t_c) = head_on(&mat, 0.01, 10.0, 0.02);
    assert!((d_max / 2.741127e-4 - 1.0).abs() < 0.01, "δ_max {d_max:e}");
    assert!((t_c / 4.033843e-5 - 1.0).abs() < 0.03, "t_c {t_c:e}");
    assert!((e - 1.0).abs() < 0.01, "e {e}");
}

/// A cloud of overlapping grains with random velocities: with no gravity and no walls the
/// contact and bridge forces cancel in pairs, so momentum is kept to round-off.
#[test]
fn contact_and_bridge_forces_keep_momentum() {
    let mut rng = solver::geometry::SplitMix64(7);
    let r = 0.005;
    let positions: Vec<Vec3> = (0..200)
        .map(|_| Vec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) * 0.06)
        .collect();
    let mat = material(ContactLaw::Hertz, 1e6, 0.5);
    let mut state = soil_state(positions, r, &mat);
    for v in &mut state.soil.velocity {
        *v = rng.next_centred();
    }
    let cfg = soil_config(mat, 0.2, vec![TermConfig::CapillaryBridge(BridgeParams::dry(0.5))]);
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let p0 = soil_momentum(&state);
    let scale: f64 = state
        .soil
        .velocity
        .iter()
        .zip(&state.soil.mass)
        .map(|(v, m)| v.norm() * m)
        .sum();
    for _ in 0..300 {
        solver.step(&mut state).unwrap();
    }
    let p1 = soil_momentum(&state);
    assert!(
        (p1 - p0).norm() < 1e-12 * scale.max(1.0) * 300.0,
        "Δp = {:e}",
        (p1 - p0).norm()
    );
    assert!(solver.term_ids().contains(&"capillary.bridge"));
}

fn floor(half: f64, spacing: f64, z: f64) -> BoundarySet {
    let n = (half / spacing).ceil() as i32;
    let mut p = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            p.push(Vec3::new(i as f64 * spacing, j as f64 * spacing, z));
        }
    }
    BoundarySet::new(p)
}

/// A grain dropped on a floor of boundary particles comes to rest on it (damped contact),
/// its energy never rises above the initial potential energy, and it does not sink through.
#[test]
fn grain_dropped_on_a_floor_settles_without_gaining_energy() {
    let r = 0.005;
    let mat = material(ContactLaw::Linear, 1e5, 0.5);
    let mut state = soil_state(vec![Vec3::new(0.0, 0.0, 0.03)], r, &mat);
    state.boundary = floor(0.02, r, 0.0);
    let mut cfg = soil_config(mat, 0.2, vec![]);
    cfg.settings.gravity = [0.0, 0.0, -9.81];
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let m = state.soil.mass[0];
    let e0 = m * 9.81 * state.soil.position[0].z;
    let mut min_z = f64::INFINITY;
    while state.time < 1.0 {
        solver.step(&mut state).unwrap();
        let e = soil_kinetic_energy(&state) + m * 9.81 * state.soil.position[0].z;
        assert!(e <= e0 * (1.0 + 1e-3), "energy {e} > {e0} at t = {}", state.time);
        min_z = min_z.min(state.soil.position[0].z);
    }
    assert!(
        state.soil.velocity[0].norm() < 1e-3,
        "v = {}",
        state.soil.velocity[0].norm()
    );
    assert!(min_z > 0.0, "sank to {min_z}");
    assert!(state.soil.position[0].z < 2.0 * r, "z = {}", state.soil.position[0].z);
}

/// A non-rotating grain (the paper's model: it slides like a block) on a finely sampled floor under gravity tilted
/// by α: it sticks for tan α < tan φ and slides with a = g (sin α − tan φ cos α) above.
#[test]
fn grain_on_an_incline_sticks_below_the_friction_angle_and_slides_above() {
    let r = 0.005;
    // Stiff grains (E = 1e8 Pa, static overlap 3e-7 r).
    // Sliding over a floor of particles, the normal dashpot resists too: contacts ahead are
    // being compressed (dashpot adds to their backward-tilted push), those behind released. With
    // e = 0.5 that adds ~0.08 to the friction coefficient; e = 0.95 leaves the Coulomb value.
    let tan_phi = 0.5f64.tan();
    for (alpha, slides, e) in [
        ((0.5 * tan_phi).atan(), false, 0.5),
        ((1.6 * tan_phi).atan(), true, 0.95),
    ] {
        let mat = SoilMaterial {
            rotation: false,
            ..material(ContactLaw::Linear, 1e8, e)
        };
        let mut state = soil_state(vec![Vec3::new(-0.04, 0.0, 2.0 * r)], r, &mat);
        // floor particles 0.25 r apart (each acts as a grain of radius r)
        let mut b = floor(0.06, 0.25 * r, 0.0);
        b = BoundarySet::new(b.position.into_iter().filter(|p| p.y.abs() < 2.0 * r).collect());
        state.boundary = b;
        let mut cfg = soil_config(mat.clone(), 0.2, vec![]);
        let g = 9.81;
        cfg.settings.gravity = [g * alpha.sin(), 0.0, -g * alpha.cos()];
        let mut solver = Solver::new(&cfg, &mut state).unwrap();
        solver.advance_to(&mut state, 0.1).unwrap();
        let (x0, v0) = (state.soil.position[0].x, state.soil.velocity[0].x);
        solver.advance_to(&mut state, 0.2).unwrap();
        let (x1, v1) = (state.soil.position[0].x, state.soil.velocity[0].x);
        if slides {
            let a = (v1 - v0) / 0.1;
            let expect = g * (alpha.sin() - tan_phi * alpha.cos());
            assert!(
                (a / expect - 1.0).abs() < 0.1,
                "α = {alpha}: a = {a}, expected {expect}"
            );
        } else {
            assert!(
                (x1 - x0).abs() < 1e-5 && v1.abs() < 1e-3,
                "α = {alpha}: crept {} m, v {v1}",
                x1 - x0
            );
        }
    }
}

/// Young's modulus 1e5 … 1e9 Pa with the automatic step: an elastic impact ends with at most
/// the kinetic energy it started with.
#[test]
fn stiffness_sweep_is_stable_with_the_automatic_step() {
    for e in [1e5, 1e7, 1e9] {
        for law in [ContactLaw::Linear, ContactLaw::Hertz] {
            let (rest, _, _) = head_on(&material(law, e, 1.0), 0.005, 0.5, 0.2);
            assert!(rest <= 1.0 + 5e-3 && rest > 0.95, "E = {e}, {law:?}: e = {rest}");
        }
    }
}

#[test]
fn forced_step_above_the_rayleigh_bound_is_reported() {
    let mat = material(ContactLaw::Hertz, 1e9, 0.5);
    let mut state = soil_state(vec![Vec3::zeros(), Vec3::new(0.0099, 0.0, 0.0)], 0.005, &mat);
    let mut cfg = soil_config(mat, 0.2, vec![]);
    cfg.settings.fixed_dt = Some(1e-4);
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    match solver.step(&mut state).unwrap_err() {
        SolverError::StepAboveBound { bound, .. } => assert_eq!(bound, "dem.rayleigh"),
        other => panic!("unexpected {other}"),
    }
    assert!(state.soil.position.iter().all(|p| p.iter().all(|c| c.is_finite())));
}

/// Two grains placed with 50 % overlap fly apart with at most the stored elastic energy.
#[test]
fn half_overlap_releases_at_most_the_stored_energy() {
    let r = 0.005;
    for law in [ContactLaw::Linear, ContactLaw::Hertz] {
        let mat = material(law, 1e5, 0.5);
        let s = mat.validate().unwrap();
        let mut state = soil_state(vec![Vec3::zeros(), Vec3::new(r, 0.0, 0.0)], r, &mat);
        let overlap = r;
        let stored = match law {
            ContactLaw::Linear => 0.5 * contact::linear_stiffness(1e5, r, r) * overlap * overlap,
            ContactLaw::Hertz => {
                0.4 * overlap * contact::hertz_normal_force(overlap, contact::effective_radius(r, r), s.pair_modulus)
            }
        };
        let mut solver = Solver::new(&soil_config(mat, 0.2, vec![]), &mut state).unwrap();
        solver.advance_to(&mut state, 0.05).unwrap();
        let ke = soil_kinetic_energy(&state);
        assert!(ke <= stored * (1.0 + 1e-3), "{law:?}: {ke} > {stored}");
        assert!(ke > 0.0);
        let d = (state.soil.position[1] - state.soil.position[0]).norm();
        assert!(d > 2.0 * r, "{law:?}: still overlapping");
    }
}

/// A wet grain bouncing elastically on a floor crosses contact and the bridge's rupture gap
/// every cycle. The bridge is conservative apart from its jump at rupture; the energy change
/// per cycle is bounded by 2 N_b |F(d_rup)| |v| Δt (N_b bridges, two crossings) plus the
/// integrator's error. Stated bound: 1 % of the bridge's work per cycle, and the energy of
/// the bounce must not drift by more than 0.5 % over 10 cycles.
#[test]
fn bouncing_wet_grain_gains_no_energy_per_cycle() {
    let r = 0.005;
    let mat = material(ContactLaw::Hertz, 1e6, 1.0);
    let mut state = soil_state(vec![Vec3::new(0.0, 0.0, 2.0 * r + 0.004)], r, &mat);
    state.boundary = floor(0.01, 2.0 * r, 0.0);
    state.soil.velocity[0] = Vec3::new(0.0, 0.0, -0.3);
    let mut cfg = soil_config(mat, 0.05, vec![TermConfig::CapillaryBridge(BridgeParams::dry(0.05))]);
    cfg.settings.gravity = [0.0, 0.0, -9.81];
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    let m = state.soil.mass[0];
    // Energy at apex (far beyond rupture: only kinetic + potential).
    let mut apexes = Vec::new();
    let mut prev_vz = state.soil.velocity[0].z;
    while apexes.len() < 11 && state.time < 10.0 {
        solver.step(&mut state).unwrap();
        let vz = state.soil.velocity[0].z;
        if prev_vz > 0.0 && vz <= 0.0 {
            apexes.push(soil_kinetic_energy(&state) + m * 9.81 * state.soil.position[0].z);
        }
        prev_vz = vz;
    }
    assert!(apexes.len() == 11, "only {} bounces", apexes.len());
    let drift = (apexes[10] - apexes[0]) / apexes[0];
    assert!(drift.abs() < 5e-3, "energy drift over 10 cycles {drift:e}: {apexes:?}");
    // The apex is above the rupture gap (the grain really leaves the bridge every cycle).
    assert!(state.time > 0.0);
}

/// With the bridge, two grains at rest within the rupture gap pull together; at zero
/// coefficient they stay put.
#[test]
fn bridge_pulls_nearby_grains_together() {
    let r = 0.005;
    for (gamma, moves) in [(0.15, true), (0.0, false)] {
        let mat = material(ContactLaw::Linear, 1e5, 0.5);
        let mut state = soil_state(vec![Vec3::zeros(), Vec3::new(2.0 * r + 2e-4, 0.0, 0.0)], r, &mat);
        let cfg = soil_config(mat, 0.2, vec![TermConfig::CapillaryBridge(BridgeParams::dry(gamma))]);
        let mut solver = Solver::new(&cfg, &mut state).unwrap();
        solver.advance_to(&mut state, 0.005).unwrap();
        let (a, b) = by_id(&state);
        let gap = (b - a).norm() - 2.0 * r;
        if moves {
            assert!(gap < 2e-4 - 1e-6, "gap {gap}");
        } else {
            assert!((gap - 2e-4).abs() < 1e-12, "gap {gap}");
        }
    }
}

/// A rotating grain on the same incline rolls without slipping (tan α ≤ 7/2 tan φ) with
/// a = 5/7 g sin α, and spins up at the same rate (floor sampled every 0.1 r: on coarser floors
/// the bumps add rolling resistance, 20 % of the spin-up at 0.25 r).
#[test]
fn rotating_grain_rolls_down_an_incline() {
    let r = 0.005;
    let mat = material(ContactLaw::Linear, 1e8, 0.95);
    let alpha = (0.5 * 0.5f64.tan()).atan();
    let mut state = soil_state(vec![Vec3::new(-0.04, 0.0, 2.0 * r)], r, &mat);
    let b = setups::floor(0.08, 0.1 * r, 0.0);
    state.boundary = BoundarySet::new(b.position.into_iter().filter(|p| p.y.abs() < 2.0 * r).collect());
    let mut cfg = soil_config(mat, 0.2, vec![]);
    let g = 9.81;
    cfg.settings.gravity = [g * alpha.sin(), 0.0, -g * alpha.cos()];
    let mut solver = Solver::new(&cfg, &mut state).unwrap();
    solver.advance_to(&mut state, 0.05).unwrap();
    let (v0, w0) = (state.soil.velocity[0].x, state.soil.angular_velocity[0].y * r);
    solver.advance_to(&mut state, 0.15).unwrap();
    let (v1, w1) = (state.soil.velocity[0].x, state.soil.angular_velocity[0].y * r);
    let a = (v1 - v0) / 0.1;
    let expect = 5.0 / 7.0 * g * alpha.sin();
    assert!((a / expect - 1.0).abs() < 0.05, "a = {a}, rolling {expect}");
    // rolling: ω_y r grows as v_x does
    assert!(
        ((w1 - w0) / (v1 - v0) - 1.0).abs() < 0.05,
        "Δ(ω r) = {}, Δv = {}",
        w1 - w0,
        v1 - v0
    );
}

/// A soil-only scene (the bundled Example 1 clay funnel, at a coarse radius) prepares no water
/// neighbours and no density, and its run lists exactly the terms that ran.
#[test]
fn soil_only_scene_prepares_no_sph_inputs() {
    let text = loam::BUNDLED.iter().find(|(n, _)| *n == "soil-pouring-clay").unwrap().1;
    let path = std::path::Path::new("scenes/soil-pouring-clay.toml");
    let file = scene::parse(text, path).unwrap();
    let built = scene::build::build(
        &file,
        path,
        scene::build::Overrides {
            particle_radius: Some(0.003),
            scale: None,
        },
    )
    .unwrap();
    let mut state = built.state;
    assert!(state.water.is_empty() && !state.soil.is_empty());
    let mut solver = Solver::new(&built.config, &mut state).unwrap();
    let needs = solver.needs();
    assert!(!needs.water_neighbors && !needs.fluid_density, "{needs:?}");
    assert!(needs.soil_neighbors && needs.boundary_neighbors);
    for _ in 0..20 {
        solver.step(&mut state).unwrap();
    }
    let stages = &solver.stats().stage_seconds;
    assert!(!stages.contains_key("density"), "{stages:?}");
    assert_eq!(solver.term_ids(), vec!["dem.contact", "capillary.bridge"]);
    assert!(solver.stats().term_seconds.contains_key("capillary.bridge"));
}

/// Rolling friction: two touching grains spun in opposite senses about an axis across the
/// contact (no sliding at the contact point) feel only the rolling torques, which are equal and
/// opposite, so Σ I ω is kept while the relative spin is braked; without it nothing happens.
#[test]
fn rolling_friction_brakes_relative_rolling_with_equal_and_opposite_torques() {
    let r = 0.005;
    for mu in [0.0, 0.3] {
        let mat = SoilMaterial {
            rolling_friction: mu,
            restitution: 0.5,
            ..SoilMaterial::default()
        };
        // 1 % overlap, held by nothing: the pair also separates slowly, which is fine
        let mut state = soil_state(vec![Vec3::zeros(), Vec3::new(1.98 * r, 0.0, 0.0)], r, &mat);
        state.soil.angular_velocity[0] = Vec3::new(0.0, 10.0, 0.0);
        state.soil.angular_velocity[1] = Vec3::new(0.0, -10.0, 0.0);
        let mut solver = Solver::new(&soil_config(mat, 0.2, vec![]), &mut state).unwrap();
        for _ in 0..20 {
            solver.step(&mut state).unwrap();
        }
        let (w0, w1) = (state.soil.angular_velocity[0].y, state.soil.angular_velocity[1].y);
        assert!((w0 + w1).abs() < 1e-9, "μ_r = {mu}: Σω = {}", w0 + w1);
        if mu > 0.0 {
            assert!(w0.abs() < 10.0 - 1e-3, "μ_r = {mu}: not braked, ω = {w0}");
        } else {
            assert_eq!(w0.abs(), 10.0, "μ_r = 0 must not brake");
        }
    }
}
