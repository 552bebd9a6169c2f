//! What the ranks of a run do together ([`Collective`]), over threads of one process
//! ([`ThreadRanks`]), and what goes through it ([`Communication`]).

use crate::SolverError;
use loam_base::Real;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

/// What the ranks of a run do together. Every rank calls the same operations in the same
/// order; an error means the run over ranks cannot go on.
pub trait Collective: Send + Sync {
    /// This rank, `0..size`.
    fn rank(&self) -> usize;
    /// The number of ranks.
    fn size(&self) -> usize;
    /// Sends `outgoing[q]` to each rank `q` (itself included) and returns what each rank sent
    /// this one, by rank.
    fn exchange(&self, outgoing: Vec<Vec<Real>>) -> Result<Vec<Vec<Real>>, SolverError>;
    /// The smallest `value` over the ranks (the same on every rank).
    fn min(&self, value: Real) -> Result<Real, SolverError> {
        let all = self.exchange(vec![vec![value]; self.size()])?;
        Ok(all.iter().flatten().copied().fold(Real::INFINITY, Real::min))
    }
    /// Tells the other ranks that this one stopped, and why: their next operation fails with
    /// that message (over MPI the job is aborted).
    fn abort(&self, why: &str);
}

/// Ranks as threads of one process ([`ThreadRanks::new`]): the same [`RankRun`] as over MPI,
/// without MPI.
pub struct ThreadRanks {
    rank: usize,
    hub: Arc<Hub>,
}

struct Hub {
    size: usize,
    inner: Mutex<HubState>,
    turn: Condvar,
}

#[derive(Default)]
struct HubState {
    /// Completed exchanges.
    round: u64,
    /// Ranks that posted in the current exchange.
    arrived: usize,
    /// What each rank posted, by destination.
    posted: Vec<Vec<Vec<Real>>>,
    /// What each rank receives from the last completed exchange, by source.
    delivered: Vec<Option<Vec<Vec<Real>>>>,
    /// The message of a rank that stopped.
    aborted: Option<String>,
}

impl ThreadRanks {
    /// `size` ranks (at least 1), one for each thread of a run.
    pub fn new(size: usize) -> Vec<ThreadRanks> {
        let size = size.max(1);
        let hub = Arc::new(Hub {
            size,
            inner: Mutex::new(HubState {
                posted: vec![Vec::new(); size],
                delivered: vec![None; size],
                ..HubState::default()
            }),
            turn: Condvar::new(),
        });
        (0..size).map(|rank| ThreadRanks { rank, hub: hub.clone() }).collect()
    }
}

impl Collective for ThreadRanks {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.hub.size
    }

    fn exchange(&self, outgoing: Vec<Vec<Real>>) -> Result<Vec<Vec<Real>>, SolverError> {
        let size = self.hub.size;
        if outgoing.len() != size {
            return Err(SolverError::Ranks(format!(
                "{} messages for {size} ranks",
                outgoing.len()
            )));
        }
        let stopped = |why: &String| SolverError::Ranks(format!("another rank stopped: {why}"));
        let mut s = self.hub.inner.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(why) = &s.aborted {
            return Err(stopped(why));
        }
        s.posted[self.rank] = outgoing;
        s.arrived += 1;
        let round = s.round;
        if s.arrived == size {
            // The last to post delivers: what `from` posted for `to` goes to `to`.
            let mut posted = std::mem::take(&mut s.posted);
            for to in 0..size {
                let mail = posted.iter_mut().map(|m| std::mem::take(&mut m[to])).collect();
                s.delivered[to] = Some(mail);
            }
            s.posted = vec![Vec::new(); size];
            s.arrived = 0;
            s.round += 1;
            self.hub.turn.notify_all();
        } else {
            while s.round == round && s.aborted.is_none() {
                s = self.hub.turn.wait(s).unwrap_or_else(|p| p.into_inner());
            }
            if s.round == round
                && let Some(why) = &s.aborted
            {
                return Err(stopped(why));
            }
        }
        s.delivered[self.rank]
            .take()
            .ok_or_else(|| SolverError::Ranks("an exchange delivered nothing".into()))
    }

    fn abort(&self, why: &str) {
        let mut s = self.hub.inner.lock().unwrap_or_else(|p| p.into_inner());
        s.aborted.get_or_insert_with(|| format!("rank {}: {why}", self.rank));
        self.hub.turn.notify_all();
    }
}

/// A [`Collective`] that counts what goes through it: the wall time in its operations (the
/// communication, with the waiting for the slowest rank) and the numbers this rank sent to
/// others.
pub(super) struct Clocked {
    pub(super) inner: Arc<dyn Collective>,
    pub(super) nanoseconds: AtomicU64,
    pub(super) numbers_sent: AtomicU64,
}

impl Clocked {
    fn time<T>(&self, op: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = op();
        self.nanoseconds
            .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        out
    }
}

impl Collective for Clocked {
    fn rank(&self) -> usize {
        self.inner.rank()
    }

    fn size(&self) -> usize {
        self.inner.size()
    }

    fn exchange(&self, outgoing: Vec<Vec<Real>>) -> Result<Vec<Vec<Real>>, SolverError> {
        let rank = self.inner.rank();
        let sent: usize = outgoing
            .iter()
            .enumerate()
            .filter(|(q, _)| *q != rank)
            .map(|(_, m)| m.len())
            .sum();
        self.numbers_sent.fetch_add(sent as u64, Ordering::Relaxed);
        self.time(|| self.inner.exchange(outgoing))
    }

    fn min(&self, value: Real) -> Result<Real, SolverError> {
        self.numbers_sent
            .fetch_add((self.inner.size() - 1) as u64, Ordering::Relaxed);
        self.time(|| self.inner.min(value))
    }

    fn abort(&self, why: &str) {
        self.inner.abort(why);
    }
}

/// What a rank's run has spent on communication so far ([`RankRun::communication`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Communication {
    /// Wall time in the ranks' operations (exchanges, reductions, and the waiting in them for
    /// the slowest rank), s.
    pub seconds: f64,
    /// Bytes this rank sent to the others (8 a number).
    pub bytes_sent: u64,
}
