//! `loam-bench-halo [SCENE] [--scale F] [--ranks 2,4,8]`: what a run over several processes
//! would hold per rank for a scene's initial state (issue 16): the decomposition of
//! `solver::decomposition` by particle count, and per rank count the most particles a rank
//! owns, the most ghosts it needs with the ghost range of `GHOST_RANGES` interaction ranges
//! (every field computed at the ghosts from their own neighbours) and with one range (what a
//! step that exchanges the fields it computes would send per exchange), as particles and as
//! bytes of particle records, and the imbalance. A table on standard output; no timing.

use loam::SceneSource;
use scene::Overrides;
use solver::Solver;
use solver::decomposition::{Decomposition, GHOST_RANGES, RECORD_NUMBERS, imbalance, moving_positions};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|k| args.get(k + 1));
    let scene = args.first().filter(|a| !a.starts_with("--")).map(String::as_str);
    let scale = value("--scale").map(|s| s.parse::<f64>()).transpose()?;
    let ranks: Vec<usize> = value("--ranks")
        .map_or("2,4,8,16,32,64", String::as_str)
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let source = SceneSource::resolve(scene)?;
    let (_, built) = source.build(Overrides {
        scale,
        ..Overrides::default()
    })?;
    let mut state = built.state.clone();
    let solver = Solver::new(&built.config, &mut state)?;
    let range = solver.interaction_range(&state);
    let points = moving_positions(&state);
    let weights = vec![1.0; points.len()];
    println!(
        "{}: {} water, {} grains; interaction range {:.4} m, ghost range {GHOST_RANGES} × {:.4} m",
        built.name,
        state.water.len(),
        state.soil.len(),
        range,
        range
    );
    println!(
        "| ranks | most owned | most ghosts, {GHOST_RANGES} ranges | of owned | MB | most ghosts, 1 range | of owned | imbalance |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for &n in &ranks {
        let d = Decomposition::bisect(&points, &weights, n)?;
        let loads = d.loads(&points, &weights);
        let ghosts = |rank: usize, width: f64| d.ghost_records(rank, &state, &[], width).len() / RECORD_NUMBERS;
        let (mut owned, mut fat, mut thin) = (0usize, 0usize, 0usize);
        let (mut fat_ratio, mut thin_ratio) = (0.0f64, 0.0f64);
        for (rank, load) in loads.iter().enumerate() {
            let (f, t) = (ghosts(rank, GHOST_RANGES * range), ghosts(rank, range));
            owned = owned.max(*load as usize);
            fat = fat.max(f);
            thin = thin.max(t);
            fat_ratio = fat_ratio.max(f as f64 / load.max(1.0));
            thin_ratio = thin_ratio.max(t as f64 / load.max(1.0));
        }
        println!(
            "| {n} | {owned} | {fat} | {fat_ratio:.2} | {:.2} | {thin} | {thin_ratio:.2} | {:.3} |",
            (fat * RECORD_NUMBERS * 8) as f64 / 1e6,
            imbalance(&loads)
        );
    }
    Ok(())
}
