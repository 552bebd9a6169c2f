//! `loam-bench-gpu [--dfsph] [--sizes N,N,…] [--reps K]`: times the coupled step on the GPU — every
//! term of the paper at once (WCSPH, Akinci walls, DEM contact with rotation, the capillary
//! bridge with Γ(S), the coupling fields, seepage drag and buoyancy, adhesion, integration) —
//! on a saturated soil bed half covered by water in an open tank of about N particles (half
//! water, half grains, Example 4's materials), and prints ms per step for each stage (median
//! of K steps) and the particle-steps per second.
//!
//! With `--dfsph` it times instead the pressure solves of `sph.dfsph` (factors, the
//! divergence-free and the constant-density solve with their warm starts) on a water block of
//! about N/2 particles falling at 0.3 m/s onto the tank's floor, for each convergence-check
//! interval 1, 2, 4 and 8: ms per step (median of K), iterations, ms per iteration, and the
//! errors both solves reached (against their tolerances: the run is sane).
//!
//! Stage times are wall-clock with the queue drained after each stage, so they include the
//! submission and synchronisation cost. Where the adapter has timestamp queries, one more
//! step is timed on the device's clock per kernel and summed per stage (no draining). On
//! lavapipe (Mesa's CPU Vulkan) the figures check that the benchmark runs; they are not GPU
//! performance.

use gpu::{Gpu, GpuStep, StepPlan, StepTerms};
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real, State, Term, Vec3};
use sph_core::WaterParams;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("loam-bench-gpu: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What to time: the sizes, the repetitions, and whether the DFSPH solves instead of the step.
struct Args {
    sizes: Vec<usize>,
    reps: usize,
    dfsph: bool,
}

fn parse_args() -> Result<Args, String> {
    let (mut sizes, mut reps, mut dfsph) = (vec![100_000, 500_000, 1_800_000], 5, false);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--dfsph" {
            dfsph = true;
            continue;
        }
        let value = args.next().ok_or_else(|| format!("{a} needs a value"))?;
        match a.as_str() {
            "--sizes" => {
                sizes = value
                    .split(',')
                    .map(|s| s.trim().parse::<usize>().map_err(|e| format!("--sizes {s}: {e}")))
                    .collect::<Result<_, _>>()?;
            }
            "--reps" => reps = value.parse().map_err(|e| format!("--reps {value}: {e}"))?,
            other => {
                return Err(format!(
                    "unknown argument {other} (usage: [--dfsph] --sizes N,N,… --reps K)"
                ));
            }
        }
    }
    if sizes.contains(&0) || reps == 0 {
        return Err("sizes and repetitions must be positive".into());
    }
    Ok(Args { sizes, reps, dfsph })
}

/// Grain radius = water particle radius, m.
const RADIUS: Real = 0.002;

/// An open tank `a × a` cells wide: grains in the lower half (`a/2` layers, jittered), water
/// over the left half of the tank from the floor up (`a` layers, overlapping the grains as in
/// the superficial pore model), walls on the floor and four sides.
fn tank(n: usize, water: &sph_core::Water, soil_density: Real) -> State {
    let a = ((n as Real).cbrt().round() as i64).max(2);
    let s = 2.0 * RADIUS;
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut jitter = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as Real / (1u64 << 53) as Real - 0.5
    };
    let cell = |i: i64, j: i64, k: i64| Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * s;
    let (mut grains, mut drops) = (Vec::new(), Vec::new());
    for k in 0..a {
        for j in 0..a {
            for i in 0..a {
                if k < a / 2 {
                    let d = Vec3::new(jitter(), jitter(), jitter()) * (0.05 * RADIUS);
                    grains.push(cell(i, j, k) + d);
                }
                if i < a / 2 {
                    drops.push(cell(i, j, k));
                }
            }
        }
    }
    let mut walls = Vec::new();
    for p in -1..=a {
        for q in -1..=a {
            walls.push(Vec3::new(p as Real, q as Real, -0.5) * s);
        }
        for q in 0..=a {
            walls.push(Vec3::new(-0.5, p as Real, q as Real) * s);
            walls.push(Vec3::new(a as Real - 0.5, p as Real, q as Real) * s);
            walls.push(Vec3::new(p as Real, -0.5, q as Real) * s);
            walls.push(Vec3::new(p as Real, a as Real - 0.5, q as Real) * s);
        }
    }
    let mut boundary = BoundarySet::new(walls);
    let mut grid = NeighborGrid::new(water.kernel.support_radius());
    grid.rebuild(&boundary.position);
    boundary.volume = sph_core::akinci::boundary_volumes(&water.kernel, &boundary.position, &grid);
    State {
        water: ParticleSet::at_rest(drops, water.particle_mass(), RADIUS),
        soil: ParticleSet::at_rest(grains, soil_density * loam_base::sphere_volume(RADIUS), RADIUS),
        boundary,
        ..State::default()
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Every GPU term, validated as the solver would, with Example 4's materials.
fn terms(water: &sph_core::Water) -> Result<Vec<Box<dyn Term>>, loam_base::ParamError> {
    let material = dem_core::SoilMaterial {
        restitution: 0.3,
        rolling_friction: 0.1,
        ..Default::default()
    };
    let soil = material.validate()?;
    let mut bridge = capillary::BridgeParams::dry(0.6);
    bridge.gamma_mc = Some(1.0);
    bridge.gamma_sat = Some(0.1);
    let drag = seepage::DragParams {
        drag_coefficient: 0.05,
        by_body: Default::default(),
    };
    let adhesion = adhesion::AdhesionParams {
        beta_0: 1.0,
        beta_mc: 1.2,
        beta_sat: 0.3,
        optimum_saturation: 0.1,
    };
    Ok(vec![
        Box::new(sph_core::WcsphParams::default().validate(water)?),
        Box::new(sph_core::AkinciBoundaryParams { friction: 0.0 }.validate(water)?),
        Box::new(dem_core::ContactParams::default().validate(&soil)?),
        Box::new(bridge.validate()?.with_saturation(true)),
        Box::new(drag.validate(water)?),
        Box::new(seepage::BuoyancyParams {}.validate(water)?),
        Box::new(adhesion.validate(water)?),
    ])
}

/// The step's kernels, planned from the terms as the solver's GPU backend plans them.
fn build_step(gpu: &Gpu, water: sph_core::Water, gravity: Vec3) -> Result<GpuStep, String> {
    let terms = terms(&water).map_err(|e| e.to_string())?;
    let coupling = seepage::CouplingParams::default();
    let plan = StepPlan::new(&StepTerms {
        terms: &terms,
        water: Some(water),
        soil_material: true,
        coupling: &coupling,
        gravity,
        reorder_interval: gpu::DEFAULT_REORDER_INTERVAL,
    })
    .map_err(|e| e.to_string())?;
    plan.build(gpu).map_err(|e| e.to_string())
}

fn run() -> Result<(), String> {
    let Args { sizes, reps, dfsph } = parse_args()?;
    let e = |e: gpu::GpuError| e.to_string();
    let gpu = Gpu::open().map_err(e)?;
    println!("adapter: {}", gpu.adapter_description());
    println!("timestamp queries: {}", if gpu.has_timestamps() { "yes" } else { "no" });
    let water = WaterParams::new(RADIUS, 15.0).validate().map_err(|e| e.to_string())?;
    if dfsph {
        return dfsph_solves(&gpu, &water, &sizes, reps).map_err(e);
    }
    let gravity = Vec3::new(0.0, 0.0, -9.81);
    let mut step = build_step(&gpu, water, gravity)?;
    let dt = 1e-5;
    print!("{:>9} {:>8} {:>8}", "particles", "grains", "walls");
    // water: grid, density, WCSPH and wall forces; fields: soil grid at the support and the
    // coupling fields; soil: soil grid, contact, bridge; implicit: contact history and drag.
    for s in [
        "upload",
        "water",
        "fields",
        "soil",
        "buoy+adh",
        "maxima",
        "implicit",
        "integrate",
    ] {
        print!(" {s:>12}");
    }
    println!(" {:>9} {:>11}", "total", "M p-steps/s");
    let mut profiles = Vec::new();
    for n in sizes {
        let state = tank(n, &water, 2700.0);
        let t = Instant::now();
        step.upload(&gpu, &state, &[]).map_err(e)?;
        gpu.wait("upload").map_err(e)?;
        let upload = t.elapsed().as_secs_f64();
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); 7];
        for rep in 0..reps + 1 {
            let mut k = 0;
            let mut timed = |times: &mut Vec<Vec<f64>>, f: &mut dyn FnMut() -> Result<(), gpu::GpuError>| {
                let t = Instant::now();
                f().and_then(|_| gpu.wait("stage")).map_err(e)?;
                if rep > 0 {
                    times[k].push(t.elapsed().as_secs_f64());
                }
                k += 1;
                Ok::<(), String>(())
            };
            // The coupling fields need the water grid: stage 1–2 then 2a, timed apart.
            timed(&mut times, &mut || step.prepare_water(&gpu))?;
            timed(&mut times, &mut || step.coupling_fields(&gpu))?;
            timed(&mut times, &mut || step.soil_forces(&gpu))?;
            timed(&mut times, &mut || step.coupling_forces(&gpu))?;
            let mut maxima = None;
            timed(&mut times, &mut || {
                maxima = Some(step.maxima(&gpu)?);
                Ok(())
            })?;
            if !maxima.is_some_and(|m| m.finite()) {
                return Err(format!("{n} particles: the state became non-finite"));
            }
            timed(&mut times, &mut || step.implicit(&gpu, dt))?;
            timed(&mut times, &mut || step.integrate(&gpu, dt))?;
        }
        let ms: Vec<f64> = times.into_iter().map(|v| 1e3 * median(v)).collect();
        let total: f64 = ms.iter().sum();
        let particles = state.water.len() + state.soil.len();
        print!(
            "{:>9} {:>8} {:>8} {:>12.2}",
            particles,
            state.soil.len(),
            state.boundary.len(),
            1e3 * upload
        );
        for t in &ms {
            print!(" {t:>12.2}");
        }
        println!(" {total:>9.2} {:>11.3}", particles as f64 / (total * 1e-3) / 1e6);
        if gpu.start_profile() {
            step.forces(&gpu).map_err(e)?;
            step.finish(&gpu, dt).map_err(e)?;
            // Each group in the order of its first dispatch (the step's order).
            let mut per_group: Vec<(&str, f64)> = Vec::new();
            for kernel in gpu.take_profile().map_err(e)? {
                match per_group.iter_mut().find(|(g, _)| *g == kernel.group) {
                    Some((_, t)) => *t += kernel.seconds,
                    None => per_group.push((kernel.group, kernel.seconds)),
                }
            }
            profiles.push((particles, per_group));
        }
    }
    println!("(ms per step, median of {reps}; wall-clock with the queue drained after each stage; dt = {dt} s)");
    if !profiles.is_empty() {
        println!("device time per kernel group, one step (timestamp queries), ms:");
        for (n, per_group) in profiles {
            let total: f64 = per_group.iter().map(|(_, t)| t).sum();
            let parts: Vec<String> = per_group.iter().map(|(g, t)| format!("{g} {:.3}", 1e3 * t)).collect();
            println!("{n:>9} particles: {}; total {:.3}", parts.join(", "), 1e3 * total);
        }
    }
    Ok(())
}

/// The `--dfsph` benchmark: the pressure solves on the water of [`tank`] falling at 0.3 m/s,
/// for each convergence-check interval.
fn dfsph_solves(gpu: &Gpu, water: &sph_core::Water, sizes: &[usize], reps: usize) -> Result<(), gpu::GpuError> {
    use gpu::{DeviceWater, DfsphKernels, FluidPrePass, GpuGrid, GpuPressureSolver, PressureSolve, pack_positions};
    let (prepass, kernels) = (FluidPrePass::new(gpu)?, DfsphKernels::new(gpu)?);
    let settings = sph_core::dfsph::SolveSettings::default();
    let dt = 2e-3;
    println!("sph.dfsph solves, dt = {dt} s, default tolerances (0.05 % density, 0.1 % divergence)");
    println!(
        "{:>9} {:>6} {:>10} {:>10} {:>10} {:>12} {:>10} {:>10}",
        "water", "check", "ms/step", "div iters", "dens iters", "ms/iteration", "div error", "dens error"
    );
    for &n in sizes {
        let state = tank(n, water, 2700.0);
        let support = water.kernel.support_radius();
        let plan = |x: &[Vec3]| {
            let mut p = NeighborGrid::new(support);
            p.plan(x);
            p
        };
        let water_plan = plan(&state.water.position);
        let frame = water_plan.origin();
        let position = gpu.upload_positions(
            "water",
            &pack_positions(&state.water.position, &state.water.mass, frame),
        )?;
        let grid = GpuGrid::build(
            gpu,
            prepass.grid_kernels(),
            &position,
            state.water.len(),
            &water_plan,
            frame,
        )?;
        let walls = pack_positions(&state.boundary.position, &state.boundary.volume, frame);
        let wall_position = gpu.upload_positions("walls", &walls)?;
        let wall_plan = plan(&state.boundary.position);
        let wall_grid = GpuGrid::build(
            gpu,
            prepass.grid_kernels(),
            &wall_position,
            walls.len(),
            &wall_plan,
            frame,
        )?;
        let fields =
            prepass
                .density_kernel()
                .run(gpu, water, &position, state.water.len(), &grid, Some(&wall_grid), None)?;
        let falling = vec![[0.0f32, 0.0, -0.3, 0.0]; state.water.len()];
        for check_every in [1, 2, 4, 8] {
            let mut solver = GpuPressureSolver::new(check_every);
            let (mut times, mut last) = (Vec::new(), None);
            for rep in 0..reps + 1 {
                // A fresh velocity buffer (vec4 per particle, as positions are packed).
                let velocity = gpu.upload_positions("velocities", &falling)?;
                let w = DeviceWater {
                    water,
                    position: &position,
                    velocity: &velocity,
                    density: &fields.density,
                    particles: state.water.len(),
                    grid: &grid,
                    walls: Some(&wall_grid),
                };
                gpu.wait("upload")?;
                let t = Instant::now();
                solver.prepare(gpu, &kernels, &w)?;
                let div = solver.solve(gpu, &kernels, &w, PressureSolve::Divergence, dt, &settings)?;
                let den = solver.solve(gpu, &kernels, &w, PressureSolve::Density, dt, &settings)?;
                gpu.wait("sph.dfsph")?;
                if rep > 0 {
                    times.push(t.elapsed().as_secs_f64());
                    last = Some((div, den));
                }
            }
            let ms = 1e3 * median(times);
            let (div, den) = last.expect("at least one timed repetition");
            if !(div.converged && den.converged) {
                eprintln!("check every {check_every}: a solve stopped at its iteration limit ({div:?}, {den:?})");
            }
            let per_iteration = ms / f64::from((div.iterations + den.iterations).max(1));
            // The errors the solves reached (tolerances 1e-3 and 5e-4): the run is sane.
            println!(
                "{:>9} {check_every:>6} {ms:>10.2} {:>10} {:>10} {per_iteration:>12.3} {:>10.2e} {:>10.2e}",
                state.water.len(),
                div.iterations,
                den.iterations,
                div.error,
                den.error
            );
        }
    }
    println!("(median of {reps}; the warm start carries over between repetitions, as between steps)");
    Ok(())
}
