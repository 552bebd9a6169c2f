//! Uniform-grid neighbour search ([Green 2010], "Particle simulation using CUDA").
//!
//! Each rebuild bins the particles into cubic cells as wide as the largest query radius, sorts
//! them by cell with a counting sort (`cell_start` is the CSR offset of each cell) and keeps a
//! copy of the positions in sorted order so that a query streams through contiguous memory.
//! Cells are numbered with x fastest, so the three cells of a row `(x-1..=x+1, y, z)` are one
//! contiguous range: a query scans 9 ranges, not 27 cells.
//!
//! The grid covers the bounding box of the particles at each rebuild, so particles may go
//! anywhere. If a few particles fly far away and the box would need too many cells, the grid
//! covers the bulk (0.5–99.5 % quantiles per axis) and particles outside are clamped into the
//! border cells. Clamping keeps the search exact: clamping is monotone and moves no pair of
//! neighbours more than one cell apart, it only makes border cells fuller.
//!
//! The same layout (cell offsets + sorted indices, `u32`) is what a GPU version uploads.

use crate::{Real, Vec3};
use rayon::prelude::*;

/// Uniform grid over one particle group.
#[derive(Debug, Clone)]
pub struct NeighborGrid {
    /// Smallest cell side, m: the largest query radius.
    cell_size: Real,
    /// Cell side used at the last rebuild (≥ `cell_size`).
    binning_cell: Real,
    origin: Vec3,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted_index: Vec<u32>,
    sorted_position: Vec<Vec3>,
    /// The sorted positions by component (for the batched queries, whose distance test is
    /// vectorised).
    sorted_components: [Vec<Real>; 3],
    cell_of: Vec<u32>,
}

/// Most cells per particle the dense grid may use before it falls back to the quantile box.
const MAX_CELLS_PER_PARTICLE: usize = 8;
/// Cells always allowed, whatever the particle count.
const MIN_CELL_BUDGET: usize = 1 << 16;

impl NeighborGrid {
    /// An empty grid whose cells have side `cell_size` (m). Queries may use any radius up to it.
    ///
    /// # Panics
    /// If `cell_size` is not finite and positive (a programming error: callers pass a
    /// validated support radius).
    pub fn new(cell_size: Real) -> Self {
        assert!(cell_size.is_finite() && cell_size > 0.0, "cell size must be > 0");
        NeighborGrid {
            cell_size,
            binning_cell: cell_size,
            origin: Vec3::zeros(),
            dims: [1, 1, 1],
            cell_start: vec![0, 0],
            sorted_index: Vec::new(),
            sorted_position: Vec::new(),
            sorted_components: Default::default(),
            cell_of: Vec::new(),
        }
    }

    /// The side of a cell, m (the largest query radius this grid answers).
    pub fn cell_size(&self) -> Real {
        self.cell_size
    }

    /// Number of cells in x, y, z of the last rebuild.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Origin (m) of the cells of the last rebuild (or [`NeighborGrid::plan`]).
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// Side (m) of the cells of the last rebuild (or plan): [`NeighborGrid::cell_size`], or
    /// larger where the particles were spread too thin for the cell budget.
    pub fn binning_cell(&self) -> Real {
        self.binning_cell
    }

    /// CSR offsets of the cells of the last rebuild: the particles of cell `c` are
    /// `sorted_indices()[cell_starts()[c]..cell_starts()[c + 1]]`; cells are numbered
    /// `x + nx (y + ny z)`.
    pub fn cell_starts(&self) -> &[u32] {
        &self.cell_start
    }

    /// Particle indices in cell order (stable: ascending within a cell).
    pub fn sorted_indices(&self) -> &[u32] {
        &self.sorted_index
    }

    /// Chooses the cells (origin, side, dimensions) for `positions` as a rebuild does, without
    /// binning: what a GPU twin of the grid needs before it bins on the device.
    pub fn plan(&mut self, positions: &[Vec3]) {
        self.choose_domain(positions);
    }

    /// Number of particles binned at the last rebuild.
    pub fn len(&self) -> usize {
        self.sorted_index.len()
    }

    /// True when the last rebuild binned no particle.
    pub fn is_empty(&self) -> bool {
        self.sorted_index.is_empty()
    }

    /// Bytes held by the grid's buffers (for memory reports).
    pub fn heap_bytes(&self) -> usize {
        self.cell_start.capacity() * 4
            + self.sorted_index.capacity() * 4
            + self.cell_of.capacity() * 4
            + self.sorted_position.capacity() * std::mem::size_of::<Vec3>()
            + self.sorted_components.iter().map(|c| c.capacity() * 8).sum::<usize>()
    }

    /// Bins `positions` (counting sort by cell).
    pub fn rebuild(&mut self, positions: &[Vec3]) {
        let n = positions.len();
        self.choose_domain(positions);
        let [nx, ny, nz] = self.dims;
        let cells = nx * ny * nz;

        // Cell of every particle (parallel).
        self.cell_of.resize(n, 0);
        let (origin, inv, dims) = (self.origin, 1.0 / self.binning_cell, self.dims);
        self.cell_of
            .par_iter_mut()
            .zip(positions.par_iter())
            .for_each(|(c, x)| {
                let [ix, iy, iz] = cell_coords(x, &origin, inv, &dims);
                *c = (ix + nx * (iy + ny * iz)) as u32;
            });

        // Counting sort: histogram, exclusive prefix sum, stable scatter.
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for k in 0..cells {
            self.cell_start[k + 1] += self.cell_start[k];
        }
        self.sorted_index.resize(n, 0);
        let mut cursor: Vec<u32> = self.cell_start[..cells].to_vec();
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut cursor[c as usize];
            self.sorted_index[*slot as usize] = i as u32;
            *slot += 1;
        }
        self.sorted_position.resize(n, Vec3::zeros());
        self.sorted_position
            .par_iter_mut()
            .zip(self.sorted_index.par_iter())
            .for_each(|(p, &i)| *p = positions[i as usize]);
        for (axis, component) in self.sorted_components.iter_mut().enumerate() {
            component.clear();
            component.extend(self.sorted_position.iter().map(|p| p[axis]));
        }
    }

    fn choose_domain(&mut self, positions: &[Vec3]) {
        let n = positions.len();
        if n == 0 {
            self.origin = Vec3::zeros();
            self.dims = [1, 1, 1];
            self.binning_cell = self.cell_size;
            return;
        }
        let budget = (MAX_CELLS_PER_PARTICLE * n).max(MIN_CELL_BUDGET);
        let (lo, hi) = bounding_box(positions);
        let mut cell = self.cell_size;
        let (mut lo, mut hi) = (lo, hi);
        if count_cells(&lo, &hi, cell) > budget as f64 {
            // A few particles far away: cover the bulk, clamp the rest into border cells.
            (lo, hi) = quantile_box(positions, 0.005);
        }
        let needed = count_cells(&lo, &hi, cell);
        if needed > budget as f64 {
            // Even the bulk is spread too thin: larger cells stay exact, only slower.
            cell *= (needed / budget as f64).cbrt() * 1.001;
        }
        self.origin = lo;
        let inv = 1.0 / cell;
        self.dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) * inv).floor() as usize).saturating_add(1));
        self.binning_cell = cell;
    }

    /// Calls `visit(j, x - x_j, |x - x_j|²)` for every binned particle `j` with
    /// `|x - x_j| < radius`. `radius` must not exceed [`NeighborGrid::cell_size`].
    /// The point `x` may lie anywhere, inside the grid or not.
    ///
    /// Scans the 3 × 3 rows around the point's (clamped) cell, each row one contiguous range of
    /// three cells. (Cells of half the radius with 5 × 5 rows, and clipping each row to the
    /// sphere's chord, test fewer candidates but were 1.4–1.9× slower here: see the benchmarks.)
    #[inline]
    pub fn for_each_neighbor<F: FnMut(u32, Vec3, Real)>(&self, x: &Vec3, radius: Real, mut visit: F) {
        // A radius above the cell size would silently miss neighbours two cells away: checked in
        // every build (one comparison per query), not only in debug builds.
        assert!(
            radius <= self.cell_size * (1.0 + 1e-12),
            "neighbour query radius {radius} m exceeds the grid's cell size {} m",
            self.cell_size
        );
        let radius2 = radius * radius;
        let (rows, count) = self.row_ranges(x);
        for &(start, end) in &rows[..count] {
            for k in start..end {
                let d = x - self.sorted_position[k];
                let r2 = d.norm_squared();
                if r2 < radius2 {
                    visit(self.sorted_index[k], d, r2);
                }
            }
        }
    }

    /// Calls `visit` with the neighbours of `x` within `radius` in batches, in the order of
    /// [`NeighborGrid::for_each_neighbor`] (the same offsets `x − x_j` and squared lengths, bit
    /// for bit), for loops that evaluate a kernel on many pairs at once. Faster than it where
    /// the visit is cheap: the distances of a run of candidates are computed in one vectorised
    /// loop and the neighbours picked without a branch per candidate (about one candidate in
    /// seven is a neighbour, so such a branch is mispredicted often). `batch` is scratch, kept
    /// by the caller from query to query.
    #[inline]
    pub fn for_each_neighbour_batch<F: FnMut(&NeighbourBatch)>(
        &self,
        x: &Vec3,
        radius: Real,
        batch: &mut NeighbourBatch,
        mut visit: F,
    ) {
        assert!(
            radius <= self.cell_size * (1.0 + 1e-12),
            "neighbour query radius {radius} m exceeds the grid's cell size {} m",
            self.cell_size
        );
        let radius2 = radius * radius;
        batch.len = 0;
        let (rows, count) = self.row_ranges(x);
        let [xs, ys, zs] = &self.sorted_components;
        for &(start, end) in &rows[..count] {
            let mut first = start;
            while first < end {
                let stop = (first + NeighbourBatch::CAPACITY).min(end);
                let mut hits = batch.run.hits(x, &self.sorted_components, first, stop, radius2);
                while hits != 0 {
                    if batch.len == NeighbourBatch::CAPACITY {
                        visit(batch);
                        batch.len = 0;
                    }
                    let (k, m) = (hits.trailing_zeros() as usize, batch.len);
                    hits &= hits - 1;
                    let c = first + k;
                    batch.index[m] = self.sorted_index[c];
                    (batch.dx[m], batch.dy[m], batch.dz[m]) = (x.x - xs[c], x.y - ys[c], x.z - zs[c]);
                    batch.r2[m] = batch.run.r2[k];
                    batch.len += 1;
                }
                first = stop;
            }
        }
        if batch.len > 0 {
            visit(batch);
        }
    }

    /// The ranges of sorted particles in the 3 × 3 rows of cells around `x`'s (clamped) cell,
    /// each row three cells in x (fewer at the grid's border), and how many rows there are
    /// (none in an empty grid).
    #[inline]
    fn row_ranges(&self, x: &Vec3) -> ([(usize, usize); 9], usize) {
        let mut rows = [(0, 0); 9];
        if self.sorted_index.is_empty() {
            return (rows, 0);
        }
        let [nx, ny, nz] = self.dims;
        let [cx, cy, cz] = cell_coords(x, &self.origin, 1.0 / self.binning_cell, &self.dims);
        let (x_lo, x_hi) = (cx.saturating_sub(1), (cx + 1).min(nx - 1));
        let mut count = 0;
        for iz in cz.saturating_sub(1)..=(cz + 1).min(nz - 1) {
            for iy in cy.saturating_sub(1)..=(cy + 1).min(ny - 1) {
                let row = nx * (iy + ny * iz);
                rows[count] = (
                    self.cell_start[row + x_lo] as usize,
                    self.cell_start[row + x_hi + 1] as usize,
                );
                count += 1;
            }
        }
        (rows, count)
    }

    /// Indices of the particles within `radius` of `x`, sorted (for tests and one-off queries).
    pub fn neighbors_within(&self, x: &Vec3, radius: Real) -> Vec<u32> {
        let mut out = Vec::new();
        self.for_each_neighbor(x, radius, |j, _, _| out.push(j));
        out.sort_unstable();
        out
    }

    /// The permutation that orders `positions` along a Morton (Z-order) curve over this grid's
    /// cells, ties broken by index: `new[i] = old[perm[i]]`. Rebuild the grid on the same
    /// positions first.
    pub fn morton_permutation(&self, positions: &[Vec3]) -> Vec<u32> {
        let inv = 1.0 / self.binning_cell;
        let mut keyed: Vec<(u64, u32)> = positions
            .par_iter()
            .enumerate()
            .map(|(i, x)| {
                let [ix, iy, iz] = cell_coords(x, &self.origin, inv, &self.dims);
                (morton_code(ix as u32, iy as u32, iz as u32), i as u32)
            })
            .collect();
        keyed.par_sort_unstable();
        keyed.into_iter().map(|(_, i)| i).collect()
    }
}

/// Up to [`NeighbourBatch::CAPACITY`] neighbours of a query point in structure-of-arrays form:
/// the first `len` entries are valid ([`NeighborGrid::for_each_neighbour_batch`]).
#[derive(Debug, Clone, Copy)]
pub struct NeighbourBatch {
    /// Their indices.
    pub index: [u32; Self::CAPACITY],
    /// The offsets `x − x_j`, m, by component.
    pub dx: [Real; Self::CAPACITY],
    /// See `dx`.
    pub dy: [Real; Self::CAPACITY],
    /// See `dx`.
    pub dz: [Real; Self::CAPACITY],
    /// `|x − x_j|²`, m².
    pub r2: [Real; Self::CAPACITY],
    /// How many entries are valid.
    pub len: usize,
    /// The run of candidates being tested.
    run: CandidateRun,
}

impl NeighbourBatch {
    /// Neighbours per batch, and candidates per run (at most 64: a run's hits are a `u64` mask).
    pub const CAPACITY: usize = 64;
}

const _: () = assert!(NeighbourBatch::CAPACITY <= 64, "a run's hits are bits of a u64");

impl Default for NeighbourBatch {
    fn default() -> Self {
        let zeros = [0.0; Self::CAPACITY];
        NeighbourBatch {
            index: [0; Self::CAPACITY],
            dx: zeros,
            dy: zeros,
            dz: zeros,
            r2: zeros,
            len: 0,
            run: CandidateRun { r2: zeros },
        }
    }
}

/// Up to [`NeighbourBatch::CAPACITY`] consecutive candidates of a row: their squared
/// distances from the query point.
#[derive(Debug, Clone, Copy)]
struct CandidateRun {
    r2: [Real; NeighbourBatch::CAPACITY],
}

impl CandidateRun {
    /// The squared distances from `x` of the sorted particles `first..stop` (at most the
    /// capacity), in one loop the compiler vectorises (the same arithmetic as
    /// `(x − x_j).norm_squared()`), and which of them are within `√radius2`: bit `k` of the
    /// mask for particle `first + k`, set without a branch per candidate. About one candidate in
    /// seven is a neighbour, so the caller visits the set bits (`trailing_zeros`) rather than
    /// testing each candidate again, and computes the offsets of those alone.
    #[inline]
    fn hits(&mut self, x: &Vec3, sorted: &[Vec<Real>; 3], first: usize, stop: usize, radius2: Real) -> u64 {
        let (xs, ys, zs) = (
            &sorted[0][first..stop],
            &sorted[1][first..stop],
            &sorted[2][first..stop],
        );
        let n = xs.len().min(NeighbourBatch::CAPACITY);
        let (ys, zs) = (&ys[..n], &zs[..n]);
        for k in 0..n {
            let (dx, dy, dz) = (x.x - xs[k], x.y - ys[k], x.z - zs[k]);
            self.r2[k] = dx * dx + dy * dy + dz * dz;
        }
        let mut mask = 0u64;
        for (k, r2) in self.r2[..n].iter().enumerate() {
            mask |= ((*r2 < radius2) as u64) << k;
        }
        mask
    }
}

/// Cell coordinates of `x`, clamped into the grid. Non-finite coordinates land in cell 0.
#[inline]
fn cell_coords(x: &Vec3, origin: &Vec3, inv_cell: Real, dims: &[usize; 3]) -> [usize; 3] {
    // `as` saturates and maps NaN to 0.
    let along = |a: usize| ((((x[a] - origin[a]) * inv_cell).floor().max(0.0)) as usize).min(dims[a] - 1);
    [along(0), along(1), along(2)]
}

fn count_cells(lo: &Vec3, hi: &Vec3, cell: Real) -> f64 {
    (0..3)
        .map(|a| ((hi[a] - lo[a]) / cell).floor().max(0.0) + 1.0)
        .product()
}

fn bounding_box(positions: &[Vec3]) -> (Vec3, Vec3) {
    let inf = Real::INFINITY;
    let (lo, hi) = positions
        .par_iter()
        .filter(|x| x.iter().all(|c| c.is_finite()))
        .fold(
            || (Vec3::repeat(inf), Vec3::repeat(-inf)),
            |(lo, hi), x| (lo.inf(x), hi.sup(x)),
        )
        .reduce(
            || (Vec3::repeat(inf), Vec3::repeat(-inf)),
            |(a, b), (c, d)| (a.inf(&c), b.sup(&d)),
        );
    // No finite particle at all: an empty box at the origin.
    if lo.iter().all(|c| c.is_finite()) {
        (lo, hi)
    } else {
        (Vec3::zeros(), Vec3::zeros())
    }
}

/// Per-axis `[q, 1-q]` quantiles of the finite positions.
fn quantile_box(positions: &[Vec3], q: f64) -> (Vec3, Vec3) {
    let mut lo = Vec3::zeros();
    let mut hi = Vec3::zeros();
    for a in 0..3 {
        let mut c: Vec<Real> = positions.iter().map(|x| x[a]).filter(|c| c.is_finite()).collect();
        if c.is_empty() {
            continue;
        }
        let n = c.len();
        let k_lo = ((n as f64 * q) as usize).min(n - 1);
        let k_hi = ((n as f64 * (1.0 - q)) as usize).min(n - 1);
        lo[a] = *c.select_nth_unstable_by(k_lo, Real::total_cmp).1;
        hi[a] = *c.select_nth_unstable_by(k_hi, Real::total_cmp).1;
    }
    (lo, hi)
}

/// Interleaves the low 21 bits of three cell coordinates (x in bit 0).
pub fn morton_code(x: u32, y: u32, z: u32) -> u64 {
    fn spread(v: u32) -> u64 {
        let mut v = (v as u64) & 0x1f_ffff;
        v = (v | (v << 32)) & 0x1f00000000ffff;
        v = (v | (v << 16)) & 0x1f0000ff0000ff;
        v = (v | (v << 8)) & 0x100f00f00f00f00f;
        v = (v | (v << 4)) & 0x10c30c30c30c30c3;
        v = (v | (v << 2)) & 0x1249249249249249;
        v
    }
    spread(x) | (spread(y) << 1) | (spread(z) << 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Vec3], x: &Vec3, r: Real) -> Vec<u32> {
        (0..points.len() as u32)
            .filter(|&j| (x - points[j as usize]).norm_squared() < r * r)
            .collect()
    }

    fn arb_points() -> impl Strategy<Value = Vec<Vec3>> {
        let near = (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(a, b, c)| Vec3::new(a, b, c));
        // A few far-away particles force the quantile domain and clamping.
        let far = (-1e4..1e4f64, -1e4..1e4f64, -1e4..1e4f64).prop_map(|(a, b, c)| Vec3::new(a, b, c));
        proptest::collection::vec(prop_oneof![9 => near, 1 => far], 0..300)
    }

    proptest! {
        #[test]
        fn grid_equals_brute_force(points in arb_points(), cell in 0.05..0.5f64, probe in (-1.5..1.5f64, -1.5..1.5f64, -1.5..1.5f64)) {
            let mut grid = NeighborGrid::new(cell);
            grid.rebuild(&points);
            let probe = Vec3::new(probe.0, probe.1, probe.2);
            for x in points.iter().take(40).chain(std::iter::once(&probe)) {
                prop_assert_eq!(grid.neighbors_within(x, cell), brute(&points, x, cell));
                prop_assert_eq!(grid.neighbors_within(x, 0.5 * cell), brute(&points, x, 0.5 * cell));
            }
        }

        /// The batched query visits what the plain one does, in the same order, with the same
        /// offsets (dense clusters make rows longer than a batch).
        #[test]
        fn batches_are_the_plain_query(points in arb_points(), cell in 0.05..2.0f64) {
            let mut grid = NeighborGrid::new(cell);
            grid.rebuild(&points);
            let mut batch = NeighbourBatch::default();
            for x in points.iter().take(40) {
                let mut plain = Vec::new();
                grid.for_each_neighbor(x, cell, |j, d, r2| plain.push((j, d, r2)));
                let mut batched = Vec::new();
                grid.for_each_neighbour_batch(x, cell, &mut batch, |b| {
                    for m in 0..b.len {
                        batched.push((b.index[m], Vec3::new(b.dx[m], b.dy[m], b.dz[m]), b.r2[m]));
                    }
                });
                prop_assert_eq!(&plain, &batched);
            }
        }

        #[test]
        fn morton_permutation_is_a_permutation(points in arb_points()) {
            let mut grid = NeighborGrid::new(0.1);
            grid.rebuild(&points);
            let mut p = grid.morton_permutation(&points);
            p.sort_unstable();
            prop_assert_eq!(p, (0..points.len() as u32).collect::<Vec<_>>());
        }
    }

    #[test]
    fn far_cluster_is_found_after_clamping() {
        // 2000 particles in a unit box, plus a pair 1 km away: the pair must still see each other.
        let mut points: Vec<Vec3> = (0..2000)
            .map(|i| Vec3::new((i % 13) as f64 * 0.07, (i % 17) as f64 * 0.05, (i % 19) as f64 * 0.04))
            .collect();
        points.push(Vec3::new(1000.0, 0.0, 0.0));
        points.push(Vec3::new(1000.05, 0.0, 0.0));
        let mut grid = NeighborGrid::new(0.1);
        grid.rebuild(&points);
        assert_eq!(grid.neighbors_within(&points[2000], 0.1), vec![2000, 2001]);
        assert!(grid.dims().iter().product::<usize>() <= MIN_CELL_BUDGET.max(8 * points.len()));
    }

    #[test]
    fn morton_code_interleaves() {
        assert_eq!(morton_code(1, 0, 0), 1);
        assert_eq!(morton_code(0, 1, 0), 2);
        assert_eq!(morton_code(0, 0, 1), 4);
        assert_eq!(morton_code(3, 0, 0), 0b1001);
    }

    #[test]
    fn non_finite_positions_do_not_panic() {
        let points = vec![
            Vec3::new(f64::NAN, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(f64::INFINITY, 1.0, 0.0),
        ];
        let mut grid = NeighborGrid::new(0.1);
        grid.rebuild(&points);
        assert_eq!(grid.neighbors_within(&Vec3::zeros(), 0.1), vec![1]);
    }
}
