//! A run over several ranks, as threads of one process (`solver::distributed`, issue 16): each
//! rank steps its own particles with the ghosts it received, hands every particle on to its
//! owner after the step (with its springs and wetness memory), and takes the step that is the
//! smallest over the ranks of the bounds over their own particles. Against one process's run
//! of the same scene: the same particles, the same number of steps and simulated time, and
//! positions and velocities that differ only by the order of summation.

use loam::SceneSource;
use loam_base::{Real, State, Vec3};
use scene::Overrides;
use solver::decomposition::Decomposition;
use solver::distributed::{Collective, Gathered, RankRun, ThreadRanks};
use solver::{Solver, SolverConfig};
use std::collections::HashMap;
use std::sync::Arc;

/// The scene's start and its configuration, with the adaptive step (`fixed_dt` removed) when
/// `adaptive`.
fn scene(name: &str, adaptive: bool, scale: Option<Real>) -> (State, SolverConfig) {
    let (_, built) = SceneSource::resolve(Some(name))
        .unwrap()
        .build(Overrides {
            scale,
            ..Overrides::default()
        })
        .unwrap();
    let mut config = built.config.clone();
    if adaptive {
        config.settings.fixed_dt = None;
    }
    (built.state.clone(), config)
}

/// `steps` steps over `ranks` thread-ranks; rank 0's gathered state and each step's dt.
fn over_ranks(start: &State, config: &SolverConfig, ranks: usize, steps: usize) -> (Gathered, Vec<Real>) {
    let decomposition = Decomposition::by_count(start, ranks).unwrap();
    let runs: Vec<_> = ThreadRanks::new(ranks)
        .into_iter()
        .map(|c| {
            let collective: Arc<dyn Collective> = Arc::new(c);
            RankRun::start(collective, config, start, decomposition.clone()).unwrap()
        })
        .collect();
    let results: Vec<(Option<Gathered>, Vec<Real>)> = std::thread::scope(|s| {
        let handles: Vec<_> = runs
            .into_iter()
            .map(|mut run| {
                s.spawn(move || {
                    let dts: Vec<Real> = (0..steps).map(|_| run.step().unwrap().dt).collect();
                    (run.gather().unwrap(), dts)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (_, dts) in &results[1..] {
        assert_eq!(dts, &results[0].1, "every rank takes the same steps");
    }
    let (gathered, dts) = results.into_iter().next().unwrap();
    (gathered.expect("rank 0 gathers"), dts)
}

/// The largest distance between the same particle (by id) in `a` and `b`, over `spacing`,
/// and the largest velocity difference over the largest speed in `a`.
fn differences(a: &State, b: &State, spacing: Real) -> (Real, Real) {
    let (mut dx, mut dv, mut top): (Real, Real, Real) = (0.0, 0.0, Real::MIN_POSITIVE);
    for (sa, sb) in [(&a.water, &b.water), (&a.soil, &b.soil)] {
        assert_eq!(sa.len(), sb.len(), "the same particles");
        let at: HashMap<u32, usize> = sb.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        for i in 0..sa.len() {
            let j = at[&sa.id[i]];
            dx = dx.max((sa.position[i] - sb.position[j]).norm());
            dv = dv.max((sa.velocity[i] - sb.velocity[j]).norm());
            top = top.max(sa.velocity[i].norm());
        }
    }
    (dx / spacing, dv / top)
}

/// The largest difference of a gathered field (`ours`, by `our_ids`) from one process's
/// (`theirs`, by `their_ids`), over the largest value; both empty, or one empty, is an error.
fn field_difference(ours: &[Real], our_ids: &[u32], theirs: &[Real], their_ids: &[u32]) -> Real {
    assert_eq!(
        ours.len(),
        theirs.len(),
        "the frame has the field where one process has it"
    );
    let at: HashMap<u32, usize> = their_ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let scale = theirs.iter().fold(Real::MIN_POSITIVE, |a, v| a.max(v.abs()));
    ours.iter()
        .zip(our_ids)
        .map(|(v, id)| (v - theirs[at[id]]).abs() / scale)
        .fold(0.0, Real::max)
}

/// Total momentum of the water and the grains, kg m/s.
fn momentum(state: &State) -> Vec3 {
    [&state.water, &state.soil]
        .iter()
        .flat_map(|s| s.velocity.iter().zip(&s.mass).map(|(v, m)| v * *m))
        .sum()
}

/// Runs the scene `name` (a bundled scene's name or a file) at `scale` in one process to
/// `end` (s) and over 1, 2 and 4 ranks for as many steps; positions must agree to
/// `tolerance` of a particle spacing.
fn matches_one_process(name: &str, adaptive: bool, scale: Option<Real>, end: Real, tolerance: Real) {
    let (start, config) = scene(name, adaptive, scale);
    let spacing = 2.0
        * start
            .water
            .radius
            .iter()
            .chain(&start.soil.radius)
            .fold(0.0, |a: Real, &r| a.max(r));
    let mut whole = start.clone();
    let mut solver = Solver::new(&config, &mut whole).unwrap();
    let mut one = Vec::new();
    while whole.time < end {
        one.push(solver.step(&mut whole).unwrap().dt);
    }
    let steps = one.len();
    for ranks in [1, 2, 4] {
        let (frame, dts) = over_ranks(&start, &config, ranks, steps);
        let gathered = &frame.state;
        let density = field_difference(
            &frame.fluid.density,
            &gathered.water.id,
            &solver.fluid_fields().density,
            &whole.water.id,
        );
        let saturation = field_difference(
            &frame.coupling.soil_saturation,
            &gathered.soil.id,
            &solver.coupling_fields().soil_saturation,
            &whole.soil.id,
        );
        assert!(
            density < 1e-9 && saturation < 1e-9,
            "{name}, {ranks} ranks: the frame's fields are off: density {density:e}, saturation {saturation:e}"
        );
        let worst_dt = one
            .iter()
            .zip(&dts)
            .map(|(a, b)| ((a - b) / a).abs())
            .fold(0.0, Real::max);
        assert!(worst_dt < 1e-9, "{name}, {ranks} ranks: steps differ by {worst_dt:e}");
        assert!((gathered.time - whole.time).abs() < 1e-12 * whole.time.max(1.0));
        let (dx, dv) = differences(gathered, &whole, spacing);
        let dp = (momentum(gathered) - momentum(&whole)).norm();
        eprintln!(
            "{name} over {ranks} ranks, {steps} steps to t = {:.4} s: positions {dx:.1e} of a spacing, velocities {dv:.1e} of the top speed, momentum {dp:.1e} kg m/s",
            whole.time
        );
        assert!(
            dx < tolerance,
            "{name}, {ranks} ranks: positions {dx:e} of a spacing off"
        );
        assert!(dv < 1e3 * tolerance, "{name}, {ranks} ranks: velocities {dv:e} off");
    }
}

#[test]
fn a_mixture_over_ranks_follows_one_process() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/decomposition-mixture.toml");
    matches_one_process(path, true, None, 0.01, 1e-6);
}

#[test]
fn the_clay_funnel_over_ranks_follows_one_process() {
    matches_one_process("soil-pouring-clay", false, None, 0.02, 1e-6);
}

#[test]
fn the_wcsph_dam_break_over_ranks_follows_one_process() {
    matches_one_process("dam-break-wcsph", false, Some(0.125), 0.02, 1e-6);
}

#[test]
fn the_dfsph_dam_break_over_ranks_follows_one_process() {
    // At 0.02 s (10 steps): at 1/8 size, by 0.08 s the difference in summation order has grown to 1e-6 of
    // the density even over one rank (the solves' convergence test is a threshold).
    matches_one_process("dam-break", false, None, 0.02, 1e-6);
}

#[test]
fn what_does_not_fit_a_run_over_ranks_is_refused_with_the_reason() {
    let collective: Arc<dyn Collective> = Arc::new(ThreadRanks::new(1).remove(0));
    let (start, config) = scene("soil-pouring-clay", false, Some(0.125));
    let e = RankRun::start(collective, &config, &start, Decomposition::by_count(&start, 2).unwrap())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("2 regions for 1 ranks"), "{e}");
    // A history that is not the solver's terms' is refused, and nothing is stepped.
    let mut state = start.clone();
    let mut solver = Solver::new(&config, &mut state).unwrap();
    let e = solver.replace_particles(&state, &config.soil_bodies, &[5.0, 1.0], Vec::new(), &[]);
    assert!(e.is_err());
}

#[test]
fn a_rank_that_stops_stops_the_others_with_its_message() {
    let ranks = ThreadRanks::new(3);
    std::thread::scope(|s| {
        let handles: Vec<_> = ranks
            .iter()
            .map(|r| {
                s.spawn(move || {
                    if r.rank() == 1 {
                        r.abort("watchdog `escaped`: water particle 7");
                        return Err("stopped".to_owned());
                    }
                    r.exchange(vec![vec![1.0]; 3]).map(|_| ()).map_err(|e| e.to_string())
                })
            })
            .collect();
        for (k, h) in handles.into_iter().enumerate() {
            let e = h.join().unwrap().unwrap_err();
            assert!(
                k == 1 || e.contains("rank 1: watchdog `escaped`: water particle 7"),
                "{e}"
            );
        }
    });
}

/// `name` at `scale` with its emitters, in one process (`SceneRunner`) and over 2 and 4
/// thread-ranks and over 1 (`RankedRunner`: each slot decided by its owner) to `end` (s): the same
/// steps, particles (emitted ones included) and positions to `tolerance` of a spacing.
fn with_emitters_matches_one_process(name: &str, scale: Option<Real>, end: Real, tolerance: Real) {
    let (_, built) = SceneSource::resolve(Some(name))
        .unwrap()
        .build(Overrides {
            scale,
            ..Overrides::default()
        })
        .unwrap();
    assert!(!built.emitters.is_empty(), "{name} has emitters");
    let spacing = 2.0 * built.particle_radius;
    let mut one = scene::SceneRunner::new(built.clone()).unwrap();
    one.advance_to(end).unwrap();
    let (whole, steps) = (one.state.clone(), one.solver.stats().steps as usize);
    assert!(whole.water.len() > built.state.water.len(), "the emitters added water");
    for ranks in [1, 2, 4] {
        let results: Vec<(Option<Gathered>, usize, u64)> = std::thread::scope(|s| {
            let handles: Vec<_> = ThreadRanks::new(ranks)
                .into_iter()
                .map(|c| {
                    let built = &built;
                    s.spawn(move || {
                        let mut runner = scene::run::RankedRunner::new(built, Arc::new(c)).unwrap();
                        let steps = runner.advance_to(end).unwrap();
                        (runner.run.gather().unwrap(), steps, runner.emission_blocked)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let (frame, ranked_steps, blocked) = (results[0].0.clone().unwrap(), results[0].1, results[0].2);
        assert_eq!(ranked_steps, steps, "{name}, {ranks} ranks: steps");
        assert_eq!(
            blocked,
            one.solver.stats().emission_blocked,
            "{name}, {ranks} ranks: blocked slots"
        );
        let density = field_difference(
            &frame.fluid.density,
            &frame.state.water.id,
            &one.solver.fluid_fields().density,
            &whole.water.id,
        );
        let (dx, dv) = differences(&frame.state, &whole, spacing);
        eprintln!(
            "{name} over {ranks} ranks, {steps} steps to t = {:.4} s, {} water ({} emitted), {} grains: positions {dx:.1e} of a spacing, velocities {dv:.1e}, densities {density:.1e}",
            whole.time,
            whole.water.len(),
            whole.water.len() - built.state.water.len(),
            whole.soil.len()
        );
        assert!(
            dx < tolerance && density < 1e-9,
            "{name}, {ranks} ranks: positions {dx:e}, densities {density:e}"
        );
    }
}

#[test]
fn the_seepage_dam_with_its_emitter_over_ranks_follows_one_process() {
    with_emitters_matches_one_process("dam-seepage-erosion", None, 0.02, 1e-6);
}

/// Each rank of a run of `name` over `ranks` thread-ranks: `f(rank's runner)`, on its thread.
fn on_ranks<T: Send>(
    built: &scene::BuiltScene,
    ranks: usize,
    f: impl Fn(&mut scene::run::RankedRunner) -> T + Sync,
) -> Vec<T> {
    std::thread::scope(|s| {
        let handles: Vec<_> = ThreadRanks::new(ranks)
            .into_iter()
            .map(|c| {
                let f = &f;
                s.spawn(move || f(&mut scene::run::RankedRunner::new(built, Arc::new(c)).unwrap()))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

/// A run over ranks taken from each rank's checkpoint goes on bit for bit as the run it was
/// taken from: DFSPH's warm start, the contact springs, the wetness memory, the emitter's clock
/// and the cuts of the last rebalance travel with it. Another number of ranks is refused,
/// saying so.
#[test]
fn a_run_over_ranks_resumes_from_its_checkpoints_bit_for_bit() {
    let (_, built) = SceneSource::resolve(Some("dam-seepage-erosion"))
        .unwrap()
        .build(Overrides::default())
        .unwrap();
    // Across reorder steps (every 25 steps, about 0.023 s here), where the ranks may be cut
    // anew: the checkpoint carries the cuts.
    let (t1, t2) = (0.03, 0.06);
    // Cut anew every 5 steps at any imbalance: the checkpoint must carry the cuts.
    let often = |r: &mut scene::run::RankedRunner| {
        r.run.set_rebalance(Some(solver::distributed::Rebalance {
            every: 5,
            threshold: 1.0,
            weights: Some(scene::run::REBALANCE_WEIGHTS),
        }))
    };
    let straight = on_ranks(&built, 2, |r| {
        often(r);
        r.advance_to(t1).unwrap();
        let snapshot = r.snapshot();
        r.advance_to(t2).unwrap();
        assert!(r.run.rebalances().0 > 5, "the ranks were cut anew");
        (snapshot, r.run.gather().unwrap())
    });
    let snapshots: Vec<Vec<Real>> = straight.iter().map(|(s, _)| s.clone()).collect();
    let resumed = on_ranks(&built, 2, |r| {
        often(r);
        let rank = r.run.collective().rank();
        r.restore(&snapshots[rank]).unwrap();
        r.advance_to(t2).unwrap();
        r.run.gather().unwrap()
    });
    let (a, b) = (straight[0].1.as_ref().unwrap(), resumed[0].as_ref().unwrap());
    assert!(a.state.water.len() > built.state.water.len(), "the emitter added water");
    assert_eq!(a.state.water, b.state.water);
    assert_eq!(a.state.soil, b.state.soil);
    assert_eq!(a.fluid, b.fluid);
    let refused = on_ranks(&built, 4, |r| r.restore(&snapshots[0]).err().map(|e| e.to_string()));
    let e = refused[0].clone().unwrap();
    assert!(e.contains("over 2 ranks") && e.contains("as many ranks"), "{e}");
}

/// Cut anew while it runs (every other step, at any imbalance), the run still follows one
/// process's: each particle moves to its new owner with its memory at the next handoff.
#[test]
fn a_run_rebalanced_while_it_runs_follows_one_process() {
    let (_, built) = SceneSource::resolve(Some(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/decomposition-mixture.toml"
    )))
    .unwrap()
    .build(Overrides::default())
    .unwrap();
    let mut one = scene::SceneRunner::new(built.clone()).unwrap();
    one.advance_to(0.005).unwrap();
    let results = on_ranks(&built, 4, |r| {
        r.run.set_rebalance(Some(solver::distributed::Rebalance {
            every: 2,
            threshold: 1.0,
            weights: None,
        }));
        r.advance_to(0.005).unwrap();
        (r.run.gather().unwrap(), r.run.rebalances())
    });
    let (frame, (rebalances, imbalance)) = (results[0].0.clone().unwrap(), results[0].1);
    let (dx, _) = differences(&frame.state, &one.state, 2.0 * built.particle_radius);
    eprintln!(
        "mixture over 4 ranks, rebalanced {rebalances} times (last imbalance {imbalance:.3}): positions {dx:.1e} of a spacing"
    );
    assert!(rebalances >= 10, "{rebalances} rebalances");
    assert!(dx < 1e-6, "positions {dx:e} of a spacing off");
}
