//! Domain decomposition for a run over several processes (issue 16, in progress): which
//! process (*rank*) owns a particle, how evenly the work is spread, which other ranks'
//! particles a rank must see as ghosts, and what a rank's part of the scene is. Sending the
//! records between processes is `loam`'s (feature `mpi`); this module does not communicate.
//!
//! * [`Decomposition::bisect`]: recursive coordinate bisection weighted by particle cost. Each
//!   cut splits a set of ranks `n` into `⌊n/2⌋` and `⌈n/2⌉` across the longest extent of the
//!   particles it holds, where the cost below the cut is that share of the cost; so the first
//!   cut is a slab across the scene's longest axis, and an elongated scene (a valley) is cut
//!   into slabs until its pieces are no longer elongated. A cut lies between two particles'
//!   coordinates, never on one, so that a lattice plane is never split.
//! * [`Decomposition::owner`]: the rank whose region holds a point. The regions tile all of
//!   space (the outer ones reach to infinity), so a particle that leaves the scene's bounds
//!   still has an owner.
//! * [`Decomposition::halo`]: the particles of other ranks within an interaction range of a
//!   rank's region: every pair a rank's particles take part in, with that range, has its
//!   partner in the rank's own particles or in this halo.
//! * [`Decomposition::owned`], [`Decomposition::ghost_records`], [`Decomposition::part`]: what
//!   one rank holds — its own particles and, as [`ParticleRecord`]s from the others, its
//!   ghosts, in id order, with the soil bodies renumbered. The same path serves ranks in one
//!   process (the test `decomposition` in `tests/`, against one process's forces) and over
//!   MPI (`loam`'s feature `mpi`, the records sent as numbers).
//! * [`CostWeights`], [`imbalance`]: the cost of a water particle and of a grain per step, and
//!   the imbalance `max / mean` of the ranks' costs that a rebalance is judged by.
//!
//! Units: positions and ranges in m; costs in seconds per particle-step (or any common unit).

use loam_base::{Group, ParticleSet, Real, SoilBody, State, Vec3};

/// Why a decomposition cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecompositionError {
    /// No rank to own the particles.
    #[error("a decomposition needs at least one rank (got 0)")]
    NoRanks,
    /// The weights do not match the points.
    #[error("{points} points but {weights} weights")]
    WeightCount {
        /// The number of points.
        points: usize,
        /// The number of weights.
        weights: usize,
    },
    /// Numbers that are not particle records ([`ParticleRecord::read`]).
    #[error("{0} numbers are not particle records ({RECORD_NUMBERS} numbers each, group 0 or 1, an integer id)")]
    Records(usize),
    /// A particle sent twice, or sent as a ghost to its owner.
    #[error("{group:?} particle {id} comes twice in a part (its own and a ghost, or two ghosts)")]
    DuplicateId {
        /// Its group.
        group: Group,
        /// Its id.
        id: u32,
    },
    /// A point or a weight is not finite, or a weight is negative.
    #[error("point {index} has a non-finite position or a negative or non-finite weight ({weight})")]
    BadPoint {
        /// The point's index.
        index: usize,
        /// Its weight.
        weight: Real,
    },
}

/// The ghost range a rank's part needs for one process's forces, in interaction ranges
/// ([`crate::Solver::interaction_range`]), when the step computes the ghosts' fields from
/// their own neighbours: the longest chain is the buoyancy's reaction on a water particle,
/// which reads a grain's pressure gradient, interpolated from the gradients of the water
/// around the grain, each from its neighbours' pressures, each from a density — four ranges.
/// Measured (the test `decomposition` in `tests/`): with two the forces on the water differ
/// from one process's by 2.3e-3 of the largest (1.1e-5 on the grains), with three by
/// 3.1e-12, with four by round-off (5e-15).
pub const GHOST_RANGES: Real = 4.0;

/// The cost of one step of a water particle and of a soil grain (s, or any common unit): what
/// [`Decomposition::bisect`] balances. A grain's cost includes its soil sub-steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostWeights {
    /// Cost of a water particle per step.
    pub water: Real,
    /// Cost of a grain per (water) step.
    pub soil: Real,
}

impl CostWeights {
    /// The weights measured over a run: the seconds its water stages and its soil stages took
    /// and the particle-steps each did (water particles × steps; grains × steps). A group with
    /// no particle-steps gets the other's weight (nothing of it to balance).
    pub fn measured(
        water_seconds: Real,
        water_particle_steps: Real,
        soil_seconds: Real,
        soil_grain_steps: Real,
    ) -> Self {
        let per = |seconds: Real, steps: Real| (steps > 0.0).then(|| seconds.max(0.0) / steps);
        match (
            per(water_seconds, water_particle_steps),
            per(soil_seconds, soil_grain_steps),
        ) {
            (Some(water), Some(soil)) => CostWeights { water, soil },
            (Some(water), None) => CostWeights { water, soil: water },
            (None, Some(soil)) => CostWeights { water: soil, soil },
            (None, None) => CostWeights { water: 1.0, soil: 1.0 },
        }
    }
}

/// The imbalance of per-rank costs: the largest over the mean (1 when even; 1 for no cost).
pub fn imbalance(loads: &[Real]) -> Real {
    let total: Real = loads.iter().sum();
    let largest = loads.iter().copied().fold(0.0, Real::max);
    if total > 0.0 {
        largest * loads.len() as Real / total
    } else {
        1.0
    }
}

/// One node of the bisection tree.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    /// A region owned by one rank.
    Leaf { rank: usize },
    /// Points with `x[axis] < at` go to `below`, the others to `above` (node indices).
    Cut {
        axis: usize,
        at: Real,
        below: usize,
        above: usize,
    },
}

/// An axis-aligned region, m; its outer faces at ±∞.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Region {
    /// The lower corner (components may be −∞).
    pub lo: Vec3,
    /// The upper corner (components may be +∞); a point on an upper face is outside.
    pub hi: Vec3,
}

impl Region {
    /// All of space.
    fn everything() -> Self {
        Region {
            lo: Vec3::repeat(Real::NEG_INFINITY),
            hi: Vec3::repeat(Real::INFINITY),
        }
    }

    /// Whether `x` lies in the region (`lo ≤ x < hi` on each axis).
    pub fn contains(&self, x: &Vec3) -> bool {
        (0..3).all(|a| self.lo[a] <= x[a] && x[a] < self.hi[a])
    }

    /// The squared distance from `x` to the region (0 inside), m².
    pub fn distance_squared(&self, x: &Vec3) -> Real {
        (0..3)
            .map(|a| {
                let d = (self.lo[a] - x[a]).max(x[a] - self.hi[a]).max(0.0);
                d * d
            })
            .sum()
    }
}

/// The ranks' regions: a recursive coordinate bisection of space.
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    nodes: Vec<Node>,
    regions: Vec<Region>,
}

impl Decomposition {
    /// Bisects `points` (m) with costs `weights` into `ranks` regions of about equal cost (see
    /// the module's docs). Deterministic: the same input gives the same cuts on every rank.
    pub fn bisect(points: &[Vec3], weights: &[Real], ranks: usize) -> Result<Self, DecompositionError> {
        if ranks == 0 {
            return Err(DecompositionError::NoRanks);
        }
        if points.len() != weights.len() {
            return Err(DecompositionError::WeightCount {
                points: points.len(),
                weights: weights.len(),
            });
        }
        if let Some(index) = (0..points.len())
            .find(|&i| !(points[i].iter().all(|c| c.is_finite()) && weights[i].is_finite() && weights[i] >= 0.0))
        {
            return Err(DecompositionError::BadPoint {
                index,
                weight: weights[index],
            });
        }
        let mut out = Decomposition {
            nodes: Vec::new(),
            regions: vec![Region::everything(); ranks],
        };
        let mut members: Vec<u32> = (0..points.len() as u32).collect();
        out.split(points, weights, &mut members, 0..ranks, Region::everything());
        Ok(out)
    }

    /// [`Decomposition::bisect`] of the water and grains of `state`, each of cost 1.
    pub fn by_count(state: &State, ranks: usize) -> Result<Self, DecompositionError> {
        let points = moving_positions(state);
        Decomposition::bisect(&points, &vec![1.0; points.len()], ranks)
    }

    /// The decomposition as numbers (for a checkpoint): the rank count, the node count, each
    /// node (`[-1, rank]` a leaf, `[axis, at, below, above]` a cut), then each region's corners.
    pub fn to_numbers(&self) -> Vec<Real> {
        let mut out = vec![self.regions.len() as Real, self.nodes.len() as Real];
        for node in &self.nodes {
            match *node {
                Node::Leaf { rank } => out.extend([-1.0, rank as Real]),
                Node::Cut { axis, at, below, above } => {
                    out.extend([axis as Real, at, below as Real, above as Real]);
                }
            }
        }
        for r in &self.regions {
            out.extend(r.lo.iter().chain(r.hi.iter()));
        }
        out
    }

    /// The decomposition of [`Decomposition::to_numbers`]; `None` for numbers it does not write.
    pub fn from_numbers(numbers: &[Real]) -> Option<Self> {
        let index = |x: Real| (x.fract() == 0.0 && x >= 0.0).then_some(x as usize);
        let (ranks, count) = (index(*numbers.first()?)?, index(*numbers.get(1)?)?);
        let mut at = 2;
        let mut nodes = Vec::with_capacity(count);
        for _ in 0..count {
            if *numbers.get(at)? == -1.0 {
                nodes.push(Node::Leaf {
                    rank: index(*numbers.get(at + 1)?).filter(|&r| r < ranks)?,
                });
                at += 2;
            } else {
                let n = numbers.get(at..at + 4)?;
                let node = |x: Real| index(x).filter(|&k| k < count);
                nodes.push(Node::Cut {
                    axis: index(n[0]).filter(|&a| a < 3)?,
                    at: n[1],
                    below: node(n[2])?,
                    above: node(n[3])?,
                });
                at += 4;
            }
        }
        let corners = numbers.get(at..)?;
        if corners.len() != 6 * ranks || ranks == 0 || count == 0 {
            return None;
        }
        let regions = corners
            .chunks_exact(6)
            .map(|c| Region {
                lo: Vec3::new(c[0], c[1], c[2]),
                hi: Vec3::new(c[3], c[4], c[5]),
            })
            .collect();
        Some(Decomposition { nodes, regions })
    }

    /// The number of ranks.
    pub fn ranks(&self) -> usize {
        self.regions.len()
    }

    /// Rank `rank`'s region.
    pub fn region(&self, rank: usize) -> &Region {
        &self.regions[rank]
    }

    /// The rank whose region holds `x` (a non-finite coordinate counts as below every cut).
    pub fn owner(&self, x: &Vec3) -> usize {
        let mut node = 0;
        loop {
            match self.nodes[node] {
                Node::Leaf { rank } => return rank,
                Node::Cut { axis, at, below, above } => node = if x[axis] >= at { above } else { below },
            }
        }
    }

    /// The summed weight of each rank's points.
    pub fn loads(&self, points: &[Vec3], weights: &[Real]) -> Vec<Real> {
        let mut loads = vec![0.0; self.ranks()];
        for (x, w) in points.iter().zip(weights) {
            loads[self.owner(x)] += w;
        }
        loads
    }

    /// The indices of the points owned by other ranks than `rank` within `range` (m) of its
    /// region, ascending: the ghosts `rank` needs for interactions up to `range`.
    pub fn halo(&self, rank: usize, points: &[Vec3], range: Real) -> Vec<u32> {
        (0..points.len() as u32)
            .filter(|&i| self.is_ghost_of(rank, &points[i as usize], range * range))
            .collect()
    }

    /// Whether a particle at `x` is a ghost of `rank` for interactions up to `√range2` (m):
    /// another rank owns it and it lies within that distance of `rank`'s region.
    fn is_ghost_of(&self, rank: usize, x: &Vec3, range2: Real) -> bool {
        self.regions[rank].distance_squared(x) <= range2 && self.owner(x) != rank
    }

    /// The particles of `state` that `rank` owns, and their grains' wetness memory
    /// (`memory`, per grain of `state`, may be empty); every boundary particle (they are
    /// static). A run over several processes starts each rank from this.
    pub fn owned(&self, rank: usize, state: &State, memory: &[Real]) -> (State, Vec<Real>) {
        let mine = |group: &ParticleSet| -> Vec<u32> {
            (0..group.len() as u32)
                .filter(|&i| self.owner(&group.position[i as usize]) == rank)
                .collect()
        };
        let (water, soil) = (mine(&state.water), mine(&state.soil));
        let memory = if memory.is_empty() {
            Vec::new()
        } else {
            soil.iter().map(|&i| memory[i as usize]).collect()
        };
        let owned = State {
            time: state.time,
            step: state.step,
            water: state.water.select(&water),
            soil: state.soil.select(&soil),
            boundary: state.boundary.clone(),
        };
        (owned, memory)
    }

    /// The [`ParticleRecord`]s of the particles of `state` that rank `to` does not own and
    /// that lie within `range` (m) of its region, as numbers ([`RECORD_NUMBERS`] each): what
    /// a rank sends `to` as ghosts from its own particles (`memory` per grain, may be empty).
    pub fn ghost_records(&self, to: usize, state: &State, memory: &[Real], range: Real) -> Vec<Real> {
        let mut out = Vec::new();
        for (group, set) in [(Group::Water, &state.water), (Group::Soil, &state.soil)] {
            for i in (0..set.len()).filter(|&i| self.is_ghost_of(to, &set.position[i], range * range)) {
                let memory = if group == Group::Soil {
                    memory.get(i).copied()
                } else {
                    None
                };
                ParticleRecord::of(group, set, i, memory.unwrap_or(0.0)).write(&mut out);
            }
        }
        out
    }

    /// A rank's part: its own particles (`owned`, with its grains' `memory`, may be empty)
    /// and the `ghosts` it received as records, each group in ascending id; `bodies` (ranges
    /// of grain ids: a scene's grains have ids `0..n` in index order) renumbered to the part's
    /// grains. A step of the part gives its own particles the forces of one process when the
    /// ghosts come from [`GHOST_RANGES`] interaction ranges around its region; exchanging the
    /// fields the step computes instead would need one range per exchange.
    pub fn part(
        owned: &State,
        memory: &[Real],
        ghosts: &[Real],
        bodies: &[SoilBody],
    ) -> Result<Part, DecompositionError> {
        if !ghosts.len().is_multiple_of(RECORD_NUMBERS) {
            return Err(DecompositionError::Records(ghosts.len()));
        }
        let records: Vec<ParticleRecord> = ghosts
            .chunks_exact(RECORD_NUMBERS)
            .map(ParticleRecord::read)
            .collect::<Result<_, _>>()?;
        let (water, water_owned) = merge(Group::Water, &owned.water, &records)?;
        let (soil, soil_owned) = merge(Group::Soil, &owned.soil, &records)?;
        let soil_memory = if memory.is_empty() {
            Vec::new()
        } else {
            let by_id: std::collections::HashMap<u32, Real> = owned
                .soil
                .id
                .iter()
                .copied()
                .zip(memory.iter().copied())
                .chain(
                    records
                        .iter()
                        .filter(|r| r.group == Group::Soil)
                        .map(|r| (r.id, r.memory)),
                )
                .collect();
            soil.id.iter().map(|id| by_id[id]).collect()
        };
        let soil_bodies = bodies
            .iter()
            .map(|b| {
                let before = soil.id.partition_point(|&id| (id as usize) < b.first);
                let to = soil.id.partition_point(|&id| (id as usize) < b.first + b.count);
                SoilBody {
                    name: b.name.clone(),
                    first: before,
                    count: to - before,
                }
            })
            .collect();
        let state = State {
            time: owned.time,
            step: owned.step,
            water,
            soil,
            boundary: owned.boundary.clone(),
        };
        Ok(Part {
            state,
            water_owned,
            soil_owned,
            soil_bodies,
            soil_memory,
        })
    }

    /// Adds the subtree for `ranks` over the points `members` in `region`; returns its node.
    fn split(
        &mut self,
        points: &[Vec3],
        weights: &[Real],
        members: &mut [u32],
        ranks: std::ops::Range<usize>,
        region: Region,
    ) -> usize {
        let node = self.nodes.len();
        if ranks.len() == 1 {
            self.nodes.push(Node::Leaf { rank: ranks.start });
            self.regions[ranks.start] = region;
            return node;
        }
        self.nodes.push(Node::Leaf { rank: ranks.start }); // replaced by the cut below
        let below_ranks = ranks.len() / 2;
        let axis = longest_axis(points, members, &region);
        let share = below_ranks as Real / ranks.len() as Real;
        let (at, count_below) = weighted_cut(points, weights, members, axis, share, &region);
        let (lower, upper) = members.split_at_mut(count_below);
        let (mut below_region, mut above_region) = (region, region);
        below_region.hi[axis] = at;
        above_region.lo[axis] = at;
        let mid = ranks.start + below_ranks;
        let below = self.split(points, weights, lower, ranks.start..mid, below_region);
        let above = self.split(points, weights, upper, mid..ranks.end, above_region);
        self.nodes[node] = Node::Cut { axis, at, below, above };
        node
    }
}

/// The positions of the water then the grains of `state`, m: the points a decomposition of it
/// cuts.
pub fn moving_positions(state: &State) -> Vec<Vec3> {
    state
        .water
        .position
        .iter()
        .chain(&state.soil.position)
        .copied()
        .collect()
}

/// What one rank holds ([`Decomposition::part`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// The rank's particles and ghosts (each group in ascending id) and every boundary
    /// particle.
    pub state: State,
    /// Whether the rank owns each of the part's water particles (else a ghost).
    pub water_owned: Vec<bool>,
    /// Whether the rank owns each of the part's grains.
    pub soil_owned: Vec<bool>,
    /// The soil bodies, renumbered to the part's grains.
    pub soil_bodies: Vec<SoilBody>,
    /// The wetness memory of each of the part's grains (empty without one).
    pub soil_memory: Vec<Real>,
}

/// One step of a [`Part`] ([`Part::step`]).
pub struct SteppedPart {
    /// The part's solver: its forces are the step's.
    pub solver: crate::Solver,
    /// The part's state after the step.
    pub state: State,
    /// Whether the rank owns each of the water particles of `state` (the solver may have
    /// reordered the water).
    pub water_owned: Vec<bool>,
}

impl Part {
    /// Steps the part once with the run's `config` (its soil bodies renumbered to the part's),
    /// the contact springs `history` of its grains (its own grains' and its ghosts',
    /// [`crate::Solver::term_history_of`] joined by [`crate::join_term_histories`]; the springs
    /// are keyed by grain ids) and the part's wetness memory.
    pub fn step(&self, config: &crate::SolverConfig, history: &[Real]) -> Result<SteppedPart, crate::SolverError> {
        let mut config = config.clone();
        config.soil_bodies = self.soil_bodies.clone();
        let mut state = self.state.clone();
        let mut solver = crate::Solver::new(&config, &mut state)?;
        solver.restore_term_history(history)?;
        if !self.soil_memory.is_empty() {
            solver.set_saturation_memory(self.soil_memory.clone());
        }
        let owned: std::collections::HashMap<u32, bool> = self
            .state
            .water
            .id
            .iter()
            .copied()
            .zip(self.water_owned.iter().copied())
            .collect();
        solver.step(&mut state)?;
        let water_owned = state.water.id.iter().map(|id| owned[id]).collect();
        Ok(SteppedPart {
            solver,
            state,
            water_owned,
        })
    }
}

/// Numbers in a [`ParticleRecord`]: group, id, position (3), velocity (3), angular velocity
/// (3), mass, radius, wetness memory.
pub const RECORD_NUMBERS: usize = 14;

/// One particle as ranks send it: what a step reads of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParticleRecord {
    /// Water or soil.
    pub group: Group,
    /// Its id (unique in its group).
    pub id: u32,
    /// Position, m.
    pub position: Vec3,
    /// Velocity, m/s.
    pub velocity: Vec3,
    /// Angular velocity, rad/s.
    pub angular_velocity: Vec3,
    /// Mass, kg.
    pub mass: Real,
    /// Radius, m.
    pub radius: Real,
    /// A grain's wetness memory (0 for water).
    pub memory: Real,
}

impl ParticleRecord {
    pub(crate) fn of(group: Group, set: &ParticleSet, i: usize, memory: Real) -> Self {
        ParticleRecord {
            group,
            id: set.id[i],
            position: set.position[i],
            velocity: set.velocity[i],
            angular_velocity: set.angular_velocity[i],
            mass: set.mass[i],
            radius: set.radius[i],
            memory,
        }
    }

    /// Appends the record's [`RECORD_NUMBERS`] numbers.
    pub fn write(&self, out: &mut Vec<Real>) {
        let group = if self.group == Group::Water { 0.0 } else { 1.0 };
        out.extend([group, Real::from(self.id)]);
        out.extend(self.position.iter().chain(&self.velocity).chain(&self.angular_velocity));
        out.extend([self.mass, self.radius, self.memory]);
    }

    /// The record of [`RECORD_NUMBERS`] numbers; an error for numbers no record writes.
    pub fn read(n: &[Real]) -> Result<Self, DecompositionError> {
        let bad = || DecompositionError::Records(n.len());
        let group = match n.first() {
            Some(0.0) => Group::Water,
            Some(1.0) => Group::Soil,
            _ => return Err(bad()),
        };
        if n.len() != RECORD_NUMBERS || !(n[1].fract() == 0.0 && (0.0..=Real::from(u32::MAX)).contains(&n[1])) {
            return Err(bad());
        }
        let v = |k: usize| Vec3::new(n[k], n[k + 1], n[k + 2]);
        Ok(ParticleRecord {
            group,
            id: n[1] as u32,
            position: v(2),
            velocity: v(5),
            angular_velocity: v(8),
            mass: n[11],
            radius: n[12],
            memory: n[13],
        })
    }
}

/// `own` (of `group`) and the `ghosts` of that group in one set, in ascending id, and whether
/// each is one of `own`; an error when an id comes twice.
fn merge(
    group: Group,
    own: &ParticleSet,
    ghosts: &[ParticleRecord],
) -> Result<(ParticleSet, Vec<bool>), DecompositionError> {
    let mut all: Vec<(ParticleRecord, bool)> = (0..own.len())
        .map(|i| (ParticleRecord::of(group, own, i, 0.0), true))
        .chain(ghosts.iter().filter(|r| r.group == group).map(|r| (*r, false)))
        .collect();
    all.sort_by_key(|(r, _)| r.id);
    if let Some(w) = all.windows(2).find(|w| w[0].0.id == w[1].0.id) {
        return Err(DecompositionError::DuplicateId { group, id: w[0].0.id });
    }
    let mut set = ParticleSet::default();
    for (r, _) in &all {
        set.position.push(r.position);
        set.velocity.push(r.velocity);
        set.angular_velocity.push(r.angular_velocity);
        set.mass.push(r.mass);
        set.radius.push(r.radius);
        set.id.push(r.id);
    }
    Ok((set, all.into_iter().map(|(_, owned)| owned).collect()))
}

/// The axis of the largest extent of `members` (of `region` where it is finite, when there
/// are fewer than two points).
fn longest_axis(points: &[Vec3], members: &[u32], region: &Region) -> usize {
    let (mut lo, mut hi) = (Vec3::repeat(Real::INFINITY), Vec3::repeat(Real::NEG_INFINITY));
    for &i in members {
        lo = lo.inf(&points[i as usize]);
        hi = hi.sup(&points[i as usize]);
    }
    let mut extent = hi - lo;
    if members.len() < 2 {
        extent = region.hi - region.lo;
        extent
            .iter_mut()
            .for_each(|e| *e = if e.is_finite() { *e } else { 0.0 });
    }
    (0..3).fold(0, |best, a| if extent[a] > extent[best] { a } else { best })
}

/// Orders `members` along `axis` (ties by index) and picks the cut between two distinct
/// coordinates whose cost below is nearest `share` of the whole; returns the cut (m, midway
/// between the two coordinates) and how many members lie below it. With no two distinct
/// coordinates, the cut is the middle of `region` along `axis` where it is finite, else its
/// finite face, else past the points: inside the region, the members on one side.
fn weighted_cut(
    points: &[Vec3],
    weights: &[Real],
    members: &mut [u32],
    axis: usize,
    share: Real,
    region: &Region,
) -> (Real, usize) {
    let coordinate = |i: u32| points[i as usize][axis];
    members.sort_unstable_by(|&a, &b| coordinate(a).total_cmp(&coordinate(b)).then(a.cmp(&b)));
    let total: Real = members.iter().map(|&i| weights[i as usize]).sum();
    let target = share * total;
    let mut best: Option<(Real, usize)> = None; // (|cost below − target|, members below)
    let mut below = 0.0;
    for k in 1..members.len() {
        below += weights[members[k - 1] as usize];
        if coordinate(members[k - 1]) < coordinate(members[k]) {
            let miss = (below - target).abs();
            if best.is_none_or(|(m, _)| miss < m) {
                best = Some((miss, k));
            }
        }
    }
    match best {
        Some((_, k)) => (0.5 * (coordinate(members[k - 1]) + coordinate(members[k])), k),
        None => {
            let (lo, hi) = (region.lo[axis], region.hi[axis]);
            // Inside the region: its middle, else its finite face (the far side empty), else
            // past the points.
            let past = members.last().map_or(0.0, |&last| coordinate(last) + 1.0);
            let at = match (lo.is_finite(), hi.is_finite()) {
                (true, true) => 0.5 * (lo + hi),
                (_, true) => hi,
                (true, false) => past.max(lo + 1.0),
                (false, false) => past,
            };
            let count = members.iter().filter(|&&i| coordinate(i) < at).count();
            (at, count)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lattice(n: [usize; 3], spacing: Real) -> Vec<Vec3> {
        let mut out = Vec::new();
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    out.push(Vec3::new(i as Real, j as Real, k as Real) * spacing);
                }
            }
        }
        out
    }

    /// Two ranks on a 40 × 10 × 10 lattice of equal weights: one slab cut across x, midway
    /// between the 20th and 21st planes, 2 000 particles each.
    #[test]
    fn two_ranks_cut_a_slab_across_the_longest_axis() {
        let points = lattice([40, 10, 10], 0.01);
        let d = Decomposition::bisect(&points, &vec![1.0; points.len()], 2).unwrap();
        assert_eq!(d.loads(&points, &vec![1.0; points.len()]), vec![2000.0, 2000.0]);
        assert_eq!(d.region(0).hi.x, 0.195);
        assert_eq!(d.region(1).lo.x, 0.195);
        assert!(d.region(0).lo.x.is_infinite() && d.region(0).hi.y.is_infinite());
    }

    /// Four ranks on an elongated 80 × 10 × 10 block: four slabs across x.
    #[test]
    fn an_elongated_block_is_cut_into_slabs() {
        let points = lattice([80, 10, 10], 0.01);
        let weights = vec![1.0; points.len()];
        let d = Decomposition::bisect(&points, &weights, 4).unwrap();
        assert_eq!(d.loads(&points, &weights), vec![2000.0; 4]);
        let cuts: Vec<Real> = (0..4).map(|r| d.region(r).lo.x).collect();
        assert_eq!(cuts[1..], [0.195, 0.395, 0.595]);
        assert!((0..4).all(|r| d.region(r).lo.y.is_infinite()));
    }

    /// Grains that cost five times a water particle: the cut moves until the costs are equal.
    #[test]
    fn the_cut_balances_costs_not_counts() {
        let points = lattice([60, 4, 4], 0.01);
        // The first 20 planes are grains (weight 5), the other 40 water (weight 1): cost
        // 20·16·5 = 1 600 against 40·16 = 640; half the total (1 120) lies at plane 14.
        let weights: Vec<Real> = points.iter().map(|x| if x.x < 0.195 { 5.0 } else { 1.0 }).collect();
        let d = Decomposition::bisect(&points, &weights, 2).unwrap();
        let loads = d.loads(&points, &weights);
        assert_eq!(loads, vec![1120.0, 1120.0]);
        assert_eq!(imbalance(&loads), 1.0);
    }

    /// Bad input is an error, not a panic.
    #[test]
    fn bad_input_is_refused() {
        let points = vec![Vec3::zeros(), Vec3::new(Real::NAN, 0.0, 0.0)];
        assert_eq!(
            Decomposition::bisect(&points, &[1.0, 1.0], 0),
            Err(DecompositionError::NoRanks)
        );
        assert!(matches!(
            Decomposition::bisect(&points, &[1.0], 2),
            Err(DecompositionError::WeightCount { .. })
        ));
        assert!(matches!(
            Decomposition::bisect(&points, &[1.0, 1.0], 2),
            Err(DecompositionError::BadPoint { index: 1, .. })
        ));
        assert!(matches!(
            Decomposition::bisect(&points[..1], &[-1.0], 2),
            Err(DecompositionError::BadPoint { index: 0, .. })
        ));
    }

    /// More ranks than points: every point still has one owner, and the empty ranks own
    /// regions too.
    #[test]
    fn more_ranks_than_points() {
        let points = vec![Vec3::zeros(), Vec3::new(1.0, 0.0, 0.0)];
        let d = Decomposition::bisect(&points, &[1.0, 1.0], 5).unwrap();
        let loads = d.loads(&points, &[1.0, 1.0]);
        assert_eq!(loads.iter().sum::<Real>(), 2.0);
        assert_eq!(loads.iter().filter(|&&l| l > 0.0).count(), 2);
        assert_eq!(d.ranks(), 5);
    }

    /// A record reads back as written; numbers no record writes are an error.
    #[test]
    fn records_read_back_and_bad_numbers_are_refused() {
        let record = ParticleRecord {
            group: Group::Soil,
            id: 4_000_000_000,
            position: Vec3::new(0.1, -0.2, 0.3),
            velocity: Vec3::new(1.0, 2.0, 3.0),
            angular_velocity: Vec3::new(-4.0, 5.0, 6.5),
            mass: 2.5e-5,
            radius: 1e-3,
            memory: 0.75,
        };
        let mut numbers = Vec::new();
        record.write(&mut numbers);
        assert_eq!(numbers.len(), RECORD_NUMBERS);
        assert_eq!(ParticleRecord::read(&numbers), Ok(record));
        for (k, bad) in [(0, 2.0), (1, 1.5), (1, -1.0)] {
            let mut wrong = numbers.clone();
            wrong[k] = bad;
            assert_eq!(
                ParticleRecord::read(&wrong),
                Err(DecompositionError::Records(RECORD_NUMBERS))
            );
        }
        let owned = State::default();
        assert_eq!(
            Decomposition::part(&owned, &[], &numbers[..RECORD_NUMBERS - 1], &[]),
            Err(DecompositionError::Records(RECORD_NUMBERS - 1))
        );
    }

    /// A part from a rank's own particles and records of others: one set per group in id
    /// order, the owned ones marked, the bodies renumbered and the memory carried.
    #[test]
    fn a_part_merges_own_particles_and_ghosts_in_id_order() {
        let grains: Vec<Vec3> = (0..6).map(|i| Vec3::new(i as Real, 0.0, 0.0)).collect();
        let whole = State {
            soil: ParticleSet::at_rest(grains.clone(), 1.0, 0.1),
            ..State::default()
        };
        let memory = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let d = Decomposition::bisect(&grains, &[1.0; 6], 2).unwrap();
        let bodies = [
            SoilBody {
                name: "a".into(),
                first: 0,
                count: 2,
            },
            SoilBody {
                name: "b".into(),
                first: 2,
                count: 4,
            },
        ];
        let (own, own_memory) = d.owned(1, &whole, &memory);
        assert_eq!(own.soil.id, [3, 4, 5]);
        let ghosts = d.ghost_records(1, &whole, &memory, 1.1);
        let part = Decomposition::part(&own, &own_memory, &ghosts, &bodies).unwrap();
        assert_eq!(part.state.soil.id, [2, 3, 4, 5]);
        assert_eq!(part.soil_owned, [false, true, true, true]);
        assert_eq!(part.soil_memory, [0.2, 0.3, 0.4, 0.5]);
        assert_eq!((part.soil_bodies[0].first, part.soil_bodies[0].count), (0, 0));
        assert_eq!((part.soil_bodies[1].first, part.soil_bodies[1].count), (0, 4));
        // A ghost sent to its own owner comes twice.
        let mut twice = ghosts.clone();
        ParticleRecord::of(Group::Soil, &whole.soil, 4, 0.4).write(&mut twice);
        assert_eq!(
            Decomposition::part(&own, &own_memory, &twice, &bodies),
            Err(DecompositionError::DuplicateId {
                group: Group::Soil,
                id: 4
            })
        );
    }

    #[test]
    fn measured_weights() {
        let w = CostWeights::measured(2.0, 1e6, 3.0, 1e5);
        assert_eq!((w.water, w.soil), (2e-6, 3e-5));
        assert_eq!(CostWeights::measured(2.0, 1e6, 0.0, 0.0).soil, 2e-6);
    }

    fn cloud() -> impl Strategy<Value = (Vec<Vec3>, Vec<Real>)> {
        prop::collection::vec(((-1.0..1.0, -0.5..0.5, 0.0..0.3), 0.1..5.0), 1..300).prop_map(|v| {
            v.into_iter()
                .map(|((x, y, z), w): ((Real, Real, Real), Real)| (Vec3::new(x, y, z), w))
                .unzip()
        })
    }

    proptest! {
        /// A decomposition written as numbers (a rank's checkpoint) reads back the same, and a
        /// cut short or altered one is refused.
        #[test]
        fn a_decomposition_reads_back_from_its_numbers((points, weights) in cloud(), ranks in 1usize..9) {
            let d = Decomposition::bisect(&points, &weights, ranks).unwrap();
            let numbers = d.to_numbers();
            prop_assert_eq!(Decomposition::from_numbers(&numbers), Some(d));
            prop_assert_eq!(Decomposition::from_numbers(&numbers[..numbers.len() - 1]), None);
            let mut more_ranks = numbers.clone();
            more_ranks[0] += 1.0;
            prop_assert_eq!(Decomposition::from_numbers(&more_ranks), None);
        }

        /// Each point lies in its owner's region and in no other; the regions' costs are
        /// within the heaviest point per level of the tree of an even share.
        #[test]
        fn regions_tile_space_and_balance((points, weights) in cloud(), ranks in 1usize..9) {
            let d = Decomposition::bisect(&points, &weights, ranks).unwrap();
            for x in &points {
                let inside: Vec<usize> = (0..ranks).filter(|&r| d.region(r).contains(x)).collect();
                prop_assert_eq!(inside, vec![d.owner(x)]);
            }
            let loads = d.loads(&points, &weights);
            let total: Real = weights.iter().sum();
            let heaviest = weights.iter().copied().fold(0.0, Real::max);
            let levels = (ranks as Real).log2().ceil();
            for load in &loads {
                prop_assert!((load - total / ranks as Real).abs() <= levels * heaviest + 1e-9 * total,
                    "loads {:?}, total {}, heaviest {}", loads, total, heaviest);
            }
        }

        /// Every pair within the range across ranks has its partner in the halo of the
        /// other's rank, and every halo point is within the range of the region.
        #[test]
        fn the_halo_holds_every_partner_across_ranks((points, weights) in cloud(), ranks in 2usize..7, range in 0.01..0.4) {
            let d = Decomposition::bisect(&points, &weights, ranks).unwrap();
            let halos: Vec<Vec<u32>> = (0..ranks).map(|r| d.halo(r, &points, range)).collect();
            for (i, xi) in points.iter().enumerate() {
                let r = d.owner(xi);
                for (j, xj) in points.iter().enumerate() {
                    if (xi - xj).norm() <= range && d.owner(xj) != r {
                        prop_assert!(halos[r].binary_search(&(j as u32)).is_ok(), "{} of rank {} misses {}", i, r, j);
                    }
                }
            }
            for (r, halo) in halos.iter().enumerate() {
                for &j in halo {
                    let x = &points[j as usize];
                    prop_assert!(d.owner(x) != r && d.region(r).distance_squared(x) <= range * range);
                }
            }
        }
    }
}
