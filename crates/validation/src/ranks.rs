//! A validation case's scene run over several ranks (issue 16): `loam-validate --ranks N` runs
//! the paper's example scenes split over N ranks, as threads of this process
//! (`solver::distributed::ThreadRanks`, the same `RankRun` as over MPI), so that their bulk
//! measures are checked against the same gates as the run in one process.

use anyhow::{Context, Result};
use loam_base::{Real, State};
use scene::BuiltScene;
use scene::run::RankedRunner;
use solver::distributed::{Collective, ThreadRanks};
use std::sync::Arc;

/// What a run over ranks gives a case: the steps, the physics wall time (rank 0) and the
/// particles at the end (gathered).
pub(crate) struct RankedRun {
    pub(crate) steps: u64,
    pub(crate) wall: f64,
    pub(crate) state: State,
}

/// Runs `built` over `ranks` thread-ranks to `t_end` (s), gathering the particles every
/// `every` (s) and at the end for `sample` (called on rank 0's gathered state, in time order).
pub(crate) fn run_sampled(
    built: &BuiltScene,
    ranks: usize,
    t_end: Real,
    every: Real,
    mut sample: impl FnMut(&State),
) -> Result<RankedRun> {
    let mut collectives = ThreadRanks::new(ranks).into_iter();
    let root = collectives.next().context("no rank")?;
    let step_to = |runner: &mut RankedRunner, on_root: &mut dyn FnMut(&State)| -> Result<u64> {
        let mut steps = 0;
        while runner.time() < t_end - 1e-9 {
            let next = (runner.time() + every).min(t_end);
            steps += runner.advance_to(next)? as u64;
            if let Some(g) = runner.run.gather()? {
                on_root(&g.state);
            }
        }
        Ok(steps)
    };
    std::thread::scope(|s| {
        let others: Vec<_> = collectives
            .map(|c| {
                s.spawn(move || -> Result<()> {
                    let mut runner = RankedRunner::new(built, Arc::new(c) as Arc<dyn Collective>)?;
                    step_to(&mut runner, &mut |_| {})?;
                    Ok(())
                })
            })
            .collect();
        let t = std::time::Instant::now();
        let mut last = State::default();
        let result = RankedRunner::new(built, Arc::new(root) as Arc<dyn Collective>)
            .map_err(anyhow::Error::from)
            .and_then(|mut runner| {
                step_to(&mut runner, &mut |g: &State| {
                    sample(g);
                    last = g.clone();
                })
            });
        for h in others {
            h.join().map_err(|_| anyhow::anyhow!("a rank's thread panicked"))??;
        }
        Ok(RankedRun {
            steps: result?,
            wall: t.elapsed().as_secs_f64(),
            state: last,
        })
    })
}
