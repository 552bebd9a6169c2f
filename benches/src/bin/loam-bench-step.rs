//! `loam-bench-step PARTICLES [STEPS]`: times STEPS WCSPH steps of the benchmark dam break
//! (radius 0.025 m, fixed dt 5e-4 s) and prints one JSON line: particle-steps/s, time per
//! stage and per term, peak RSS per water particle. Used by `benches/compare_splishsplash.py`
//! to put loam next to SPlisHSPlasH in one run.

use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let particles: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(30_000);
    let steps: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let (mut solver, mut state) = benches::dam_break(particles, 10);
    let base = solver.stats().clone();
    let t = Instant::now();
    for _ in 0..steps {
        if let Err(e) = solver.step(&mut state) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
    let wall = t.elapsed().as_secs_f64();
    let s = solver.stats();
    let stages = benches::ms_per_step(&s.stage_seconds, &base.stage_seconds, steps);
    let terms = benches::ms_per_step(&s.term_seconds, &base.term_seconds, steps);
    let rss = benches::peak_rss_bytes();
    let rho = &solver.fluid_fields().density;
    let deviation = rho.iter().map(|r| (r / 1000.0 - 1.0).max(0.0)).sum::<f64>() / rho.len().max(1) as f64;
    println!(
        "{}",
        serde_json::json!({
            "code": "loam",
            "water_particles": state.water.len(),
            "boundary_particles": state.boundary.len(),
            "threads": rayon::current_num_threads(),
            "steps": steps,
            "dt": benches::FIXED_DT,
            "particle_radius": benches::PARTICLE_RADIUS,
            "wall_s": wall,
            "ms_per_step": wall / steps as f64 * 1e3,
            "particle_steps_per_s": state.water.len() as f64 * steps as f64 / wall,
            "stage_ms_per_step": stages,
            "term_ms_per_step": terms,
            "peak_rss_bytes": rss,
            "mean_density_deviation": deviation,
            "peak_rss_bytes_per_water_particle": rss.map(|r| r as f64 / state.water.len() as f64),
        })
    );
}
