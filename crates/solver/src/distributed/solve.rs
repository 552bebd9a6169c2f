//! A solver's link to the other ranks ([`RankLink`]) and a pressure solve's, for one step
//! ([`RankSolve`]).

use super::{Collective, is_ghost_on};
use crate::SolverError;
use crate::decomposition::Decomposition;
use loam_base::{ParticleSet, Real, SolveRanks, Vec3};
use std::sync::Arc;

/// A solver's place in a run over ranks ([`Solver::join_ranks`]).
#[derive(Clone)]
pub(crate) struct RankLink {
    pub(crate) collective: Arc<dyn Collective>,
    pub(crate) decomposition: Arc<Decomposition>,
    /// How far from its region a rank holds ghosts, m.
    pub(crate) ghost_range: Real,
}

impl RankLink {
    /// Whether a particle at `x` that `owner` owns is a ghost of rank `q`.
    pub(crate) fn is_ghost_on(&self, x: &Vec3, q: usize, owner: usize) -> bool {
        is_ghost_on(&self.decomposition, self.ghost_range, x, q, owner)
    }

    /// Whether this rank owns a particle at `x`.
    pub(crate) fn owns(&self, x: &Vec3) -> bool {
        self.decomposition.owner(x) == self.collective.rank()
    }

    /// The smallest of `local` (s; ∞ for none) over the ranks, and whether it is this rank's.
    pub(crate) fn smallest(&self, local: Real) -> Result<(Real, bool), SolverError> {
        let global = self.collective.min(local)?;
        Ok((global, local <= global))
    }
}

/// A pressure solve's link to the other ranks for one step ([`SolveRanks`]): which water
/// particles of the part are this rank's, and, per rank, which of its own it sends there as
/// ghosts and which of its ghosts that rank owns, each in ascending id — the same lists on both
/// sides, since both decide from the same positions ([`RankLink::is_ghost_on`], as the handoff
/// after the last step did).
pub(crate) struct RankSolve {
    link: RankLink,
    owned: Vec<bool>,
    send: Vec<Vec<usize>>,
    receive: Vec<Vec<usize>>,
}

impl std::fmt::Debug for RankSolve {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RankSolve")
            .field("rank", &self.link.collective.rank())
            .field("owned", &self.owned.iter().filter(|o| **o).count())
            .finish_non_exhaustive()
    }
}

impl RankSolve {
    /// The lists for `water` (a part's, at the start of a step).
    pub(crate) fn plan(link: &RankLink, water: &ParticleSet) -> Self {
        let (me, size) = (link.collective.rank(), link.collective.size());
        let owners: Vec<usize> = water.position.iter().map(|x| link.decomposition.owner(x)).collect();
        let mut by_id: Vec<usize> = (0..water.len()).collect();
        by_id.sort_by_key(|&i| water.id[i]);
        let (mut send, mut receive) = (vec![Vec::new(); size], vec![Vec::new(); size]);
        for i in by_id {
            if owners[i] == me {
                for (q, out) in send.iter_mut().enumerate() {
                    if link.is_ghost_on(&water.position[i], q, me) {
                        out.push(i);
                    }
                }
            } else {
                receive[owners[i]].push(i);
            }
        }
        RankSolve {
            link: link.clone(),
            owned: owners.iter().map(|&o| o == me).collect(),
            send,
            receive,
        }
    }
}

impl SolveRanks for RankSolve {
    fn owns(&self, i: usize) -> bool {
        self.owned.get(i).copied().unwrap_or(true)
    }

    fn sum(&self, values: &mut [Real]) {
        let size = self.link.collective.size();
        if let Ok(all) = self.link.collective.exchange(vec![values.to_vec(); size]) {
            // In rank order: the same sums on every rank.
            for (k, v) in values.iter_mut().enumerate() {
                *v = all.iter().map(|m| m.get(k).copied().unwrap_or(0.0)).sum();
            }
        }
    }

    fn refresh(&self, velocity: &mut [Vec3]) {
        let outgoing = self
            .send
            .iter()
            .map(|list| {
                list.iter()
                    .flat_map(|&i| velocity[i].iter().copied().collect::<Vec<_>>())
                    .collect()
            })
            .collect();
        let Ok(received) = self.link.collective.exchange(outgoing) else {
            return;
        };
        for (list, numbers) in self.receive.iter().zip(&received) {
            if numbers.len() == 3 * list.len() {
                for (&i, v) in list.iter().zip(numbers.chunks_exact(3)) {
                    velocity[i] = Vec3::new(v[0], v[1], v[2]);
                }
            }
        }
    }
}
