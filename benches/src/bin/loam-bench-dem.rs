//! `loam-bench-dem GRAINS [STEPS] [--no-capillary] [--warm=STEPS]`: times STEPS solver steps of
//! the settling soil block (`benches::soil_box`, after `--warm` steps, default 50; 1500 at 20k
//! grains leave a settled pack in contact) and prints one JSON line: grain-steps/s, time per
//! stage and per term, and at the end the contacts per grain, kinetic energy per grain and top
//! speed (`benches::packing_sanity`: whether the pack is the dense settled one it claims).
//! Used by `benches/compare_warp.py` and `benches/compare_lammps.py` to put loam next to NVIDIA
//! Warp's DEM example and LAMMPS's `in.chute`.

use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let capillary = !args.iter().any(|a| a == "--no-capillary");
    let mut nums = args.iter().filter(|a| !a.starts_with("--")).map(|a| a.parse::<u64>());
    let grains = match nums.next() {
        Some(Ok(n)) => n as usize,
        None => 20_000,
        Some(Err(e)) => {
            eprintln!("error: GRAINS must be a number ({e})");
            std::process::exit(2);
        }
    };
    let steps = match nums.next() {
        Some(Ok(n)) => n,
        None => 200,
        Some(Err(e)) => {
            eprintln!("error: STEPS must be a number ({e})");
            std::process::exit(2);
        }
    };
    let warm = match args
        .iter()
        .find_map(|a| a.strip_prefix("--warm="))
        .map(str::parse::<usize>)
    {
        None => 50,
        Some(Ok(n)) => n,
        Some(Err(e)) => {
            eprintln!("error: --warm=STEPS must be a number ({e})");
            std::process::exit(2);
        }
    };
    let (mut solver, mut state) = benches::soil_box(grains, capillary, warm);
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
    println!(
        "{}",
        serde_json::json!({
            "code": "loam",
            "grains": state.soil.len(),
            "boundary_particles": state.boundary.len(),
            "terms": solver.term_ids(),
            "threads": rayon::current_num_threads(),
            "steps": steps,
            "wall_s": wall,
            "ms_per_step": wall / steps as f64 * 1e3,
            "grain_steps_per_s": state.soil.len() as f64 * steps as f64 / wall,
            "stage_ms_per_step": benches::ms_per_step(&s.stage_seconds, &base.stage_seconds, steps),
            "term_ms_per_step": benches::ms_per_step(&s.term_seconds, &base.term_seconds, steps),
            "at_end": benches::packing_sanity(&state.soil),
        })
    );
}
