//! `mpirun -n N loam-mpi-check SCENE [--until SECONDS] [--scale FACTOR] [--adaptive]`
//! (feature `mpi`, issue 16 in progress): a scene run over N MPI ranks against the same scene
//! run in one process.
//!
//! Every rank builds the scene and runs its part of it (`solver::distributed::RankRun` over
//! [`loam::distributed::MpiRanks`]): each step its own particles with the ghosts it received,
//! the step the minimum over ranks of the bounds over own particles (`MPI_Allreduce`), then
//! every particle to its owner and as a ghost to the ranks whose halo holds it, with its
//! contact springs and wetness memory (`MPI_Alltoallv`). At `--until` (default: 0.01 s) the
//! particles are gathered on rank 0, which runs the scene in one process to the same time and
//! compares, by id: the same particles, the same steps, positions within 1e-6 of a particle
//! spacing, the frame's densities within 1e-9. Emitters run on every rank alike (each slot
//! decided by the rank that owns it). `--adaptive` drops the scene's `fixed_dt`.
//! Exit status 0 when the run over ranks matches; prints `mpi_check_N_ranks pass`.

use anyhow::{Context, Result, bail};
use loam::SceneSource;
use loam::distributed::{MpiRanks, gather_on_root};
use loam_base::{Real, State, Vec3};
use mpi::traits::*;
use scene::Overrides;
use scene::SceneRunner;
use scene::run::RankedRunner;
use solver::distributed::Collective;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// The command line.
struct Args {
    scene: String,
    until: Real,
    scale: Option<Real>,
    adaptive: bool,
}

fn parse() -> Result<Args> {
    let usage = "usage: mpirun -n N loam-mpi-check SCENE [--until SECONDS] [--scale FACTOR] [--adaptive]";
    let mut args = std::env::args().skip(1);
    let mut out = Args {
        scene: String::new(),
        until: 0.01,
        scale: None,
        adaptive: false,
    };
    while let Some(a) = args.next() {
        let mut number = |what: &str| -> Result<Real> {
            let v = args.next().with_context(|| format!("{what} needs a value; {usage}"))?;
            v.parse().with_context(|| format!("{what} {v}: not a number"))
        };
        match a.as_str() {
            "--until" => out.until = number("--until")?,
            "--scale" => out.scale = Some(number("--scale")?),
            "--adaptive" => out.adaptive = true,
            s if !s.starts_with('-') && out.scene.is_empty() => out.scene = s.to_owned(),
            s => bail!("unknown argument {s}; {usage}"),
        }
    }
    if out.scene.is_empty() {
        bail!("{usage}");
    }
    if !(out.until.is_finite() && out.until > 0.0) {
        bail!("--until must be a positive time, got {}", out.until);
    }
    Ok(out)
}

/// The largest distance between the same particle (by id) in `a` and `b`, m, and the largest
/// density difference over the largest density (`a_density` by `a`'s water, `b_density` by
/// `b`'s).
fn differences(a: &State, a_density: &[Real], b: &State, b_density: &[Real]) -> Result<(Real, Real)> {
    let mut dx: Real = 0.0;
    for (sa, sb) in [(&a.water, &b.water), (&a.soil, &b.soil)] {
        if sa.len() != sb.len() {
            bail!("{} particles over the ranks, {} in one process", sa.len(), sb.len());
        }
        let at: HashMap<u32, usize> = sb.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        for i in 0..sa.len() {
            let j = *at.get(&sa.id[i]).context("a particle id one process does not have")?;
            dx = dx.max((sa.position[i] - sb.position[j]).norm());
        }
    }
    let at: HashMap<u32, usize> = b.water.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let scale = b_density.iter().fold(Real::MIN_POSITIVE, |m, d| m.max(d.abs()));
    let mut drho: Real = 0.0;
    if a_density.len() != b_density.len() {
        bail!(
            "the gathered frame has {} densities, one process {}",
            a_density.len(),
            b_density.len()
        );
    }
    for (i, d) in a_density.iter().enumerate() {
        drho = drho.max((d - b_density[at[&a.water.id[i]]]).abs() / scale);
    }
    Ok((dx, drho))
}

/// Total momentum, kg m/s.
fn momentum(state: &State) -> Vec3 {
    [&state.water, &state.soil]
        .iter()
        .flat_map(|s| s.velocity.iter().zip(&s.mass).map(|(v, m)| v * *m))
        .sum()
}

fn main() -> Result<()> {
    let universe = mpi::initialize().context("MPI did not start (run under mpirun)")?;
    let world = universe.world();
    let ranks = MpiRanks::world();
    let (rank, size) = (ranks.rank(), ranks.size());
    let args = parse()?;
    let (_, built) = SceneSource::resolve(Some(&args.scene))?.build(Overrides {
        scale: args.scale,
        ..Overrides::default()
    })?;
    let mut built = built;
    if args.adaptive {
        built.config.settings.fixed_dt = None;
    }
    let collective: Arc<dyn Collective> = Arc::new(ranks);
    let mut runner = RankedRunner::new(&built, collective)?;
    let run = &runner.run;
    let (owned_water, owned_soil, first_ghosts) = (run.owned().water.len(), run.owned().soil.len(), run.ghost_count());
    world.barrier();
    let t = Instant::now();
    let steps = runner.advance_to(args.until)?;
    let seconds = t.elapsed().as_secs_f64();
    let summary = [owned_water as f64, owned_soil as f64, first_ghosts as f64, seconds];
    let summaries = gather_on_root(&world, &summary);
    let gathered = runner.run.gather()?;

    let mut verdict = [0u8];
    if let (Some(summaries), Some(frame)) = (summaries, gathered) {
        let mut one = SceneRunner::new(built.clone())?;
        let t = Instant::now();
        one.advance_to(args.until)?;
        let one_seconds = t.elapsed().as_secs_f64();
        let one_steps = one.solver.stats().steps as usize;
        let (whole, solver) = (&one.state, &one.solver);
        let spacing = 2.0 * built.particle_radius;
        let (dx, drho) = differences(
            &frame.state,
            &frame.fluid.density,
            whole,
            &solver.fluid_fields().density,
        )?;
        let dp = (momentum(&frame.state) - momentum(whole)).norm();
        println!(
            "loam-mpi-check: {} over {size} ranks to t = {:.4} s: {} water, {} grains, {steps} steps (one process: {one_steps}, {one_seconds:.2} s)",
            built.name,
            frame.state.time,
            whole.water.len(),
            whole.soil.len(),
        );
        for (r, s) in summaries.chunks_exact(4).enumerate() {
            println!(
                "  rank {r}: {} water, {} grains owned at the start, {} ghosts; {:.2} s",
                s[0], s[1], s[2], s[3]
            );
        }
        let ok = steps == one_steps && dx / spacing < 1e-6 && drho < 1e-9;
        println!(
            "  against one process: positions {:.1e} of a spacing, densities {drho:.1e} of the largest, momentum {dp:.1e} kg m/s: {}",
            dx / spacing,
            if ok { "pass" } else { "FAIL" }
        );
        // The line `cargo xtask verify` counts.
        println!("mpi_check_{size}_ranks {}", if ok { "pass" } else { "FAIL" });
        verdict[0] = u8::from(ok);
    }
    world.process_at_rank(0).broadcast_into(&mut verdict[..]);
    if verdict[0] == 1 {
        Ok(())
    } else {
        bail!("rank {rank}: the run over ranks does not match one process's")
    }
}
