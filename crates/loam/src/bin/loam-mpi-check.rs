//! `mpirun -n N loam-mpi-check SCENE [STEPS]` (feature `mpi`, issue 16 in progress): one step
//! of a scene split over N ranks, with each rank's ghosts sent to it over MPI, against one
//! process's forces.
//!
//! Every rank runs the whole scene on its own to `STEPS` (default 150; the same arithmetic on
//! each), so that the contacts carry springs and the grains a wetness memory. Then each rank
//! keeps only its own particles (`solver::decomposition`, bisection by particle count), sends
//! every other rank the particles within `GHOST_RANGES` interaction ranges of that rank's
//! region (`MPI_Alltoallv` of particle records), builds its part from its own particles and
//! what it received, and steps it once. The forces on its own particles go to rank 0, which
//! compares them, by particle id, with its one-process step: the largest difference over the
//! largest force must be below 1e-12 for the water, the grains and their torques. Each ghost
//! grain's contact springs (`Solver::term_history_of`) go with it in a second exchange; a rank
//! takes from its own run only its own grains' springs.
//! The scene must have a fixed step (`[solver] fixed_dt`): the bounds are not yet reduced
//! over ranks. Exit status 0 when every rank matches, 1 otherwise.

use anyhow::{Context, Result, bail};
use loam::SceneSource;
use loam::distributed::{exchange, gather_on_root};
use loam_base::{Forces, Group, Real, State, Vec3};
use mpi::traits::*;
use scene::Overrides;
use solver::Solver;
use solver::decomposition::{Decomposition, GHOST_RANGES, ParticleRecord, RECORD_NUMBERS};
use std::collections::{HashMap, HashSet};
use std::time::Instant;

/// Numbers per force record: group, id, force (3), torque (3).
const FORCE_NUMBERS: usize = 8;

/// The forces of the particles marked in `owned_water` / `owned_soil`, as force records.
fn force_records(state: &State, forces: &Forces, owned_water: &[bool], owned_soil: &[bool]) -> Vec<f64> {
    let mut out = Vec::new();
    for (i, _) in owned_water.iter().enumerate().filter(|(_, o)| **o) {
        out.extend([0.0, Real::from(state.water.id[i])]);
        out.extend(forces.water[i].iter().chain(Vec3::zeros().iter()));
    }
    for (i, _) in owned_soil.iter().enumerate().filter(|(_, o)| **o) {
        out.extend([1.0, Real::from(state.soil.id[i])]);
        out.extend(forces.soil[i].iter().chain(forces.soil_torque[i].iter()));
    }
    out
}

/// The largest difference of the gathered force records from one process's, over its largest
/// force (water, grains) and torque; and how many particles the records hold.
fn compare(gathered: &[f64], whole: &State, forces: &Forces) -> ([Real; 3], usize) {
    let water_at: HashMap<u32, usize> = whole.water.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let soil_at: HashMap<u32, usize> = whole.soil.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let largest = |v: &[Vec3]| v.iter().map(|f| f.norm()).fold(Real::MIN_POSITIVE, Real::max);
    let scale = [
        largest(&forces.water),
        largest(&forces.soil),
        largest(&forces.soil_torque),
    ];
    let mut worst: [Real; 3] = [0.0; 3];
    for r in gathered.chunks_exact(FORCE_NUMBERS) {
        let (f, t) = (Vec3::new(r[2], r[3], r[4]), Vec3::new(r[5], r[6], r[7]));
        if r[0] == 0.0 {
            let i = water_at[&(r[1] as u32)];
            worst[0] = worst[0].max((f - forces.water[i]).norm() / scale[0]);
        } else {
            let i = soil_at[&(r[1] as u32)];
            worst[1] = worst[1].max((f - forces.soil[i]).norm() / scale[1]);
            worst[2] = worst[2].max((t - forces.soil_torque[i]).norm() / scale[2]);
        }
    }
    (worst, gathered.len() / FORCE_NUMBERS)
}

fn main() -> Result<()> {
    let universe = mpi::initialize().context("MPI did not start (run under mpirun)")?;
    let world = universe.world();
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(scene) = args.first() else {
        bail!("usage: mpirun -n N loam-mpi-check SCENE [STEPS]");
    };
    let steps: u64 = args
        .get(1)
        .map_or(Ok(150), |s| s.parse())
        .context("STEPS must be a whole number")?;
    let (_, built) = SceneSource::resolve(Some(scene))?.build(Overrides::default())?;
    let config = built.config.clone();
    if config.settings.fixed_dt.is_none() {
        bail!(
            "{scene}: loam-mpi-check needs a fixed step (`[solver] fixed_dt`): the bounds are not yet reduced over ranks"
        );
    }

    // The whole run on every rank, to `steps`.
    let mut whole = built.state.clone();
    let mut solver = Solver::new(&config, &mut whole)?;
    for _ in 0..steps {
        solver.step(&mut whole)?;
    }
    let range = solver.interaction_range(&whole);
    let memory = solver.saturation_memory().to_vec();
    let decomposition = Decomposition::by_count(&whole, size)?;

    // This rank's particles, its ghosts from the others over MPI, and one step of its part.
    let (own, own_memory) = decomposition.owned(rank, &whole, &memory);
    let outgoing: Vec<Vec<f64>> = (0..size)
        .map(|q| {
            if q == rank {
                Vec::new()
            } else {
                decomposition.ghost_records(q, &own, &own_memory, GHOST_RANGES * range)
            }
        })
        .collect();
    // With each ghost grain, the springs it heads, from this rank's own (the rank uses only
    // its own grains' springs of the run it made).
    let owned_grain = |id: u32| decomposition.owner(&whole.soil.position[id as usize]) == rank;
    let own_springs = solver.term_history_of(&owned_grain)?;
    let mut outgoing_springs = Vec::with_capacity(size);
    for records in &outgoing {
        let ids: HashSet<u32> = records
            .chunks_exact(RECORD_NUMBERS)
            .map(ParticleRecord::read)
            .filter_map(|r| r.ok().filter(|r| r.group == Group::Soil).map(|r| r.id))
            .collect();
        outgoing_springs.push(solver.term_history_of(&|id| owned_grain(id) && ids.contains(&id))?);
    }
    world.barrier();
    let t = Instant::now();
    let ghosts = exchange(&world, &outgoing).concat();
    let ghost_springs = exchange(&world, &outgoing_springs);
    let exchange_seconds = t.elapsed().as_secs_f64();
    let part = Decomposition::part(&own, &own_memory, &ghosts, &config.soil_bodies)?;
    let parts: Vec<&[f64]> = std::iter::once(own_springs.as_slice())
        .chain(ghost_springs.iter().map(Vec::as_slice))
        .collect();
    let history = solver::join_term_histories(&parts, solver.term_ids().len())?;
    let stepped = part.step(&config, &history)?;
    let records = force_records(
        &stepped.state,
        stepped.solver.forces(),
        &stepped.water_owned,
        &part.soil_owned,
    );
    let ghost_count = ghosts.len() / RECORD_NUMBERS;
    let sent: usize = outgoing.iter().map(Vec::len).sum::<usize>() / RECORD_NUMBERS;
    let summary = [
        own.water.len() as f64,
        own.soil.len() as f64,
        ghost_count as f64,
        sent as f64,
        exchange_seconds,
        ghost_springs.iter().map(Vec::len).sum::<usize>() as f64,
    ];
    let summaries = gather_on_root(&world, &summary);
    let gathered = gather_on_root(&world, &records);

    // Rank 0: one process's step, and the comparison.
    let mut verdict = [0u8];
    if let (Some(summaries), Some(gathered)) = (summaries, gathered) {
        solver.step(&mut whole)?;
        let (worst, count) = compare(&gathered, &whole, solver.forces());
        println!(
            "loam-mpi-check: {} on {size} ranks after {steps} steps: {} water, {} grains; interaction range {:.4} m, ghosts within {GHOST_RANGES} ranges",
            built.name,
            whole.water.len(),
            whole.soil.len(),
            range
        );
        for (r, s) in summaries.chunks_exact(6).enumerate() {
            println!(
                "  rank {r}: {} water, {} grains owned; {} ghosts received ({} bytes, {} more with their springs), {} sent; exchanges {:.2e} s",
                s[0],
                s[1],
                s[2],
                s[2] as usize * RECORD_NUMBERS * 8,
                s[5] as usize * 8,
                s[3],
                s[4]
            );
        }
        let all = count == whole.water.len() + whole.soil.len();
        let ok = all && worst.iter().all(|&w| w < 1e-12);
        println!(
            "  forces on {count} owned particles against one process: water {:.1e}, grains {:.1e}, torques {:.1e} of the largest: {}",
            worst[0],
            worst[1],
            worst[2],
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
        bail!("rank {rank}: the ranks' forces do not match one process's")
    }
}
