//! The GPU backend against the CPU solver on the same scene (crate `gpu`, lavapipe in CI):
//! the bundled dam break stepped on both for 0.05 s. Skipped with a message where no adapter
//! exists; a failure where `LOAM_REQUIRE_GPU=1`.

use loam::SceneSource;
use loam_base::Real;
use scene::{Overrides, SceneRunner};

/// Both backends take the same steps and stay close: the GPU computes in f32, so each step
/// carries ~1e-7 relative rounding, which the stiff equation of state (γ = 7, c = 20 m/s)
/// turns into pressure noise and the flow amplifies over the 246 steps. Observed on lavapipe:
/// positions 7.5e-5 of the spacing apart, velocities 1.1e-3 of the top speed (a particle at a
/// wall), densities 6.7e-5; the bounds are about ten times those. A missing neighbour or a
/// wrong term shows as differences of order one.
#[test]
fn dam_break_matches_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("dam_break_matches_the_cpu", &e);
        return;
    }
    let source = SceneSource::resolve(Some("dam-break")).unwrap();
    let overrides = Overrides {
        particle_radius: Some(0.025),
        scale: None,
    };
    let (_, built) = source.build(overrides).unwrap();
    let config = built.config.clone();
    let spacing = 2.0 * built.particle_radius;
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = SceneRunner::new(built).unwrap();
    let adapter = gpu.solver.use_gpu(&config).unwrap();
    assert!(gpu.solver.on_gpu());
    let t_end = 0.05;
    cpu.advance_to(t_end).unwrap();
    gpu.advance_to(t_end).unwrap();
    let (a, b) = (&cpu.state, &gpu.state);
    assert_eq!(a.water.len(), b.water.len());
    // The CPU reorders its water along a Morton curve every few steps; compare by particle id.
    let mut order: Vec<usize> = (0..b.water.len()).collect();
    order.sort_by_key(|&i| b.water.id[i]);
    let by_id = |i: usize| order[a.water.id[i] as usize];
    let max_dev = a
        .water
        .position
        .iter()
        .enumerate()
        .map(|(i, x)| (x - b.water.position[by_id(i)]).norm())
        .fold(0.0, Real::max);
    let max_dv = a
        .water
        .velocity
        .iter()
        .enumerate()
        .map(|(i, x)| (x - b.water.velocity[by_id(i)]).norm())
        .fold(0.0, Real::max);
    let max_speed = a.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let (sa, sb) = (cpu.solver.stats(), gpu.solver.stats());
    let (rho_a, rho_b) = (&cpu.solver.fluid_fields().density, &gpu.solver.fluid_fields().density);
    let rho_dev = (0..rho_a.len())
        .map(|i| ((rho_a[i] - rho_b[by_id(i)]) / rho_a[i]).abs())
        .fold(0.0, Real::max);
    eprintln!(
        "GPU ({adapter}) vs CPU after {t_end} s: {} / {} steps, max position difference {:.2e} spacing, \
         velocity {:.2e} of the top speed {max_speed:.3} m/s, density {rho_dev:.1e}",
        sb.steps,
        sa.steps,
        max_dev / spacing,
        max_dv / max_speed
    );
    assert!((a.time - b.time).abs() < 1e-12, "{} vs {}", a.time, b.time);
    let steps = (sa.steps as i64 - sb.steps as i64).abs();
    assert!(steps <= sa.steps as i64 / 100 + 1, "{} vs {} steps", sa.steps, sb.steps);
    assert!(
        max_dev < 1e-3 * spacing,
        "positions differ by {:.2e} spacing",
        max_dev / spacing
    );
    assert!(
        max_dv < 1e-2 * max_speed,
        "velocities differ by {:.2e} of the top speed",
        max_dv / max_speed
    );
    assert!(rho_dev < 1e-3, "densities differ by {rho_dev:.1e}");
}

/// A scene with soil is refused with the terms that are not on the GPU yet (before any
/// adapter is looked for, so this runs everywhere).
#[test]
fn soil_scenes_are_refused_with_the_missing_terms() {
    let source = SceneSource::resolve(Some("dam-seepage-erosion")).unwrap();
    let overrides = Overrides {
        particle_radius: None,
        scale: Some(0.05),
    };
    let (_, built) = source.build(overrides).unwrap();
    let config = built.config.clone();
    let mut runner = SceneRunner::new(built).unwrap();
    let err = runner.solver.use_gpu(&config).unwrap_err().to_string();
    for id in ["dem.contact", "seepage.drag", "seepage.buoyancy"] {
        assert!(err.contains(id), "{err}");
    }
    assert!(err.contains("CPU backend"), "{err}");
    assert!(!runner.solver.on_gpu());
}
