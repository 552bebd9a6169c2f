//! A run split over ranks in one process (`solver::decomposition`, issue 16): each rank steps
//! its part — its own particles and, as ghosts, the others' within [`GHOST_RANGES`] times
//! the interaction range — and the forces on its own particles must be the whole state's, for
//! every term of `tests/scenes/decomposition-mixture.toml` (WCSPH with Akinci walls, DEM
//! contacts, capillary bridges, seepage drag, buoyancy, adhesion), long enough that the
//! ghosts are a part of the other ranks' particles, with contacts, bridges and water–grain pairs across the cuts: at the
//! first step, and after 150 steps, when the contacts carry springs (tangential and rolling)
//! and the grains a wetness memory. Each part gets the springs its own grains head and, as
//! their owners would send them, its ghosts' (`Solver::term_history_of`, joined); the memory
//! goes with the grain (checked: a part without the springs gets its grains' forces 0.29 of
//! the largest off, without its ghosts' springs 0.04, without the memory 0.18).

use loam::SceneSource;
use loam_base::{Forces, Real, State, Vec3};
use scene::Overrides;
use solver::Solver;
use solver::decomposition::{Decomposition, GHOST_RANGES};
use std::collections::HashMap;

/// Moves every particle by up to a tenth of its radius and gives it a velocity (up to 5 cm/s)
/// and a spin, from a fixed sequence: contacts overlap and the drag has a slip to act on.
fn shake(state: &mut State) {
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as Real / (1u64 << 53) as Real) * 2.0 - 1.0
    };
    for group in [&mut state.water, &mut state.soil] {
        for i in 0..group.len() {
            let r = group.radius[i];
            group.position[i] += Vec3::new(next(), next(), next()) * 0.1 * r;
            group.velocity[i] = Vec3::new(next(), next(), next()) * 0.05;
        }
    }
    for w in &mut state.soil.angular_velocity {
        *w = Vec3::new(next(), next(), next()) * 5.0;
    }
}

/// The largest difference between `local` and `whole` over `pairs` (local, global) against
/// the largest magnitude in `whole`.
fn relative_difference(local: &[Vec3], whole: &[Vec3], pairs: &[(usize, usize)]) -> Real {
    let scale = whole.iter().map(|f| f.norm()).fold(0.0, Real::max);
    let worst = pairs
        .iter()
        .map(|&(k, i)| (local[k] - whole[i]).norm())
        .fold(0.0, Real::max);
    worst / scale
}

/// Pairs of particles within `range` of each other that two different ranks own.
fn crossing(a: &[Vec3], b: &[Vec3], range: impl Fn(usize, usize) -> Real, d: &Decomposition) -> usize {
    let mut count = 0;
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            if (x - y).norm() < range(i, j) && d.owner(x) != d.owner(y) {
                count += 1;
            }
        }
    }
    count
}

/// What the whole run does at one step: the state before it, the contact springs and wetness
/// memory it started from, the forces it computed and the state after it.
struct WholeStep {
    before: State,
    history: Vec<Real>,
    memory: Vec<Real>,
    forces: Forces,
    after: State,
}

impl WholeStep {
    fn take(solver: &mut Solver, state: &mut State) -> Self {
        let (before, history, memory) = (
            state.clone(),
            solver.term_history().unwrap(),
            solver.saturation_memory().to_vec(),
        );
        solver.step(state).unwrap();
        WholeStep {
            before,
            history,
            memory,
            forces: solver.forces().clone(),
            after: state.clone(),
        }
    }
}

/// Each rank of `ranks` steps its part of `whole.before` once, with the whole run's springs
/// and each grain's memory; the forces on its own particles must be the whole run's.
fn each_rank_matches(whole: &WholeStep, config: &solver::SolverConfig, range: Real, ranks: usize, when: &str) {
    let start = &whole.before;
    assert!(
        start.soil.id.iter().enumerate().all(|(i, &id)| id as usize == i),
        "grain ids are their indices"
    );
    // The solver reorders the water: find each particle's force by its id.
    let water_at: HashMap<u32, usize> = whole
        .after
        .water
        .id
        .iter()
        .enumerate()
        .map(|(i, &id)| (id, i))
        .collect();
    let d = Decomposition::by_count(start, ranks).unwrap();
    let (w, s) = (&start.water, &start.soil);
    let grain_pairs = crossing(&s.position, &s.position, |i, j| s.radius[i] + s.radius[j], &d);
    let bridge_pairs = crossing(&s.position, &s.position, |_, _| range, &d);
    let coupled_pairs = crossing(&w.position, &s.position, |_, _| range, &d);
    eprintln!(
        "{when}, {ranks} ranks: {grain_pairs} contacts, {bridge_pairs} grain pairs in range, {coupled_pairs} water–grain pairs across the cuts"
    );
    assert!(grain_pairs > 0 && bridge_pairs > grain_pairs && coupled_pairs > 0);
    // The whole run's springs, to split by grain as each grain's owner would send them.
    let mut springs = Solver::new(config, &mut start.clone()).unwrap();
    springs.restore_term_history(&whole.history).unwrap();
    let terms = springs.term_ids().len();
    let mut owned = (0, 0);
    for rank in 0..ranks {
        // What the rank starts from, and the ghosts the others send it.
        let (own, own_memory) = d.owned(rank, start, &whole.memory);
        let ghosts = d.ghost_records(rank, start, &whole.memory, GHOST_RANGES * range);
        let part = Decomposition::part(&own, &own_memory, &ghosts, &config.soil_bodies).unwrap();
        // Its own grains' springs, and its ghosts' from their owners.
        let ghost_ids: std::collections::HashSet<u32> = (0..part.state.soil.len())
            .filter(|&k| !part.soil_owned[k])
            .map(|k| part.state.soil.id[k])
            .collect();
        let own_rows = springs
            .term_history_of(&|id| d.owner(&start.soil.position[id as usize]) == rank)
            .unwrap();
        let ghost_rows = springs.term_history_of(&|id| ghost_ids.contains(&id)).unwrap();
        let history = solver::join_term_histories(&[&own_rows, &ghost_rows], terms).unwrap();
        let stepped = part.step(config, &history).unwrap();
        let (f, state) = (stepped.solver.forces(), &stepped.state);
        let water_pairs: Vec<(usize, usize)> = (0..state.water.len())
            .filter(|&k| stepped.water_owned[k])
            .map(|k| (k, water_at[&state.water.id[k]]))
            .collect();
        let soil_pairs: Vec<(usize, usize)> = (0..state.soil.len())
            .filter(|&k| part.soil_owned[k])
            .map(|k| (k, state.soil.id[k] as usize))
            .collect();
        owned.0 += water_pairs.len();
        owned.1 += soil_pairs.len();
        let ghosts = part.water_owned.iter().chain(&part.soil_owned).filter(|o| !**o).count();
        let others = start.water.len() + start.soil.len() - water_pairs.len() - soil_pairs.len();
        assert!(
            4 * ghosts < 3 * others,
            "rank {rank} of {ranks}: {ghosts} ghosts of {others} particles: the test would not test the halo"
        );
        let dw = relative_difference(&f.water, &whole.forces.water, &water_pairs);
        let ds = relative_difference(&f.soil, &whole.forces.soil, &soil_pairs);
        let dt = relative_difference(&f.soil_torque, &whole.forces.soil_torque, &soil_pairs);
        eprintln!(
            "  rank {rank}: {} water and {} grains owned, {ghosts} ghosts; forces on water {dw:.1e}, on grains {ds:.1e}, torques {dt:.1e} of the largest from one process",
            water_pairs.len(),
            soil_pairs.len(),
        );
        assert!(
            dw < 1e-12 && ds < 1e-12 && dt < 1e-12,
            "{when}, rank {rank} of {ranks}: {dw:.1e}, {ds:.1e}, {dt:.1e}"
        );
    }
    assert_eq!(
        owned,
        (start.water.len(), start.soil.len()),
        "every particle owned once"
    );
}

#[test]
fn each_rank_computes_one_process_forces_on_its_own_particles() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/decomposition-mixture.toml");
    let source = SceneSource::resolve(Some(path)).unwrap();
    let (_, built) = source.build(Overrides::default()).unwrap();
    let config = built.config.clone();
    assert!(
        config.settings.fixed_dt.is_some(),
        "the ranks' steps are the scene's fixed step"
    );
    let mut state = built.state.clone();
    shake(&mut state);
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let range = solver.interaction_range(&state);

    let first = WholeStep::take(&mut solver, &mut state);
    assert!(first.history.is_empty());
    for ranks in [2, 4] {
        each_rank_matches(&first, &config, range, ranks, "first step");
    }
    for _ in 0..150 {
        solver.step(&mut state).unwrap();
    }
    let later = WholeStep::take(&mut solver, &mut state);
    let springs = later.history.len();
    assert!(
        springs > 1000 && later.memory.iter().any(|&m| m > 0.0),
        "{springs} numbers of history"
    );
    for ranks in [2, 4] {
        each_rank_matches(&later, &config, range, ranks, "step 152, with springs");
    }
}
