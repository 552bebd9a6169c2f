//! What ranks exchange over MPI (feature `mpi`, issue 16 in progress): the ghosts a rank's
//! part needs, as the particle records of `solver::decomposition`, and the owned particles'
//! results gathered on rank 0. Sent as f64 numbers: a record is
//! [`solver::decomposition::RECORD_NUMBERS`] of them. [`MpiRanks`] is the
//! [`solver::distributed::Collective`] a [`solver::distributed::RankRun`] runs over.

use mpi::Count;
use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use solver::SolverError;
use solver::distributed::Collective;

/// The ranks of `MPI_COMM_WORLD` as a [`Collective`] (MPI must be initialized, and stay so
/// while it is used). It holds no handle: each operation takes the world communicator anew.
#[derive(Debug, Clone, Copy)]
pub struct MpiRanks {
    rank: usize,
    size: usize,
}

impl MpiRanks {
    /// This process's place in `MPI_COMM_WORLD`.
    pub fn world() -> Self {
        let world = SimpleCommunicator::world();
        MpiRanks {
            rank: world.rank() as usize,
            size: world.size() as usize,
        }
    }
}

impl Collective for MpiRanks {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn exchange(&self, outgoing: Vec<Vec<f64>>) -> Result<Vec<Vec<f64>>, SolverError> {
        if outgoing.len() != self.size {
            return Err(SolverError::Ranks(format!(
                "{} messages for {} ranks",
                outgoing.len(),
                self.size
            )));
        }
        Ok(exchange(&SimpleCommunicator::world(), &outgoing))
    }

    /// `MPI_Allreduce` with `MPI_MIN`.
    fn min(&self, value: f64) -> Result<f64, SolverError> {
        let mut global = f64::INFINITY;
        SimpleCommunicator::world().all_reduce_into(&value, &mut global, SystemOperation::min());
        Ok(global)
    }

    /// Prints `why` and ends every rank (`MPI_Abort`): a rank waiting in a collective cannot
    /// be told otherwise.
    fn abort(&self, why: &str) {
        eprintln!("error: rank {}: {why}", self.rank);
        SimpleCommunicator::world().abort(1)
    }
}

/// The offsets of consecutive blocks of `counts` numbers.
fn offsets(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |at, &n| {
            let start = *at;
            *at += n;
            Some(start)
        })
        .collect()
}

/// Sends `outgoing[q]` to each rank `q` (nothing to itself) and returns what each rank sent
/// this one, by rank: one count exchange (`MPI_Alltoall`), then the numbers
/// (`MPI_Alltoallv`).
pub fn exchange(world: &SimpleCommunicator, outgoing: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let size = world.size() as usize;
    assert_eq!(outgoing.len(), size, "one message per rank");
    let send_counts: Vec<Count> = outgoing.iter().map(|m| m.len() as Count).collect();
    let mut receive_counts = vec![0 as Count; size];
    world.all_to_all_into(&send_counts[..], &mut receive_counts[..]);
    let send: Vec<f64> = outgoing.concat();
    let mut received = vec![0.0; receive_counts.iter().map(|&n| n as usize).sum()];
    let (send_at, receive_at) = (offsets(&send_counts), offsets(&receive_counts));
    {
        let out = Partition::new(&send[..], &send_counts[..], &send_at[..]);
        let mut into = PartitionMut::new(&mut received[..], &receive_counts[..], &receive_at[..]);
        world.all_to_all_varcount_into(&out, &mut into);
    }
    receive_at
        .iter()
        .zip(&receive_counts)
        .map(|(&at, &n)| received[at as usize..(at + n) as usize].to_vec())
        .collect()
}

/// Every rank's `numbers`, concatenated in rank order on rank 0 (`None` on the others).
pub fn gather_on_root(world: &SimpleCommunicator, numbers: &[f64]) -> Option<Vec<f64>> {
    let root = world.process_at_rank(0);
    let count = numbers.len() as Count;
    if world.rank() == 0 {
        let mut counts = vec![0 as Count; world.size() as usize];
        root.gather_into_root(&count, &mut counts[..]);
        let mut all = vec![0.0; counts.iter().map(|&n| n as usize).sum()];
        let at = offsets(&counts);
        {
            let mut into = PartitionMut::new(&mut all[..], &counts[..], &at[..]);
            root.gather_varcount_into_root(numbers, &mut into);
        }
        Some(all)
    } else {
        root.gather_into(&count);
        root.gather_varcount_into(numbers);
        None
    }
}
