//! `loam-bench-lists PARTICLE_RADIUS [T] [REPEATS]`: the DFSPH neighbour loops alone, on the
//! time-to-solution dam break (`loam-bench-tts`'s scene) advanced to `T` s (default 0.15, the
//! water spread over the floor). Times, each the median of `REPEATS` (default 15): the build of
//! the neighbour lists with the density sums (`Neighbourhoods::rebuild`), one density-rate pass
//! and one pressure-acceleration pass (the two halves of a solve iteration), with the fastest
//! run of each (`*_fastest_ms`). Prints one JSON line (milliseconds, 2 threads unless
//! `RAYON_NUM_THREADS` says otherwise).

use loam_base::grid::NeighborGrid;
use loam_base::{Real, Vec3};
use rayon::prelude::*;
use sph_core::dfsph::{Neighbourhoods, density_rate, pressure_acceleration};
use std::time::Instant;
use validation::setups::WaterSolver;

/// The median and the fastest of `repeats` runs, ms (on a shared virtual machine the fastest
/// is the steadier figure to compare two builds by).
fn timed_ms(repeats: usize, mut run: impl FnMut()) -> (f64, f64) {
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(radius) = args.first().and_then(|r| r.parse::<f64>().ok()) else {
        eprintln!("usage: loam-bench-lists PARTICLE_RADIUS [T] [REPEATS]");
        std::process::exit(2);
    };
    let t_end: f64 = args.get(1).and_then(|t| t.parse().ok()).unwrap_or(0.15);
    let repeats: usize = args.get(2).and_then(|t| t.parse().ok()).unwrap_or(15).max(1);
    let dfsph = WaterSolver::Dfsph(sph_core::DfsphParams::default());
    let (_solver, state) = benches::tts_dam_break(radius, false, dfsph, t_end);
    let water = sph_core::WaterParams::new(radius, 48.5)
        .validate()
        .expect("the bench's water is valid");
    let support = water.kernel.support_radius();
    let mut grid = NeighborGrid::new(support);
    grid.rebuild(&state.water.position);
    let mut wall_grid = NeighborGrid::new(support);
    wall_grid.rebuild(&state.boundary.position);
    let boundary = Some((&state.boundary, &wall_grid));
    let (position, mass) = (&state.water.position, &state.water.mass);
    let mut lists = Neighbourhoods::default();
    let build = timed_ms(repeats, || {
        lists.rebuild(&water.kernel, position, mass, &grid, boundary, water.rest_density)
    });
    let build_without_walls = timed_ms(repeats, || {
        lists.rebuild(&water.kernel, position, mass, &grid, None, water.rest_density)
    });
    let grid_ms = timed_ms(repeats, || grid.rebuild(position));
    lists.rebuild(&water.kernel, position, mass, &grid, boundary, water.rest_density);
    let velocity = &state.water.velocity;
    let n = lists.len();
    let mut rates = vec![0.0; n];
    let rate = timed_ms(repeats, || {
        rates
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, r)| *r = density_rate(&lists, i, velocity))
    });
    let kappa_over_density: Vec<Real> = rates.iter().map(|r| r.max(0.0) * 1e-9).collect();
    let mut dv = vec![Vec3::zeros(); n];
    let apply = timed_ms(repeats, || {
        dv.par_iter_mut()
            .enumerate()
            .for_each(|(i, a)| *a = pressure_acceleration(&lists, i, &kappa_over_density))
    });
    let pairs: usize = (0..n).map(|i| lists.water_of(i).len()).sum();
    println!(
        "{}",
        serde_json::json!({
            "water_particles": n,
            "water_pairs_per_particle": pairs as f64 / n.max(1) as f64,
            "t": t_end,
            "threads": rayon::current_num_threads(),
            "build_ms": build.0,
            "build_fastest_ms": build.1,
            "build_without_walls_ms": build_without_walls.0,
            "water_grid_ms": grid_ms.0,
            "wall_particles": state.boundary.len(),
            "density_rate_pass_ms": rate.0,
            "density_rate_pass_fastest_ms": rate.1,
            "pressure_acceleration_pass_ms": apply.0,
            "pressure_acceleration_pass_fastest_ms": apply.1,
        })
    );
}
