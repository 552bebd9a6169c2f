//! The GPU backend against the CPU solver on the same scene (crate `gpu`, lavapipe in CI):
//! the bundled dam break stepped on both for 0.05 s. Skipped with a message where no adapter
//! exists; a failure where `LOAM_REQUIRE_GPU=1`.

use loam::SceneSource;
use loam_base::Real;
use scene::{Overrides, SceneRunner};

/// A scene at `particle_radius` (m) run to `t_end` (s) on the CPU and on the GPU: both
/// runners, the adapter and the spacing (m); `None`, the test skipped with a message, without
/// an adapter.
fn on_both_backends(
    test: &str,
    source: SceneSource,
    particle_radius: Real,
    t_end: Real,
) -> Option<(SceneRunner, SceneRunner, String, Real)> {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test(test, &e);
        return None;
    }
    let overrides = Overrides {
        particle_radius: Some(particle_radius),
        scale: None,
    };
    let (_, built) = source.build(overrides).unwrap();
    let spacing = 2.0 * built.particle_radius;
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = SceneRunner::new(built).unwrap();
    let adapter = gpu.solver.use_gpu().unwrap();
    assert!(gpu.solver.on_gpu());
    cpu.advance_to(t_end).unwrap();
    gpu.advance_to(t_end).unwrap();
    Some((cpu, gpu, adapter, spacing))
}

/// Both backends take the same steps and stay close: the GPU computes in f32, so each step
/// carries ~1e-7 relative rounding, which the stiff equation of state (γ = 7) turns into
/// pressure noise that the flow amplifies, the more the stiffer. So the scene runs here at
/// c = 20 m/s (Mach 0.05 for the 1 m/s of its first 0.05 s) in place of the 90 m/s its far-wall
/// impact needs. Observed on lavapipe (2026-12-24): 103 / 103 steps, positions 1.2e-5 of the
/// spacing apart, velocities 4.2e-5 of the top speed, densities 5.9e-6; the bounds are about
/// ten times those (at c = 90 m/s, 453 steps: 6.2e-4, 2.4e-2 and 6.8e-4). A
/// missing neighbour or a wrong term shows as differences of order one.
#[test]
fn dam_break_matches_the_cpu() {
    let t_end = 0.05;
    let mut source = SceneSource::resolve(Some("dam-break-wcsph")).unwrap();
    let stiff = "speed_of_sound = 90.0";
    assert!(
        source.text.contains(stiff),
        "the bundled dam-break-wcsph's speed of sound changed"
    );
    source.text = source.text.replace(stiff, "speed_of_sound = 20.0");
    let Some((cpu, gpu, adapter, spacing)) = on_both_backends("dam_break_matches_the_cpu", source, 0.025, t_end) else {
        return;
    };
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
        max_dev < 1.5e-4 * spacing,
        "positions differ by {:.2e} spacing",
        max_dev / spacing
    );
    assert!(
        max_dv < 5e-4 * max_speed,
        "velocities differ by {:.2e} of the top speed",
        max_dv / max_speed
    );
    assert!(rho_dev < 6e-5, "densities differ by {rho_dev:.1e}");
}

/// The default dam break with incompressible water (`sph.dfsph`) on both backends to 0.1 s:
/// the GPU runs both pressure solves with f32 sums and reads their convergence back every
/// `gpu::DFSPH_CHECK_EVERY` iterations, so it may iterate a little further than the CPU; the
/// steps come from the flow on both. Observed on lavapipe (closed tank, 2026-12-24): 50 / 50
/// steps and 100 / 100 density-solve iterations, positions 2.4e-3 of the spacing apart for 99 %
/// of the particles and 2.2e-2 at most (two particles at the foot of the front, skimming the
/// floor: 4.3e-3 with the open tank, whose wall lattice differs), velocities 2.1e-2 of the top
/// speed, mean densities within 1e-5, the top pressure within 1.6 %; the bounds are about five
/// times those. A missing term, a wrong sign or a solve that does not act shows as differences
/// of order one for most particles (the column falls freely without the solves).
#[test]
fn dfsph_dam_break_matches_the_cpu() {
    let t_end = 0.1;
    let Some((cpu, gpu, adapter, spacing)) = on_both_backends(
        "dfsph_dam_break_matches_the_cpu",
        SceneSource::resolve(Some("dam-break")).unwrap(),
        0.025,
        t_end,
    ) else {
        return;
    };
    let (dx, dv) = deviation(&cpu.state.water, &gpu.state.water);
    let max_speed = cpu.state.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let (sa, sb) = (cpu.solver.stats(), gpu.solver.stats());
    let (pa, pb) = (sa.projection.as_ref().unwrap(), sb.projection.as_ref().unwrap());
    let mean_density = |r: &SceneRunner| {
        let d = &r.solver.fluid_fields().density;
        d.iter().sum::<Real>() / d.len() as Real
    };
    let (rho_a, rho_b) = (mean_density(&cpu), mean_density(&gpu));
    let top_pressure = |r: &SceneRunner| r.solver.fluid_fields().pressure.iter().copied().fold(0.0, Real::max);
    let (p_a, p_b) = (top_pressure(&cpu), top_pressure(&gpu));
    eprintln!(
        "GPU ({adapter}) vs CPU after {t_end} s: {} / {} steps, density iterations {} / {}, \
         max position difference {:.2e} spacing, velocity {:.2e} of the top speed {max_speed:.3} m/s, \
         mean density {rho_b:.3} / {rho_a:.3}, top pressure {p_b:.0} / {p_a:.0} Pa",
        sb.steps,
        sa.steps,
        pb.density.iterations,
        pa.density.iterations,
        dx / spacing,
        dv / max_speed
    );
    assert!((cpu.state.time - gpu.state.time).abs() < 1e-12);
    assert!(
        sb.steps.abs_diff(sa.steps) <= sa.steps / 10 + 1,
        "{} vs {} steps",
        sb.steps,
        sa.steps
    );
    assert_eq!(
        pb.density.solves, sb.steps,
        "one constant-density solve per step on the GPU"
    );
    let dx99 = position_deviation_quantile(&cpu.state.water, &gpu.state.water, 0.99);
    assert!(
        dx99 < 1.2e-2 * spacing,
        "positions of 1 % of the particles differ by more than {:.2e} spacing",
        dx99 / spacing
    );
    assert!(
        dx < 1.1e-1 * spacing,
        "positions differ by {:.2e} spacing",
        dx / spacing
    );
    assert!(
        dv < 1e-1 * max_speed,
        "velocities differ by {:.2e} of the top speed",
        dv / max_speed
    );
    assert!(
        (rho_a - rho_b).abs() < 1e-4 * rho_a,
        "mean densities {rho_b} vs {rho_a}"
    );
    assert!((p_a - p_b).abs() < 0.1 * p_a, "top pressures {p_b} vs {p_a} Pa");
}

/// The DFSPH warm start across advance calls and checkpoints on the GPU. Each advance call
/// uploads the state again in the host's order, while the device keeps its water in cell order
/// after a reorder (every 25 steps); the warm start travels through the term's memory in the
/// host's order, which `loam run` also writes into checkpoints. The default dam break at
/// r = 25 mm with a density tolerance of 1e-5 (so the iterations depend on where a solve
/// starts), in frames of 0.01 s: after 0.05 s (25 steps, one reorder) the GPU's step memory
/// has the CPU's layout and, particle by particle (by id), its values to what the solves'
/// tolerance leaves (observed: L2 difference 0.22 of the CPU's; one particle off, 0.99); a
/// second GPU solver given that memory with the state at 0.05 s takes the iterations of the
/// uninterrupted run over the next frame (observed 42 / 42), one without it more (observed 44:
/// its first solve starts cold).
#[test]
fn dfsph_warm_start_survives_uploads_and_checkpoints() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("dfsph_warm_start_survives_uploads_and_checkpoints", &e);
        return;
    }
    let source = SceneSource::resolve(Some("dam-break")).unwrap();
    let overrides = Overrides {
        particle_radius: Some(0.025),
        scale: None,
    };
    let (_, mut built) = source.build(overrides).unwrap();
    for t in built.config.terms.iter_mut() {
        if let solver::TermConfig::Dfsph(p) = t {
            p.density_tolerance = 1e-5;
        }
    }
    let on_gpu = || {
        let mut r = SceneRunner::new(built.clone()).unwrap();
        r.solver.use_gpu().unwrap();
        r
    };
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = on_gpu();
    for frame in 1..=5 {
        cpu.advance_to(0.01 * frame as Real).unwrap();
        gpu.advance_to(0.01 * frame as Real).unwrap();
    }
    let (memory_cpu, memory_gpu) = (cpu.solver.step_memory(), gpu.solver.step_memory());
    assert_eq!(
        memory_gpu.len(),
        memory_cpu.len(),
        "the GPU's step memory has another layout"
    );
    let n = gpu.state.water.len();
    // [tag, horizon, bound, the projection's Δt, n, the n density stiffnesses, …].
    assert_eq!(memory_gpu[4] as usize, n);
    // Each in its state's order (the CPU reorders its water too): compared by particle id.
    let by_id = |memory: &[Real], ids: &[u32]| {
        let mut v: Vec<(u32, Real)> = ids.iter().copied().zip(memory[5..5 + n].iter().copied()).collect();
        v.sort_by_key(|p| p.0);
        v
    };
    let (a, b) = (
        by_id(&memory_cpu, &cpu.state.water.id),
        by_id(&memory_gpu, &gpu.state.water.id),
    );
    let norm = |v: &mut dyn Iterator<Item = Real>| v.map(|x| x * x).sum::<Real>().sqrt();
    let largest = norm(&mut a.iter().map(|x| x.1));
    let difference = norm(&mut a.iter().zip(&b).map(|(x, y)| x.1 - y.1));
    // The same against the GPU's memory one particle off: what a wrong order would give.
    let shifted = norm(&mut a.iter().zip(b.iter().cycle().skip(1)).map(|(x, y)| x.1 - y.1));
    // The resumed runs: the state at 0.05 s with and without the step memory.
    let iterations = |r: &SceneRunner| r.solver.stats().projection.as_ref().map_or(0, |p| p.density.iterations);
    let resume = |memory: Option<&[Real]>| {
        let mut r = on_gpu();
        if let Some(m) = memory {
            r.solver.restore_step_memory(m).unwrap();
        }
        r.restore(gpu.state.clone(), gpu.next_emission.clone(), gpu.next_id);
        r.advance_to(0.06).unwrap();
        iterations(&r)
    };
    let (warm, cold) = (resume(Some(&memory_gpu)), resume(None));
    let before = iterations(&gpu);
    gpu.advance_to(0.06).unwrap();
    let uninterrupted = iterations(&gpu) - before;
    eprintln!(
        "DFSPH step memory after 0.05 s on the GPU against the CPU: the difference {:.2e} of the CPU's (L2; one \
         particle off: {:.2e}); iterations over the next frame: uninterrupted {uninterrupted}, resumed with the \
         memory {warm}, without it {cold}",
        difference / largest,
        shifted / largest
    );
    // Each solve stops at its tolerance, so the stiffnesses agree to a fraction; a wrong order
    // is as far off as a shifted one.
    assert!(
        difference < 0.4 * largest && shifted > 2.0 * difference,
        "step memories differ by {difference:e} of {largest:e} (shifted: {shifted:e})"
    );
    assert!(
        warm <= uninterrupted + 1,
        "resumed with the memory: {warm} against {uninterrupted} iterations"
    );
    assert!(
        cold > warm,
        "the warm start saves nothing here ({cold} / {warm}): the test cannot tell"
    );
}

/// How close the GPU's run of a scene is to the CPU's, beside how close the CPU's run from the
/// state rounded to f32 (the GPU's positions) is to it: a DFSPH solve stops at its tolerance,
/// so a rounding difference changes where it stops, and a scene is that sensitive on the CPU
/// alone. Positions after `t_short` (s) and the centres of mass after `t_end` (s), in spacings:
/// `[gpu water, gpu soil, rounded water, rounded soil]` each, and both runs' statistics.
struct AgainstRounding {
    short: [Real; 4],
    centres: [Real; 4],
    cpu: solver::RunStats,
    gpu: solver::RunStats,
    sizes: (usize, usize),
}

fn against_rounding(built: scene::BuiltScene, t_short: Real, t_end: Real) -> AgainstRounding {
    let spacing = 2.0 * built.particle_radius;
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = SceneRunner::new(built.clone()).unwrap();
    gpu.solver.use_gpu().unwrap();
    let mut rounded = SceneRunner::new(built).unwrap();
    for x in rounded
        .state
        .water
        .position
        .iter_mut()
        .chain(rounded.state.soil.position.iter_mut())
    {
        *x = x.map(|c| c as f32 as Real);
    }
    for runner in [&mut cpu, &mut gpu, &mut rounded] {
        runner.advance_to(t_short).unwrap();
    }
    let apart = |r: &SceneRunner| {
        let (w, _) = deviation(&cpu.state.water, &r.state.water);
        let (s, _) = deviation(&cpu.state.soil, &r.state.soil);
        [w / spacing, s / spacing]
    };
    let (g, r) = (apart(&gpu), apart(&rounded));
    let short = [g[0], g[1], r[0], r[1]];
    for runner in [&mut cpu, &mut gpu, &mut rounded] {
        runner.advance_to(t_end).unwrap();
    }
    let centre = |p: &loam_base::ParticleSet| {
        p.position
            .iter()
            .zip(&p.mass)
            .map(|(x, m)| x * *m)
            .sum::<loam_base::Vec3>()
            / p.mass.iter().sum::<Real>()
    };
    let centres_apart = |r: &SceneRunner| {
        [
            (centre(&cpu.state.water) - centre(&r.state.water)).norm() / spacing,
            (centre(&cpu.state.soil) - centre(&r.state.soil)).norm() / spacing,
        ]
    };
    let (g, r) = (centres_apart(&gpu), centres_apart(&rounded));
    AgainstRounding {
        short,
        centres: [g[0], g[1], r[0], r[1]],
        cpu: cpu.solver.stats().clone(),
        gpu: gpu.solver.stats().clone(),
        sizes: (cpu.state.water.len(), cpu.state.soil.len()),
    }
}

impl AgainstRounding {
    /// Prints the figures and checks them: the GPU within three times the rounded CPU's
    /// distance (plus `floor` spacings) at both times, the same steps, sub-steps (2 %) and
    /// density-solve iterations (10 %).
    fn check(&self, what: &str, floor: Real) {
        let [gw, gs, rw, rs] = self.short;
        let [cw, cs, qw, qs] = self.centres;
        let (sa, sb) = (&self.cpu, &self.gpu);
        let iterations = |s: &solver::RunStats| s.projection.as_ref().map_or(0, |p| p.density.iterations);
        eprintln!(
            "GPU vs CPU, {what}, {} water + {} grains: positions {gw:.2e} / {gs:.2e} spacing (water / soil), the CPU \
             from f32-rounded positions {rw:.2e} / {rs:.2e}; at the end {} / {} steps, {} / {} sub-steps, density \
             iterations {} / {}, centres of mass {cw:.2e} / {cs:.2e} spacing apart, the rounded CPU's {qw:.2e} / {qs:.2e}",
            self.sizes.0,
            self.sizes.1,
            sb.steps,
            sa.steps,
            sb.soil_substeps,
            sa.soil_substeps,
            iterations(sb),
            iterations(sa),
        );
        assert!(self.sizes.0 > 300 && self.sizes.1 > 200, "{:?}", self.sizes);
        assert!(
            gw <= 3.0 * rw + floor && gs <= 3.0 * rs + floor,
            "positions {gw:.2e} / {gs:.2e} spacing apart against the rounded CPU's {rw:.2e} / {rs:.2e}"
        );
        assert!(
            cw <= 3.0 * qw + floor && cs <= 3.0 * qs + floor,
            "centres of mass {cw:.2e} / {cs:.2e} spacing apart, the rounded CPU's {qw:.2e} / {qs:.2e}"
        );
        assert!(
            sb.steps.abs_diff(sa.steps) <= sa.steps / 50 + 1,
            "{} vs {} steps",
            sb.steps,
            sa.steps
        );
        assert!(
            sb.soil_substeps.abs_diff(sa.soil_substeps) <= sa.soil_substeps / 50 + 1,
            "{} vs {} sub-steps",
            sb.soil_substeps,
            sa.soil_substeps
        );
        assert!(
            iterations(sb).abs_diff(iterations(sa)) <= iterations(sa) / 10 + 2,
            "{} vs {} density iterations",
            iterations(sb),
            iterations(sa)
        );
    }
}

/// [`MIXTURE`] (water over and in a bed of grains in a tank, every coupling term) with
/// `sph.dfsph` in place of `sph.wcsph`: the grains feel the buoyancy of the solve's pressure
/// from the first step. Observed on lavapipe: after 0.01 s positions 3.2e-4 / 4.1e-4 spacing
/// (water / soil), the rounded CPU 2.0e-4 / 4.2e-4; after 0.05 s 50 / 50 steps, 700 / 700
/// sub-steps, 112 / 109 density iterations, centres of mass 4.5e-4 / 4.7e-4 spacing apart, the
/// rounded CPU's 3.4e-4 / 8.2e-4. Checked by breaking the GPU: with buoyancy reading the
/// equation of state's pressure in place of the solve's, the grains are 7.5e-2 spacing off
/// after 0.01 s.
#[test]
fn dfsph_coupled_scene_matches_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("dfsph_coupled_scene_matches_the_cpu", &e);
        return;
    }
    let text = MIXTURE.replace("kind = \"sph.wcsph\"\nviscosity = 0.02", "kind = \"sph.dfsph\"");
    assert_ne!(text, MIXTURE);
    let source = SceneSource {
        path: std::path::PathBuf::from("gpu-parity-mixture-dfsph.toml"),
        text,
    };
    let (_, built) = source.build(Overrides::default()).unwrap();
    against_rounding(built, 0.01, 0.05).check("the mixture with sph.dfsph", 1e-4);
}

/// Example 4 (`dam-seepage-erosion`: `sph.dfsph` water against a permeable dam of sand with
/// the capillary bridge, seepage drag, buoyancy, adhesion and soil sub-steps) at half its size.
/// Observed on lavapipe: after 0.02 s positions 1.5e-3 / 5.2e-4 spacing (water / soil), the
/// rounded CPU 1.9e-3 / 4.4e-4; after 0.1 s 106 / 106 steps, 792 / 792 sub-steps, 212 / 212
/// density iterations, centres of mass 4.9e-4 / 8.1e-4 spacing apart, the rounded CPU's
/// 1.2e-3 / 5.6e-4.
#[test]
fn dfsph_example_4_matches_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("dfsph_example_4_matches_the_cpu", &e);
        return;
    }
    let source = SceneSource::resolve(Some("dam-seepage-erosion")).unwrap();
    let overrides = Overrides {
        particle_radius: None,
        scale: Some(0.5),
    };
    let (_, built) = source.build(overrides).unwrap();
    let report = against_rounding(built, 0.02, 0.1);
    assert!(
        report.cpu.soil_substeps > report.cpu.steps,
        "no sub-steps: {:?}",
        report.cpu
    );
    report.check("Example 4 at half size", 1e-4);
}

/// The `q`-quantile (0–1) of the position differences between the same particles (by id)
/// of `a` and `b`, m.
fn position_deviation_quantile(a: &loam_base::ParticleSet, b: &loam_base::ParticleSet, q: Real) -> Real {
    let at: std::collections::HashMap<u32, usize> = b.id.iter().enumerate().map(|(i, id)| (*id, i)).collect();
    let mut d: Vec<Real> = (0..a.len())
        .map(|i| (a.position[i] - b.position[at[&a.id[i]]]).norm())
        .collect();
    d.sort_by(Real::total_cmp);
    d[((q * (d.len() - 1) as Real).round() as usize).min(d.len() - 1)]
}

/// Largest distance between the positions of two runs, by particle id (the CPU reorders its
/// water), and the largest velocity difference.
fn deviation(a: &loam_base::ParticleSet, b: &loam_base::ParticleSet) -> (Real, Real) {
    assert_eq!(a.len(), b.len());
    let mut order: Vec<usize> = (0..b.len()).collect();
    order.sort_by_key(|&i| b.id[i]);
    let mut sorted_ids: Vec<u32> = b.id.clone();
    sorted_ids.sort_unstable();
    let by_id = |i: usize| order[sorted_ids.binary_search(&a.id[i]).unwrap()];
    let dx = (0..a.len())
        .map(|i| (a.position[i] - b.position[by_id(i)]).norm())
        .fold(0.0, Real::max);
    let dv = (0..a.len())
        .map(|i| (a.velocity[i] - b.velocity[by_id(i)]).norm())
        .fold(0.0, Real::max);
    (dx, dv)
}

/// Every term at once: water in a tank over and in half of a bed of grains (WCSPH, Akinci
/// walls, DEM contact with rotation and rolling friction, the capillary bridge with Γ(S),
/// seepage drag, buoyancy and adhesion with the saturation memory), in Example 4's materials.
const MIXTURE: &str = r#"
name = "gpu-parity-mixture"
[simulation]
particle_radius = 0.002
end_time = 0.1
fps = 100
domain = { min = [-0.01, -0.01, -0.01], max = [0.07, 0.04, 0.07] }
[solver]
max_dt = 0.001
[water]
rest_density = 1000.0
speed_of_sound = 15.0
[soil]
density = 2700.0
youngs_modulus = 1e5
restitution = 0.3
friction_angle = 0.5
rolling_friction = 0.1
[coupling]
remember_wetness = true
[[terms]]
kind = "sph.wcsph"
viscosity = 0.02
[[terms]]
kind = "sph.akinci_boundary"
friction = 0.1
[[terms]]
kind = "dem.contact"
[[terms]]
kind = "capillary.bridge"
gamma_0 = 0.6
gamma_mc = 1.0
gamma_sat = 0.1
[[terms]]
kind = "seepage.drag"
drag_coefficient = 0.05
[[terms]]
kind = "seepage.buoyancy"
[[terms]]
kind = "adhesion.akinci"
beta_0 = 1.0
beta_mc = 1.2
beta_sat = 0.3
[[bodies]]
name = "water"
material = "water"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.03, 0.03, 0.035] }
[[bodies]]
name = "bed"
material = "soil"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.06, 0.03, 0.014] }
[[bodies]]
name = "tank"
material = "boundary"
shape.box = { min = [0.0, 0.0, 0.0], max = [0.06, 0.03, 0.06], open_top = true }
"#;

/// [`MIXTURE`] on both backends from the same state. The GPU rounds positions to f32 (~7e-9 m
/// here) at every step, and the flow and the soft contacts amplify such differences: the CPU
/// itself, started from the f32-rounded positions, drifts from its f64 run (printed). So the
/// test checks (a) after 0.002 s (about 40 steps), when the runs differ only by rounding
/// (observed 1.0e-5 and 8e-6 spacing for water and soil on lavapipe), that positions agree
/// within 1e-4 spacing: a missing or wrong term shows there already — checked by switching
/// each coupling term off on the GPU alone: without buoyancy the runs differ by 1.7e-3
/// spacing, without the drag by 4.4e-4, without adhesion by 2.3e-3, with Γ(S) read at S = 0 by
/// 2.1e-2; and (b) after 0.02 s, the same number of steps, positions within 1e-2 spacing
/// (observed 6.7e-4), velocities within 5e-2 of the top speed (observed 1.3e-2) and the total
/// saturation within 1 % (observed 5e-6 relative).
#[test]
fn coupled_scene_matches_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("coupled_scene_matches_the_cpu", &e);
        return;
    }
    let source = SceneSource {
        path: std::path::PathBuf::from("gpu-parity-mixture.toml"),
        text: MIXTURE.to_owned(),
    };
    let (_, built) = source.build(Overrides::default()).unwrap();
    let spacing = 2.0 * built.particle_radius;
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = SceneRunner::new(built).unwrap();
    let adapter = gpu.solver.use_gpu().unwrap();
    // The CPU from the state rounded to f32, for the printed reference drift.
    let mut rounded = SceneRunner::new(source.build(Overrides::default()).unwrap().1).unwrap();
    for x in rounded
        .state
        .water
        .position
        .iter_mut()
        .chain(rounded.state.soil.position.iter_mut())
    {
        *x = x.map(|c| c as f32 as Real);
    }
    let (t_short, t_end) = (0.002, 0.02);
    for runner in [&mut cpu, &mut gpu, &mut rounded] {
        runner.advance_to(t_short).unwrap();
    }
    let (w_short, _) = deviation(&cpu.state.water, &gpu.state.water);
    let (s_short, _) = deviation(&cpu.state.soil, &gpu.state.soil);
    for runner in [&mut cpu, &mut gpu, &mut rounded] {
        runner.advance_to(t_end).unwrap();
    }
    let (a, b) = (&cpu.state, &gpu.state);
    let (dx_w, dv_w) = deviation(&a.water, &b.water);
    let (dx_s, dv_s) = deviation(&a.soil, &b.soil);
    let (rx_w, _) = deviation(&a.water, &rounded.state.water);
    let (rx_s, _) = deviation(&a.soil, &rounded.state.soil);
    let top_w = a.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let top_s = a.soil.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let sat = |s: &SceneRunner| s.solver.saturation_memory().iter().sum::<Real>();
    let (sat_a, sat_b) = (sat(&cpu), sat(&gpu));
    let (sa, sb) = (cpu.solver.stats(), gpu.solver.stats());
    eprintln!(
        "GPU ({adapter}) vs CPU, {} water + {} grains, every term: after {t_short} s positions {:.2e} / {:.2e} \
         spacing (water / soil); after {t_end} s ({} / {} steps) positions {:.2e} / {:.2e} spacing, velocities \
         {:.2e} of {top_w:.3} m/s / {:.2e} of {top_s:.3} m/s, total saturation {sat_b:.4} / {sat_a:.4}; \
         the CPU from f32-rounded positions: {:.2e} / {:.2e} spacing",
        a.water.len(),
        a.soil.len(),
        w_short / spacing,
        s_short / spacing,
        sb.steps,
        sa.steps,
        dx_w / spacing,
        dx_s / spacing,
        dv_w / top_w,
        dv_s / top_s,
        rx_w / spacing,
        rx_s / spacing,
    );
    assert!(a.soil.len() > 100 && a.water.len() > 100);
    assert!(sat_a > 0.0, "the water must reach the grains");
    assert_positions_within(1e-4, w_short, s_short, spacing, &format!("after {t_short} s"));
    assert!((a.time - b.time).abs() < 1e-12);
    assert!((sa.steps as i64 - sb.steps as i64).abs() <= sa.steps as i64 / 100 + 1);
    assert_positions_within(1e-2, dx_w, dx_s, spacing, "at the end");
    assert!(
        dv_w < 5e-2 * top_w && dv_s < 5e-2 * top_s,
        "velocities differ by {:.2e} / {:.2e} of the top speeds",
        dv_w / top_w,
        dv_s / top_s
    );
    assert!(
        (sat_a - sat_b).abs() <= 1e-2 * sat_a,
        "total saturation {sat_b} vs {sat_a}"
    );
}

/// A scene with the intrinsic pore model is refused before any adapter is looked for (its
/// smoothed porosity in the equation of state is not on the GPU), so this runs everywhere.
#[test]
fn intrinsic_pore_model_is_refused() {
    let source = SceneSource::resolve(Some("dam-seepage-erosion")).unwrap();
    let overrides = Overrides {
        particle_radius: None,
        scale: Some(0.05),
    };
    let (_, mut built) = source.build(overrides).unwrap();
    // The intrinsic model is a WCSPH one (`sph.dfsph` refuses it itself).
    for t in built.config.terms.iter_mut() {
        if matches!(t, solver::TermConfig::Dfsph(_)) {
            *t = solver::TermConfig::Wcsph(Default::default());
        }
    }
    built.config.coupling.pore_pressure = seepage::PorePressure::Intrinsic;
    let mut runner = SceneRunner::new(built).unwrap();
    let err = runner.solver.use_gpu().unwrap_err().to_string();
    assert!(err.contains("intrinsic") && err.contains("CPU backend"), "{err}");
    assert!(!runner.solver.on_gpu());
}

/// Example 1's clay funnel at a tenth of its size (grains only: DEM contact with rotation, the
/// capillary bridge between grains and with the walls, walls sampled every half spacing) on
/// both backends: positions within 1e-4 spacing after 0.002 s, where the runs differ by
/// rounding only (observed 7.9e-6 on lavapipe), and within 1e-2 spacing after 0.02 s with the
/// same number of steps (observed 5.7e-4; velocities 9.4e-3 of the top speed, bound 5e-2). The
/// grains fall freely through the open outlet: the bulk moves about a spacing by then.
#[test]
fn clay_funnel_matches_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("clay_funnel_matches_the_cpu", &e);
        return;
    }
    let source = SceneSource::resolve(Some("soil-pouring-clay")).unwrap();
    let overrides = Overrides {
        particle_radius: None,
        scale: Some(0.1),
    };
    let (_, built) = source.build(overrides).unwrap();
    let spacing = 2.0 * built.particle_radius;
    let mut cpu = SceneRunner::new(built.clone()).unwrap();
    let mut gpu = SceneRunner::new(built).unwrap();
    gpu.solver.use_gpu().unwrap();
    let (t_short, t_end) = (0.002, 0.02);
    cpu.advance_to(t_short).unwrap();
    gpu.advance_to(t_short).unwrap();
    let (short, _) = deviation(&cpu.state.soil, &gpu.state.soil);
    cpu.advance_to(t_end).unwrap();
    gpu.advance_to(t_end).unwrap();
    let (dx, dv) = deviation(&cpu.state.soil, &gpu.state.soil);
    let top = cpu.state.soil.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let (sa, sb) = (cpu.solver.stats(), gpu.solver.stats());
    eprintln!(
        "clay funnel, {} grains: after {t_short} s positions {:.2e} spacing; after {t_end} s ({} / {} steps) \
         positions {:.2e} spacing, velocities {:.2e} of {top:.3} m/s",
        cpu.state.soil.len(),
        short / spacing,
        sb.steps,
        sa.steps,
        dx / spacing,
        dv / top
    );
    assert!(cpu.state.soil.len() > 300 && cpu.state.water.is_empty());
    assert!(
        short < 1e-4 * spacing,
        "after {t_short} s: {:.2e} spacing",
        short / spacing
    );
    assert!((sa.steps as i64 - sb.steps as i64).abs() <= sa.steps as i64 / 100 + 1);
    assert!(dx < 1e-2 * spacing, "after {t_end} s: {:.2e} spacing", dx / spacing);
    assert!(
        dv < 5e-2 * top,
        "velocities differ by {:.2e} of the top speed",
        dv / top
    );
}

/// The GPU backend against the analytic solutions, not against the CPU: Chung & Ooi's (2011)
/// Hertz impact of two glass spheres (test 1: F_max = 10.70 kN, t_c = 40.34 µs, Johnson's
/// formulas) at t_c/Δt = 40 within 1 % (the CPU validation case's gate) and elastic to 1e-3,
/// and the linear law's measured restitution within 5 % of the set e = 0.2, 0.5, 0.8 at
/// t_c/Δt = 80 (the CPU case's gate; the explicit dashpot is first order in Δt).
#[test]
fn gpu_impacts_match_the_analytic_solutions() {
    use dem_core::contact;
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("gpu_impacts_match_the_analytic_solutions", &e);
        return;
    }
    let on_gpu = |s: &mut solver::Solver, _: &solver::SolverConfig| s.use_gpu().map(|_| ());
    let mat = validation::setups::chung_ooi_glass();
    let (r, v) = (0.01, 10.0);
    let s = mat.validate().unwrap();
    let m = s.grain_mass(r);
    let (r_eff, m_eff) = (contact::effective_radius(r, r), contact::effective_mass(m, m));
    let (_, f_exact, t_exact) = contact::hertz_impact(2.0 * v, m_eff, r_eff, s.pair_modulus);
    let imp = validation::setups::two_grain_impact_on(&mat, r, v, 1.0, Some(t_exact / 40.0), on_gpu).unwrap();
    let f_max = contact::hertz_normal_force(imp.max_overlap, r_eff, s.pair_modulus);
    let (ef, et) = ((f_max / f_exact - 1.0).abs(), (imp.contact_time / t_exact - 1.0).abs());
    eprintln!(
        "GPU Hertz impact: F_max {f_max:.1} N ({ef:.1e}), t_c {:.3e} s ({et:.1e}), restitution {:.5}",
        imp.contact_time, imp.restitution
    );
    assert!(ef < 0.01 && et < 0.01, "F_max error {ef:.2e}, t_c error {et:.2e}");
    assert!(
        (imp.restitution - 1.0).abs() < 1e-3,
        "elastic restitution {}",
        imp.restitution
    );
    let r = 0.005;
    for e in [0.2, 0.5, 0.8] {
        let mat = dem_core::SoilMaterial {
            youngs_modulus: 1e7,
            restitution: e,
            ..Default::default()
        };
        let m_eff = 0.5 * mat.validate().unwrap().grain_mass(r);
        let t_c = std::f64::consts::PI * (m_eff / contact::linear_stiffness(1e7, r, r)).sqrt();
        let imp = validation::setups::two_grain_impact_on(&mat, r, 0.5, 1.0, Some(t_c / 80.0), on_gpu).unwrap();
        eprintln!("GPU linear impact: e = {e}: measured {:.4}", imp.restitution);
        assert!(
            (imp.restitution / e - 1.0).abs() < 0.05,
            "e = {e}: measured {}",
            imp.restitution
        );
    }
}

/// Grains that no term acts on still fall under gravity on the GPU backend (the soil is
/// stepped whenever the scene has a soil material), as on the CPU: ½ g t² after 0.01 s.
#[test]
fn grains_without_soil_terms_fall_on_the_gpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("grains_without_soil_terms_fall_on_the_gpu", &e);
        return;
    }
    let terms_start = MIXTURE.find("[[terms]]").unwrap();
    let bodies_start = MIXTURE.find("[[bodies]]").unwrap();
    let text = format!(
        "{}[[terms]]\nkind = \"sph.wcsph\"\nviscosity = 0.02\n{}",
        &MIXTURE[..terms_start],
        &MIXTURE[bodies_start..]
    );
    let source = SceneSource {
        path: std::path::PathBuf::from("gpu-free-fall.toml"),
        text,
    };
    let (_, built) = source.build(Overrides::default()).unwrap();
    let mut runner = SceneRunner::new(built).unwrap();
    let z0: Vec<Real> = runner.state.soil.position.iter().map(|x| x.z).collect();
    runner.solver.use_gpu().unwrap();
    let t = 0.01;
    runner.advance_to(t).unwrap();
    let expected = 0.5 * 9.81 * t * t;
    let worst = runner
        .state
        .soil
        .position
        .iter()
        .zip(&z0)
        .map(|(x, z)| ((z - x.z) / expected - 1.0).abs())
        .fold(0.0, Real::max);
    assert!(!z0.is_empty());
    assert!(worst < 1e-2, "grains fell {worst:.2e} off ½ g t²");
}

/// Soil sub-steps on the GPU against the CPU's: WCSPH water streaming along x through grains
/// drifting along −y (`integration_tests::substep_mixture`: contact, the bridge with Γ(S),
/// drag, buoyancy and adhesion, no gravity; grains 25× stiffer, so each water step has up to
/// 8 sub-steps), on both backends from the same state. The same steps and sub-steps; after
/// 1 ms (19 water steps) positions within 1e-4 spacing, as close as f32 allows (observed on
/// lavapipe: 1.2e-5 / 3.6e-5 for water / soil); after 4 ms (76 steps, 605 sub-steps) the stiff
/// contacts have amplified the rounding (observed 2.3e-5 / 6.3e-4 spacing, soil velocities 3.4e-2
/// of the top speed — the plain step without sub-steps, 536 steps, differs as much: 8.4e-4
/// spacing and 5.8e-2); the momentum exchanged, not created, to f32's rounding (observed 2.7e-8
/// of the total). Checked by breaking the GPU's sub-steps: without the held forces the soil's
/// 1 ms positions differ by 7.6e-3 spacing, without the water's velocity change between
/// sub-steps the water's by 2.9e-3.
#[test]
fn soil_substeps_match_the_cpu() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("soil_substeps_match_the_cpu", &e);
        return;
    }
    let (mut cfg, state) = integration_tests::substep_mixture(false, 32);
    if let Some(soil) = cfg.soil.as_mut() {
        soil.youngs_modulus *= 25.0;
    }
    let spacing = 2.0 * state.water.radius[0];
    let (t_short, t_end) = (1e-3, 4e-3);
    let start = |on_gpu: bool| {
        let mut s = state.clone();
        let mut solver = solver::Solver::new(&cfg, &mut s).unwrap();
        if on_gpu {
            solver.use_gpu().unwrap();
        }
        (solver, s)
    };
    let ((mut cpu, mut a), (mut gpu, mut b)) = (start(false), start(true));
    cpu.advance_to(&mut a, t_short).unwrap();
    gpu.advance_to(&mut b, t_short).unwrap();
    let (w_short, _) = deviation(&a.water, &b.water);
    let (s_short, _) = deviation(&a.soil, &b.soil);
    cpu.advance_to(&mut a, t_end).unwrap();
    gpu.advance_to(&mut b, t_end).unwrap();
    let (sa, sb) = (cpu.stats(), gpu.stats());
    let (dx_w, dv_w) = deviation(&a.water, &b.water);
    let (dx_s, dv_s) = deviation(&a.soil, &b.soil);
    let top_w = a.water.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    let top_s = a.soil.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
    use integration_tests::{soil_momentum, water_momentum};
    let total = |s: &loam_base::State| water_momentum(s) + soil_momentum(s);
    let drift = (total(&b) - total(&state)).norm();
    let scale = water_momentum(&b).norm() + soil_momentum(&b).norm();
    let soil_change = (soil_momentum(&b) - soil_momentum(&state)).norm();
    eprintln!(
        "GPU vs CPU, {} water + {} grains with soil sub-steps: {} / {} steps, {} / {} sub-steps (at most {}); \
         after {t_short} s positions {:.2e} / {:.2e} spacing (water / soil); after {t_end} s positions {:.2e} / \
         {:.2e} spacing, velocities {:.2e} of {top_w:.3} m/s / {:.2e} of {top_s:.3} m/s; momentum drift \
         {drift:.2e} of {scale:.3e} (the soil's change {soil_change:.3e})",
        a.water.len(),
        a.soil.len(),
        sb.steps,
        sa.steps,
        sb.soil_substeps,
        sa.soil_substeps,
        sb.soil_substeps_max,
        w_short / spacing,
        s_short / spacing,
        dx_w / spacing,
        dx_s / spacing,
        dv_w / top_w,
        dv_s / top_s,
    );
    assert!(sa.soil_substeps_max > 4 && sa.soil_substeps > 4 * sa.steps, "{sa:?}");
    assert_eq!((sb.steps, sb.soil_substeps), (sa.steps, sa.soil_substeps));
    assert!(sb.stage_seconds.contains_key("soil_substeps"));
    assert_positions_within(1e-4, w_short, s_short, spacing, &format!("after {t_short} s"));
    assert_positions_within(1e-2, dx_w, dx_s, spacing, "at the end");
    assert!(
        dv_w < 2e-2 * top_w && dv_s < 0.3 * top_s,
        "velocities differ by {:.2e} / {:.2e} of the top speeds",
        dv_w / top_w,
        dv_s / top_s
    );
    assert!(
        soil_change > 1e-2 * scale,
        "the drag did not act: {soil_change:e} of {scale:e}"
    );
    assert!(drift < 1e-6 * scale, "momentum drift {drift:e} of {scale:e}");
}

/// The largest water and soil position differences (m) within `gate` particle spacings.
fn assert_positions_within(gate: f64, water: f64, soil: f64, spacing: f64, when: &str) {
    assert!(
        water < gate * spacing && soil < gate * spacing,
        "{when} positions differ by {:.2e} (water) / {:.2e} (soil) spacing",
        water / spacing,
        soil / spacing
    );
}

/// The soil's contact springs live on the device: a checkpoint reads them back, and a resumed
/// GPU run puts them back before its first upload. The sand pouring (coarse) resumed at 0.1 s
/// reaches the uninterrupted run's state at 0.2 s to the bit; resumed without its springs it
/// does not (the springs matter).
#[test]
fn gpu_soil_resumes_bit_for_bit_with_its_springs() {
    if let Err(e) = gpu::Gpu::open() {
        gpu::skip_test("gpu_soil_resumes_bit_for_bit_with_its_springs", &e);
        return;
    }
    let source = SceneSource::resolve(Some("soil-pouring-sand")).unwrap();
    let overrides = Overrides {
        particle_radius: Some(0.002),
        scale: None,
    };
    let (_, built) = source.build(overrides).unwrap();
    let on_gpu = || {
        let mut r = SceneRunner::new(built.clone()).unwrap();
        r.solver.use_gpu().unwrap();
        r
    };
    let mut full = on_gpu();
    full.advance_to(0.1).unwrap();
    let (state, history) = (full.state.clone(), full.solver.term_history().unwrap());
    assert_eq!(history.first(), Some(&solver::GPU_HISTORY_TAG), "the device's layout");
    assert!(history.len() > 3, "springs were read back");
    full.advance_to(0.2).unwrap();
    let resumed = |springs: bool| {
        let mut r = on_gpu();
        if springs {
            r.solver.restore_term_history(&history).unwrap();
        }
        let (emission, id) = (r.next_emission.clone(), r.next_id);
        r.restore(state.clone(), emission, id);
        r.advance_to(0.2).unwrap();
        r.state
    };
    let same = |a: &loam_base::State| {
        a.soil.position == full.state.soil.position
            && a.soil.velocity == full.state.soil.velocity
            && a.soil.angular_velocity == full.state.soil.angular_velocity
    };
    assert!(
        same(&resumed(true)),
        "resumed with its springs, the run is the same to the bit"
    );
    assert!(!same(&resumed(false)), "without them it differs");
    // A history that is not one is refused, and a CPU history on the GPU is left out.
    let mut r = on_gpu();
    assert!(r.solver.restore_term_history(&history[..history.len() - 1]).is_err());
    assert!(r.solver.restore_term_history(&[1.0, 0.5]).is_ok());
}
