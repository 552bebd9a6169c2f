//! `mpirun -n N loam-bench-ranks SCENE [--scale FACTOR] [--steps STEPS]` (feature `mpi`,
//! issue 16): the cost of a run over N ranks — wall time per step, each rank's particles,
//! ghosts, communication time and bytes sent per step — as one JSON line from rank 0.
//!
//! With `-n 1` it also times the same steps in one process without the rank machinery (the
//! plain `Solver`), the baseline the overhead of a part is judged against. Beside each timing,
//! that the run is sane: the largest water compression `ρ/ρ0 − 1` after the last step
//! and the particles lost (escaped and removed). Strong scaling: the
//! same `--scale` over 1 and 2 ranks; weak scaling: `--scale` in proportion to the ranks.

use anyhow::{Context, Result, bail};
use loam::SceneSource;
use loam::distributed::MpiRanks;
use mpi::traits::*;
use scene::Overrides;
use solver::Solver;
use solver::decomposition::Decomposition;
use solver::distributed::{Collective, RankRun};
use std::sync::Arc;
use std::time::Instant;

fn main() -> Result<()> {
    let universe = mpi::initialize().context("MPI did not start (run under mpirun)")?;
    let world = universe.world();
    let ranks = MpiRanks::world();
    let usage = "usage: mpirun -n N loam-bench-ranks SCENE [--scale FACTOR] [--steps STEPS]";
    let mut args = std::env::args().skip(1);
    let (mut scene, mut scale, mut steps) = (None, None, 200usize);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--scale" => scale = Some(args.next().context(usage)?.parse::<f64>().context("--scale")?),
            "--steps" => steps = args.next().context(usage)?.parse().context("--steps")?,
            s if !s.starts_with('-') && scene.is_none() => scene = Some(s.to_owned()),
            s => bail!("unknown argument {s}; {usage}"),
        }
    }
    let scene = scene.context(usage)?;
    let (_, built) = SceneSource::resolve(Some(&scene))?.build(Overrides {
        scale,
        ..Overrides::default()
    })?;
    let (water, soil) = (built.state.water.len(), built.state.soil.len());
    let decomposition = Decomposition::by_count(&built.state, ranks.size())?;
    let collective: Arc<dyn Collective> = Arc::new(ranks);
    let mut run = RankRun::start(collective, &built.config, &built.state, decomposition)?;
    let (lo, hi) = built.domain;
    run.solver_mut().set_domain(lo, hi);
    run.solver_mut().set_walls(built.walls.clone());
    world.barrier();
    let t = Instant::now();
    for _ in 0..steps {
        run.step()?;
    }
    let seconds = t.elapsed().as_secs_f64();
    let Some(shares) = loam::distributed::gather_shares(&run, seconds) else {
        return Ok(());
    };
    let lost = (water + soil) as i64
        - shares
            .iter()
            .map(|r| (r.water_particles + r.soil_grains) as i64)
            .sum::<i64>();
    // The baseline with its own sanity figures: the largest density deviation, particles lost.
    let one_process = if ranks.size() == 1 {
        let mut state = built.state.clone();
        let mut solver = Solver::new(&built.config, &mut state)?;
        solver.set_domain(lo, hi);
        solver.set_walls(built.walls.clone());
        let t = Instant::now();
        for _ in 0..steps {
            solver.step(&mut state)?;
        }
        let seconds = t.elapsed().as_secs_f64() / steps as f64;
        let rest = solver.water().map_or(1.0, |w| w.rest_density);
        let deviation = solver
            .fluid_fields()
            .density
            .iter()
            .fold(0.0, |m: f64, d| m.max(d / rest - 1.0));
        let lost = (water + soil) as i64 - (state.water.len() + state.soil.len()) as i64;
        Some(serde_json::json!({"seconds_per_step": seconds, "density_deviation": deviation, "particles_lost": lost}))
    } else {
        None
    };
    let per_rank: Vec<serde_json::Value> = shares
        .iter()
        .map(|r| {
            serde_json::json!({
                "rank": r.rank,
                "water": r.water_particles,
                "soil": r.soil_grains,
                "ghosts": r.ghosts,
                "seconds_per_step": r.step_seconds / steps as f64,
                "communication_share": r.communication_seconds / r.step_seconds,
                "bytes_sent_per_step": r.bytes_sent as f64 / steps as f64,
                "density_deviation": r.density_deviation,
            })
        })
        .collect();
    let slowest = shares.iter().map(|r| r.step_seconds).fold(0.0, f64::max);
    let deviation = shares.iter().map(|r| r.density_deviation).fold(0.0, f64::max);
    let out = serde_json::json!({
        "scene": built.name,
        "scale": scale.unwrap_or(1.0),
        "ranks": ranks.size(),
        "threads_per_rank": rayon::current_num_threads(),
        "water": water,
        "soil": soil,
        "steps": steps,
        "seconds_per_step": slowest / steps as f64,
        "particle_steps_per_second": (water + soil) as f64 * steps as f64 / slowest,
        "density_deviation": deviation,
        "particles_lost": lost,
        "one_process": one_process,
        "per_rank": per_rank,
    });
    println!("{out}");
    Ok(())
}
