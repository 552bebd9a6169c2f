//! `loam-bench-gpu [--sizes N,N,…] [--reps K]`: times the stages that run on the GPU today
//! (upload, neighbour search, SPH density/pressure) on a water block resting in a tank, next to
//! the same stages on the CPU, and prints ms per step for each (median of K repetitions).
//!
//! Stage times are wall-clock with the queue drained after each stage (no timestamp queries:
//! they need the `TIMESTAMP_QUERY` feature, which not every adapter has), so they include the
//! submission and synchronisation cost. On lavapipe (Mesa's CPU Vulkan) the figures check that
//! the benchmark runs; they are not GPU performance.

use gpu::{FluidFieldsKernel, Gpu, GpuGrid, GridKernels, pack_positions};
use loam_base::term::FluidFields;
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real, Vec3};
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

fn parse_args() -> Result<(Vec<usize>, usize), String> {
    let (mut sizes, mut reps) = (vec![100_000, 500_000, 1_800_000], 5);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let value = args.next().ok_or_else(|| format!("{a} needs a value"))?;
        match a.as_str() {
            "--sizes" => {
                sizes = value
                    .split(',')
                    .map(|s| s.trim().parse::<usize>().map_err(|e| format!("--sizes {s}: {e}")))
                    .collect::<Result<_, _>>()?;
            }
            "--reps" => reps = value.parse().map_err(|e| format!("--reps {value}: {e}"))?,
            other => return Err(format!("unknown argument {other} (usage: --sizes N,N,… --reps K)")),
        }
    }
    if sizes.contains(&0) || reps == 0 {
        return Err("sizes and repetitions must be positive".into());
    }
    Ok((sizes, reps))
}

/// A cubic water block of about `n` particles on a floor and against two walls.
fn tank(n: usize, r: Real) -> (ParticleSet, BoundarySet) {
    let side = (n as Real).cbrt().round().max(1.0) as i64;
    let s = 2.0 * r;
    let mut water = Vec::with_capacity((side * side * side) as usize);
    for k in 0..side {
        for j in 0..side {
            for i in 0..side {
                water.push(Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * s);
            }
        }
    }
    let mut walls = Vec::new();
    for a in -1..=side {
        for b in -1..=side {
            walls.push(Vec3::new(a as Real, b as Real, -0.5) * s);
            walls.push(Vec3::new(-0.5, a as Real, b as Real) * s);
            walls.push(Vec3::new(a as Real, -0.5, b as Real) * s);
        }
    }
    let p = WaterParams::new(r, 20.0).validate().expect("valid water");
    (
        ParticleSet::at_rest(water, p.particle_mass(), r),
        BoundarySet::new(walls),
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn run() -> Result<(), String> {
    let (sizes, reps) = parse_args()?;
    let gpu = Gpu::open().map_err(|e| e.to_string())?;
    println!("adapter: {}", gpu.adapter_description());
    println!("CPU: {} rayon threads", rayon::current_num_threads());
    let grid_kernels = GridKernels::new(&gpu).map_err(|e| e.to_string())?;
    let density_kernel = FluidFieldsKernel::new(&gpu).map_err(|e| e.to_string())?;
    println!(
        "{:>10} {:>10} {:>12} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "particles", "walls", "gpu upload", "gpu grid", "gpu density", "gpu total", "cpu grid", "cpu density"
    );
    let r = 0.005;
    let water = WaterParams::new(r, 20.0).validate().map_err(|e| e.to_string())?;
    let support = water.kernel.support_radius();
    for n in sizes {
        let (set, mut walls) = tank(n, r);
        let mut wall_grid = NeighborGrid::new(support);
        wall_grid.rebuild(&walls.position);
        walls.volume = sph_core::akinci::boundary_volumes(&water.kernel, &walls.position, &wall_grid);
        let mut water_grid = NeighborGrid::new(support);
        let (mut upload, mut grid_t, mut dens, mut cpu_grid, mut cpu_dens) = (vec![], vec![], vec![], vec![], vec![]);
        for _ in 0..reps {
            // GPU: upload, bin both groups, density; the queue is drained after each stage.
            let t = Instant::now();
            water_grid.plan(&set.position);
            let frame = water_grid.origin();
            let water_buf = gpu
                .upload_positions("water positions", &pack_positions(&set.position, &set.mass, frame))
                .map_err(|e| e.to_string())?;
            let wall_buf = gpu
                .upload_positions("wall positions", &pack_positions(&walls.position, &walls.volume, frame))
                .map_err(|e| e.to_string())?;
            gpu.wait("upload").map_err(|e| e.to_string())?;
            upload.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let wg = GpuGrid::build(&gpu, &grid_kernels, &water_buf, set.len(), &water_grid, frame)
                .map_err(|e| e.to_string())?;
            let bg = GpuGrid::build(&gpu, &grid_kernels, &wall_buf, walls.len(), &wall_grid, frame)
                .map_err(|e| e.to_string())?;
            gpu.wait("grid").map_err(|e| e.to_string())?;
            grid_t.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let fields = density_kernel
                .run(&gpu, &water, &water_buf, set.len(), &wg, Some(&bg))
                .map_err(|e| e.to_string())?;
            gpu.wait("density").map_err(|e| e.to_string())?;
            dens.push(t.elapsed().as_secs_f64());
            drop(fields);
            // CPU twins of the same stages.
            let t = Instant::now();
            water_grid.rebuild(&set.position);
            cpu_grid.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let mut f = FluidFields::default();
            sph_core::density::update_fluid_fields(&water, &set, &water_grid, Some((&walls, &wall_grid)), None, &mut f);
            cpu_dens.push(t.elapsed().as_secs_f64());
        }
        let ms = |v: Vec<f64>| 1e3 * median(v);
        let (u, g, d) = (ms(upload), ms(grid_t), ms(dens));
        println!(
            "{:>10} {:>10} {:>12.2} {:>12.2} {:>12.2} {:>12.2} {:>12.2} {:>12.2}",
            set.len(),
            walls.len(),
            u,
            g,
            d,
            u + g + d,
            ms(cpu_grid),
            ms(cpu_dens)
        );
    }
    println!("(ms per step, median of {reps}; wall-clock with the queue drained after each stage)");
    Ok(())
}
