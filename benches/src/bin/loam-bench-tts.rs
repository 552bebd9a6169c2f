//! `loam-bench-tts wcsph|dfsph PARTICLE_RADIUS [T_END] [--inset]`: the time-to-solution benchmark's loam
//! side. Runs the dam break of issue 13 (a 0.4 × 0.4 × 0.6 m column against the wall of an open
//! 1.6 × 0.4 × 1.3 m tank, Akinci walls) to `T_END` (default 0.3 s) with the chosen water solver
//! and prints one JSON line: water particles, steps, the wall time of the physics loop, the
//! front (largest x of the water plus half a spacing), its error against Martin & Moyce
//! (n² = 2, a = 2.25 in, the nearest measured column; this one has n² = 1.5) at
//! `T = t √(2g/a)`, the mean positive density deviation `⟨max(ρ/ρ0 − 1, 0)⟩` at the end, and
//! where the time went (the stages' and the terms' seconds). Beside the front, what shows
//! whether a few particles make it: the bulk front (the 99.9th percentile of x plus half a
//! spacing: the front with the furthest 0.1 % of the water left out), how many particles are
//! more than two spacings ahead of the bulk front, how many have left the tank (a coordinate
//! more than a radius outside the tank's box) and the top speed at the end — the same
//! definitions as `benches/time_to_solution.py` applies to SPlisHSPlasH.
//! With `--inset` the particles are SPlisHSPlasH's own, for equal columns: the wall particles on
//! the tank's faces and the water lattice from 2 spacings (4 r) off the back wall, the floor and
//! both side walls, where SPlisHSPlasH puts its block (`benches::TTS_INSET_FIRST_LAYER`).
//! `benches/time_to_solution.py` runs it beside SPlisHSPlasH.

use validation::setups::WaterSolver;

/// Column width `a` (m).
const WIDTH: f64 = benches::TTS_COLUMN.0;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: loam-bench-tts wcsph|dfsph PARTICLE_RADIUS [T_END] [--inset]";
    let (Some(which), Some(radius)) = (args.first(), args.get(1).and_then(|r| r.parse::<f64>().ok())) else {
        eprintln!("{usage}");
        std::process::exit(2);
    };
    let t_end: f64 = args.get(2).and_then(|t| t.parse().ok()).unwrap_or(0.3);
    let inset = args.iter().any(|a| a == "--inset");
    let water_solver = match which.as_str() {
        "wcsph" => WaterSolver::Wcsph,
        "dfsph" => WaterSolver::Dfsph(sph_core::DfsphParams::default()),
        _ => {
            eprintln!("{usage}");
            std::process::exit(2);
        }
    };
    let spacing = 2.0 * radius;
    let (solver, state) = benches::tts_dam_break(radius, inset, water_solver, t_end);
    let front = state.water.position.iter().map(|x| x.x).fold(f64::MIN, f64::max) + 0.5 * spacing;
    let sanity = benches::FrontSanity::of(&state.water.position, &state.water.velocity, radius);
    let time_scale = (2.0 * 9.81 / WIDTH).sqrt();
    let mm = validation::reference::columns(validation::reference::MARTIN_MOYCE_A225);
    let reference = validation::interpolate(&mm[0], &mm[1], t_end * time_scale).map(|z| z * WIDTH);
    let rho = &solver.fluid_fields().density;
    let deviation = rho.iter().map(|r| (r / 1000.0 - 1.0).max(0.0)).sum::<f64>() / rho.len().max(1) as f64;
    let stats = solver.stats();
    println!(
        "{}",
        serde_json::json!({
            "code": format!("loam {}{}", solver.term_ids()[0], if inset { " (inset block)" } else { "" }),
            "water_particles": state.water.len(),
            "particle_radius": radius,
            "threads": rayon::current_num_threads(),
            "t_end": t_end,
            "steps": stats.steps,
            "dt_mean": stats.dt_mean(),
            "dt_min": stats.dt_min,
            "active_bounds": stats.active_bound_counts,
            "wall_s": stats.physics_seconds(),
            "front_m": front,
            "reference_front_m": reference,
            "front_error": reference.map(|r| (front - r) / r),
            "front_bulk_m": sanity.bulk_front,
            "ahead_of_bulk_front": sanity.ahead_of_bulk_front,
            "outside_tank": sanity.outside_tank,
            "top_speed_m_s": sanity.top_speed,
            "mean_density_deviation": deviation,
            "projection": stats.projection,
            "stage_seconds": stats.stage_seconds,
            "term_seconds": stats.term_seconds,
        })
    );
}
