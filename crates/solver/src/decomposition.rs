//! Domain decomposition for a run over several processes (issue 16, first part: the
//! geometry, without communication): which process (*rank*) owns a particle, how evenly the
//! work is spread, and which other ranks' particles a rank must see as ghosts.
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
//! * [`Decomposition::part`]: what one rank holds — its own particles and its ghosts, in
//!   global order, with the soil bodies renumbered — built here from the whole state, so
//!   that a rank's forces can be checked against one process's (the test `decomposition` in
//!   `tests/`); over MPI the same part is assembled from the ranks' messages.
//! * [`CostWeights`], [`imbalance`]: the cost of a water particle and of a grain per step, and
//!   the imbalance `max / mean` of the ranks' costs that a rebalance is judged by.
//!
//! Units: positions and ranges in m; costs in seconds per particle-step (or any common unit).

use loam_base::{ParticleSet, Real, SoilBody, State, Vec3};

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
    /// A point or a weight is not finite, or a weight is negative.
    #[error("point {index} has a non-finite position or a negative or non-finite weight ({weight})")]
    BadPoint {
        /// The point's index.
        index: usize,
        /// Its weight.
        weight: Real,
    },
}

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
        let region = &self.regions[rank];
        let range2 = range * range;
        (0..points.len() as u32)
            .filter(|&i| {
                let x = &points[i as usize];
                region.distance_squared(x) <= range2 && self.owner(x) != rank
            })
            .collect()
    }

    /// Rank `rank`'s part of `state`: its water and grains and, as ghosts, the other ranks'
    /// within `ghost_range` (m) of its region, each group in ascending global index; every
    /// boundary particle (they are static); `bodies` renumbered to the part's grains (a body
    /// is a range of global indices, so it stays one range). A step of the part gives its own
    /// particles the forces of one process with a ghost range of four interaction ranges
    /// ([`crate::Solver::interaction_range`]): it computes the ghosts' fields from their own
    /// neighbours, and the longest chain is the buoyancy's reaction on water, which reads a
    /// grain's pressure gradient, from the water's gradients around it, from their
    /// neighbours' pressures, from their densities (tested in `tests/`, `decomposition`);
    /// exchanging the fields the step computes instead needs one range per exchange.
    pub fn part(&self, rank: usize, state: &State, bodies: &[SoilBody], ghost_range: Real) -> Part {
        let pick = |group: &ParticleSet| -> (Vec<u32>, Vec<bool>) {
            let region = &self.regions[rank];
            let range2 = ghost_range * ghost_range;
            (0..group.len() as u32)
                .filter_map(|i| {
                    let x = &group.position[i as usize];
                    let owned = self.owner(x) == rank;
                    (owned || region.distance_squared(x) <= range2).then_some((i, owned))
                })
                .unzip()
        };
        let (water_index, water_owned) = pick(&state.water);
        let (soil_index, soil_owned) = pick(&state.soil);
        let soil_bodies = bodies
            .iter()
            .map(|b| {
                let before = soil_index.partition_point(|&i| (i as usize) < b.first);
                let to = soil_index.partition_point(|&i| (i as usize) < b.first + b.count);
                SoilBody {
                    name: b.name.clone(),
                    first: before,
                    count: to - before,
                }
            })
            .collect();
        Part {
            state: State {
                time: state.time,
                step: state.step,
                water: select(&state.water, &water_index),
                soil: select(&state.soil, &soil_index),
                boundary: state.boundary.clone(),
            },
            water_index,
            water_owned,
            soil_index,
            soil_owned,
            soil_bodies,
        }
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

/// What one rank holds ([`Decomposition::part`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// The rank's particles and ghosts (each group in ascending global index) and every
    /// boundary particle.
    pub state: State,
    /// The global index of each of the part's water particles.
    pub water_index: Vec<u32>,
    /// Whether the rank owns each of the part's water particles (else a ghost).
    pub water_owned: Vec<bool>,
    /// The global index of each of the part's grains.
    pub soil_index: Vec<u32>,
    /// Whether the rank owns each of the part's grains.
    pub soil_owned: Vec<bool>,
    /// The soil bodies, renumbered to the part's grains.
    pub soil_bodies: Vec<SoilBody>,
}

/// The particles `indices` of `group`, in that order.
fn select(group: &ParticleSet, indices: &[u32]) -> ParticleSet {
    fn pick<T: Copy>(v: &[T], indices: &[u32]) -> Vec<T> {
        indices.iter().map(|&i| v[i as usize]).collect()
    }
    ParticleSet {
        position: pick(&group.position, indices),
        velocity: pick(&group.velocity, indices),
        angular_velocity: pick(&group.angular_velocity, indices),
        mass: pick(&group.mass, indices),
        radius: pick(&group.radius, indices),
        id: pick(&group.id, indices),
    }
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
