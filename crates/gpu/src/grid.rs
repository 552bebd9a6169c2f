//! The neighbour search on the GPU: the twin of [`loam_base::NeighborGrid`].
//!
//! The CPU chooses the cells ([`NeighborGrid::plan`]: the bounding box, or the bulk's quantile
//! box when a few particles fly far away, and the cell budget), the GPU bins: the cell of every
//! particle and the per-cell counts with atomics (`grid_bin.wgsl`), an exclusive prefix sum into
//! the CSR offsets `cell_start` (`scan.wgsl`, blocks of 256 scanned level by level), a scatter
//! through an atomic cursor per cell (`grid_scatter.wgsl`), an insertion sort of each cell so
//! that the order is the CPU's stable counting sort (`grid_sort.wgsl`), and the positions in
//! cell order (`grid_gather.wgsl`). Queries scan 3 × 3 rows of three cells, as on the CPU
//! (`grid_common.wgsl`).
//!
//! Positions are uploaded as `vec4<f32>` relative to a frame point chosen by the caller (the
//! CPU keeps f64): with the frame inside the domain, f32 keeps about 7 digits of the distance
//! from it, so a particle within ~1e-7 of a cell face may land in the neighbouring cell. Such a
//! particle is still found by every query (the 3 × 3 × 3 scan is one cell wide on each side and
//! the assignment is monotone in the position); only the CSR layout differs from the CPU's.

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::step::group;
use bytemuck::{Pod, Zeroable};
use loam_base::{NeighborGrid, Vec3};

crate::sources::shaders! {
    grid_bin => with_grid {},
    grid_scatter => with_grid {},
    grid_sort => with_grid {},
    grid_gather => with_grid {},
    grid_count => with_grid { "Query" => QueryUniform },
}

/// WGSL shared by the grid kernels and every kernel that queries a grid.
pub(crate) const GRID_COMMON: &str = include_str!("shaders/grid_common.wgsl");

/// WGSL twins of `sph_core::kernel::CubicSpline` (value, derivative, gradient).
pub(crate) const SPH_KERNEL: &str = include_str!("shaders/sph_kernel.wgsl");

/// WGSL twin of `capillary::bezier::BezierCurve::value` (Γ(S) of the bridge and of adhesion).
pub(crate) const BEZIER: &str = include_str!("shaders/bezier.wgsl");

/// Joins WGSL sources behind the `WORKGROUP_SIZE` header and expands their neighbour loops. A line `// @neighbors G k x` opens a
/// loop over the particles of grid `G` (the bindings `G_grid` and `G_cell_start`) in the
/// 3 × 3 × 3 cells around the point `x`, with `k` the index into `G`'s cell-ordered arrays
/// (`G_sorted`, `G_sorted_index`); the line `// @end` closes it. The scan is the twin of
/// `loam_base::NeighborGrid::for_each_neighbor` (three rows of three cells per layer); the
/// body filters by distance. A line `// @grid G b0 b1 b2 [b3]` declares grid `G`'s bindings
/// `G_grid` (the `Grid` uniform), `G_cell_start`, `G_sorted` and, with a fourth number,
/// `G_sorted_index` at those binding numbers (the rest of the line after `//` is a comment).
/// Written once here instead of in every kernel (WGSL cannot pass storage arrays to functions).
pub(crate) fn shader(parts: &[&str]) -> String {
    // The header every assembled module starts with: the workgroup size of the Rust dispatches.
    let mut out = format!("const WORKGROUP_SIZE: u32 = {}u;\n", crate::WORKGROUP_SIZE);
    for part in parts {
        for line in part.lines() {
            let t = line.trim_start();
            if let Some(args) = t.strip_prefix("// @neighbors ") {
                let a: Vec<&str> = args.split_whitespace().collect();
                let (g, k, x) = (a[0], a[1], a[2]);
                out.push_str(&format!(
                    "{{ let {k}_c = cell_coords({x}, {g}_grid); let {k}_dims = {g}_grid.dims.xyz;\n\
                     let {k}_x_lo = select({k}_c.x - 1u, 0u, {k}_c.x == 0u); let {k}_x_hi = min({k}_c.x + 1u, {k}_dims.x - 1u);\n\
                     for (var {k}_iz = select({k}_c.z - 1u, 0u, {k}_c.z == 0u); {k}_iz <= min({k}_c.z + 1u, {k}_dims.z - 1u); {k}_iz = {k}_iz + 1u) {{\n\
                     for (var {k}_iy = select({k}_c.y - 1u, 0u, {k}_c.y == 0u); {k}_iy <= min({k}_c.y + 1u, {k}_dims.y - 1u); {k}_iy = {k}_iy + 1u) {{\n\
                     let {k}_row = {k}_dims.x * ({k}_iy + {k}_dims.y * {k}_iz);\n\
                     for (var {k} = {g}_cell_start[{k}_row + {k}_x_lo]; {k} < {g}_cell_start[{k}_row + {k}_x_hi + 1u]; {k} = {k} + 1u) {{\n"
                ));
            } else if let Some(args) = t.strip_prefix("// @grid ") {
                let args = args.split("//").next().unwrap_or_default();
                let a: Vec<&str> = args.split_whitespace().collect();
                let kinds = [
                    ("var<uniform>", "grid", "Grid"),
                    ("var<storage, read>", "cell_start", "array<u32>"),
                    ("var<storage, read>", "sorted", "array<vec4<f32>>"),
                    ("var<storage, read>", "sorted_index", "array<u32>"),
                ];
                for (binding, (var, name, ty)) in a[1..].iter().zip(kinds) {
                    out.push_str(&format!("@group(0) @binding({binding}) {var} {}_{name}: {ty};\n", a[0]));
                }
            } else if t.starts_with("// @end") {
                out.push_str("} } } }\n");
            } else {
                out.push_str(line);
                out.push('\n');
            }
        }
        out.push('\n');
    }
    out
}

/// The `Grid` uniform of `grid_common.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct GridUniform {
    origin_inv: [f32; 4],
    dims: [u32; 4],
}

impl GridUniform {
    /// A grid of `dims` cells (w: particles) at the origin with unit cells.
    pub(crate) fn zeroed_with_dims(dims: [u32; 4]) -> Self {
        GridUniform {
            origin_inv: [0.0, 0.0, 0.0, 1.0],
            dims,
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct QueryUniform {
    radius: f32,
    queries: u32,
    pad: [u32; 2],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct ScanUniform {
    len: u32,
    pad: [u32; 3],
}

const SCAN_BLOCK: u32 = 256;

/// The grid pipelines, made once per device.
#[derive(Debug)]
pub struct GridKernels {
    bin: Pipeline,
    scan_blocks: Pipeline,
    add_offsets: Pipeline,
    scatter: Pipeline,
    sort: Pipeline,
    gather: Pipeline,
    count: Pipeline,
}

impl GridKernels {
    /// Compiles the grid kernels.
    pub fn new(gpu: &Gpu) -> Result<Self, GpuError> {
        let scan = crate::sources::SCAN;
        Ok(GridKernels {
            bin: gpu.pipeline("grid: bin particles", &wgsl::grid_bin(), "bin_particles")?,
            scan_blocks: gpu.pipeline("grid: scan blocks", scan, "scan_blocks")?,
            add_offsets: gpu.pipeline("grid: add block offsets", scan, "add_block_offsets")?,
            scatter: gpu.pipeline("grid: scatter", &wgsl::grid_scatter(), "scatter_particles")?,
            sort: gpu.pipeline("grid: sort cells", &wgsl::grid_sort(), "sort_cells")?,
            gather: gpu.pipeline("grid: gather positions", &wgsl::grid_gather(), "gather_positions")?,
            count: gpu.pipeline("grid: count neighbours", &wgsl::grid_count(), "count_neighbors")?,
        })
    }
}

/// A grid binned on the GPU. Its buffers stay on the device for the kernels that query it, and
/// are reused by the next [`GpuGrid::rebuild`] of the same particles in the same cells (the
/// step-to-step case), so a step allocates nothing for its grids.
#[derive(Debug)]
pub struct GpuGrid {
    pub(crate) uniform: wgpu::Buffer,
    pub(crate) cell_start: wgpu::Buffer,
    pub(crate) sorted_position: wgpu::Buffer,
    pub(crate) sorted_index: wgpu::Buffer,
    cell_of: wgpu::Buffer,
    particles: usize,
    cells: usize,
    /// The positions it bins (the same buffer at every rebuild).
    source: wgpu::Buffer,
    /// The bind groups of its passes, recorded again at each rebuild.
    passes: GridPasses,
}

impl GpuGrid {
    /// This grid's buffers under the names of a `// @grid` line: the first `N` of `names`
    /// (the `Grid` uniform, the cell starts, the sorted positions, the sorted indices).
    pub(crate) fn named<const N: usize>(&self, names: [&'static str; 4]) -> [(&'static str, &wgpu::Buffer); N] {
        let buffers = [
            &self.uniform,
            &self.cell_start,
            &self.sorted_position,
            &self.sorted_index,
        ];
        std::array::from_fn(|i| (names[i], buffers[i]))
    }
}

/// The binding names of the water's grid in the coupling shaders (`// @grid water …`).
pub(crate) const WATER_GRID: [&str; 4] = ["water_grid", "water_cell_start", "water_sorted", "water_sorted_index"];
/// The binding names of the walls' grid (`// @grid wall …`).
pub(crate) const WALL_GRID: [&str; 4] = ["wall_grid", "wall_cell_start", "wall_sorted", "wall_sorted_index"];
/// The binding names of the soil's grid (`// @grid soil …`).
pub(crate) const SOIL_GRID: [&str; 4] = ["soil_grid", "soil_cell_start", "soil_sorted", "soil_sorted_index"];

#[derive(Debug)]
struct GridPasses {
    cursor: wgpu::Buffer,
    bin: wgpu::BindGroup,
    /// Per scan level: the bind groups of the block scan and of the offset pass, the length
    /// and the block count (the buffers they bind live in the bind groups).
    scan: Vec<(wgpu::BindGroup, wgpu::BindGroup, u64, u64)>,
    scatter: wgpu::BindGroup,
    sort: wgpu::BindGroup,
    gather: wgpu::BindGroup,
}

impl GpuGrid {
    /// Bins the `particles` positions of `positions` (`vec4<f32>`, xyz relative to `frame`,
    /// w a payload the queries read, e.g. the mass) into the cells `plan` chose
    /// ([`NeighborGrid::plan`] or a rebuild on the same positions).
    pub fn build(
        gpu: &Gpu,
        kernels: &GridKernels,
        positions: &wgpu::Buffer,
        particles: usize,
        plan: &NeighborGrid,
        frame: Vec3,
    ) -> Result<GpuGrid, GpuError> {
        Self::rebuild(gpu, kernels, positions, particles, plan, frame, None)
    }

    /// [`GpuGrid::build`], reusing the buffers and bind groups of `previous` when it binned the
    /// same buffer with as many particles into as many cells (made by the same `kernels`).
    pub fn rebuild(
        gpu: &Gpu,
        kernels: &GridKernels,
        positions: &wgpu::Buffer,
        particles: usize,
        plan: &NeighborGrid,
        frame: Vec3,
        previous: Option<GpuGrid>,
    ) -> Result<GpuGrid, GpuError> {
        let dims = plan.dims();
        let cells = dims[0] * dims[1] * dims[2];
        let origin = plan.origin() - frame;
        let to_u32 = |what: &'static str, v: usize| {
            u32::try_from(v).map_err(|_| GpuError::TooMany {
                what,
                count: v as u64,
                limit: u32::MAX as u64,
            })
        };
        let uniform_value = GridUniform {
            origin_inv: [
                origin.x as f32,
                origin.y as f32,
                origin.z as f32,
                (1.0 / plan.binning_cell()) as f32,
            ],
            dims: [
                to_u32("grid cells", dims[0])?,
                to_u32("grid cells", dims[1])?,
                to_u32("grid cells", dims[2])?,
                to_u32("grid particles", particles)?,
            ],
        };
        to_u32("grid cells", cells + 1)?;
        let grid = match previous {
            Some(g) if g.source == *positions && g.particles == particles && g.cells == cells => {
                gpu.queue()
                    .write_buffer(&g.uniform, 0, bytemuck::bytes_of(&uniform_value));
                g
            }
            _ => Self::allocate(gpu, kernels, positions, particles, cells, &uniform_value)?,
        };
        grid.record(gpu, kernels)?;
        Ok(grid)
    }

    fn allocate(
        gpu: &Gpu,
        kernels: &GridKernels,
        positions: &wgpu::Buffer,
        particles: usize,
        cells: usize,
        uniform_value: &GridUniform,
    ) -> Result<GpuGrid, GpuError> {
        let uniform = gpu.uniform("grid", uniform_value);
        let cell_start = gpu.storage("grid cell offsets", 4 * (cells as u64 + 1))?;
        let cursor = gpu.storage("grid cursors", 4 * cells as u64)?;
        let cell_of = gpu.storage("grid cell of each particle", 4 * particles as u64)?;
        let sorted_index = gpu.storage("grid sorted indices", 4 * particles as u64)?;
        let sorted_position = gpu.storage("grid sorted positions", 16 * particles as u64)?;
        let bin = gpu.bind(
            &kernels.bin,
            &[
                ("grid", &uniform),
                ("position", positions),
                ("cell_of", &cell_of),
                ("counts", &cell_start),
            ],
        )?;
        // Exclusive scan of the counts (and a trailing 0) into the offsets, level by level.
        let mut scan = Vec::new();
        let mut sums_of_level: Vec<wgpu::Buffer> = Vec::new();
        let mut len = cells as u64 + 1;
        loop {
            let blocks = len.div_ceil(SCAN_BLOCK as u64);
            let sums = gpu.storage("grid scan block sums", 4 * blocks)?;
            let u = gpu.uniform(
                "scan",
                &ScanUniform {
                    len: len as u32,
                    pad: [0; 3],
                },
            );
            let data = sums_of_level.last().unwrap_or(&cell_start);
            let scan_bind = gpu.bind(
                &kernels.scan_blocks,
                &[("scan", &u), ("data", data), ("block_sums", &sums)],
            )?;
            let add_bind = gpu.bind(
                &kernels.add_offsets,
                &[("scan", &u), ("data", data), ("block_sums", &sums)],
            )?;
            scan.push((scan_bind, add_bind, len, blocks));
            sums_of_level.push(sums);
            if blocks <= 1 {
                break;
            }
            len = blocks;
        }
        let scatter = gpu.bind(
            &kernels.scatter,
            &[
                ("grid", &uniform),
                ("cell_of", &cell_of),
                ("cursor", &cursor),
                ("sorted_index", &sorted_index),
            ],
        )?;
        let sort = gpu.bind(
            &kernels.sort,
            &[
                ("grid", &uniform),
                ("cell_start", &cell_start),
                ("sorted_index", &sorted_index),
            ],
        )?;
        let gather = gpu.bind(
            &kernels.gather,
            &[
                ("grid", &uniform),
                ("position", positions),
                ("sorted_index", &sorted_index),
                ("sorted_position", &sorted_position),
            ],
        )?;
        Ok(GpuGrid {
            uniform,
            cell_start,
            sorted_position,
            sorted_index,
            cell_of,
            particles,
            cells,
            source: positions.clone(),
            passes: GridPasses {
                cursor,
                bin,
                scan,
                scatter,
                sort,
                gather,
            },
        })
    }

    /// Records and submits the binning passes.
    fn record(&self, gpu: &Gpu, kernels: &GridKernels) -> Result<(), GpuError> {
        let (particles, cells, p) = (self.particles as u64, self.cells as u64, &self.passes);
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        encoder.clear_buffer(&self.cell_start, 0, None);
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::NEIGHBOUR_SEARCH, "grid: bin particles"),
            &kernels.bin,
            &p.bin,
            particles,
            WORKGROUP_SIZE,
        )?;
        for (scan_bind, _, len, _) in &p.scan {
            gpu.dispatch(
                &mut encoder,
                Kernel::new(group::NEIGHBOUR_SEARCH, "grid: scan blocks"),
                &kernels.scan_blocks,
                scan_bind,
                *len,
                SCAN_BLOCK,
            )?;
        }
        for (_, add_bind, len, blocks) in p.scan.iter().rev() {
            if *blocks > 1 {
                gpu.dispatch(
                    &mut encoder,
                    Kernel::new(group::NEIGHBOUR_SEARCH, "grid: add block offsets"),
                    &kernels.add_offsets,
                    add_bind,
                    *len,
                    SCAN_BLOCK,
                )?;
            }
        }
        if cells > 0 {
            encoder.copy_buffer_to_buffer(&self.cell_start, 0, &p.cursor, 0, 4 * cells);
        }
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::NEIGHBOUR_SEARCH, "grid: scatter"),
            &kernels.scatter,
            &p.scatter,
            particles,
            WORKGROUP_SIZE,
        )?;
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::NEIGHBOUR_SEARCH, "grid: sort cells"),
            &kernels.sort,
            &p.sort,
            cells,
            WORKGROUP_SIZE,
        )?;
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::NEIGHBOUR_SEARCH, "grid: gather"),
            &kernels.gather,
            &p.gather,
            particles,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// Number of binned particles.
    pub fn len(&self) -> usize {
        self.particles
    }

    /// True when no particle was binned.
    pub fn is_empty(&self) -> bool {
        self.particles == 0
    }

    /// The CSR offsets (`cells + 1` values), read back.
    pub fn cell_starts(&self, gpu: &Gpu) -> Result<Vec<u32>, GpuError> {
        gpu.read_back("grid cell offsets", &self.cell_start, self.cells + 1)
    }

    /// The particle indices in cell order, read back.
    pub fn sorted_indices(&self, gpu: &Gpu) -> Result<Vec<u32>, GpuError> {
        gpu.read_back("grid sorted indices", &self.sorted_index, self.particles)
    }

    /// For every point of `queries` (`vec4<f32>` in the grid's frame), the number of binned
    /// particles closer than `radius` (m, at most the cell side), read back.
    pub fn count_neighbors(
        &self,
        gpu: &Gpu,
        kernels: &GridKernels,
        queries: &wgpu::Buffer,
        query_count: usize,
        radius: f64,
    ) -> Result<Vec<u32>, GpuError> {
        let uniform = gpu.uniform(
            "neighbour query",
            &QueryUniform {
                radius: radius as f32,
                queries: query_count as u32,
                pad: [0; 2],
            },
        );
        let count = gpu.storage("neighbour counts", 4 * query_count as u64)?;
        let bind = gpu.bind(
            &kernels.count,
            &[
                ("query", &uniform),
                ("binned_grid", &self.uniform),
                ("binned_cell_start", &self.cell_start),
                ("binned_sorted", &self.sorted_position),
                ("query_position", queries),
                ("count", &count),
            ],
        )?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::NEIGHBOUR_SEARCH, "grid: count neighbours"),
            &kernels.count,
            &bind,
            query_count as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        gpu.read_back("neighbour counts", &count, query_count)
    }

    /// The cell of every particle, read back.
    pub fn cells_of(&self, gpu: &Gpu) -> Result<Vec<u32>, GpuError> {
        gpu.read_back("grid cells", &self.cell_of, self.particles)
    }
}

/// Cells of side `cell` (m) planned over the box of `positions` padded by two cells and a
/// tenth of its size on each side, so that the particles of a resident state stay inside for
/// a while (a particle that leaves is clamped into a border cell: exact, only slower).
pub(crate) fn padded_plan(cell: f64, positions: &[Vec3]) -> NeighborGrid {
    let mut plan = NeighborGrid::new(cell);
    let Some(first) = positions.first() else {
        plan.plan(&[]);
        return plan;
    };
    let (mut lo, mut hi) = (*first, *first);
    for x in positions {
        lo = lo.inf(x);
        hi = hi.sup(x);
    }
    let margin = Vec3::repeat(2.0 * cell) + (hi - lo) * 0.1;
    let mut padded = positions.to_vec();
    padded.push(lo - margin);
    padded.push(hi + margin);
    plan.plan(&padded);
    plan
}

/// Positions as `vec4<f32>` relative to `frame`, with `payload[i]` in w.
pub fn pack_positions(positions: &[Vec3], payload: &[f64], frame: Vec3) -> Vec<[f32; 4]> {
    positions
        .iter()
        .zip(payload)
        .map(|(x, w)| {
            let d = x - frame;
            [d.x as f32, d.y as f32, d.z as f32, *w as f32]
        })
        .collect()
}
