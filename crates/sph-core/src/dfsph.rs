//! The two pressure solves of divergence-free SPH ([Bender 2015], [Bender 2017]) on neighbour
//! lists built once per step and reused by every iteration, with [Akinci 2012] walls.
//!
//! With `α_i` the DFSPH factor ([Bender 2017] eq. 11, m⁵/kg; [`factor`]),
//!
//! * the **constant-density solve** ([Bender 2017] Algorithm 3) iterates, on the velocities `v*`
//!   after the non-pressure forces, `ρ*_i = ρ_i + Δt Dρ_i/Dt(v*)`,
//!   `κ_i = max(ρ*_i − ρ0, 0) α_i / Δt²` and `v*_i += Δt a_i(κ)` until the average compression
//!   `⟨max(ρ*_i − ρ0, 0)⟩ / ρ0` is at most its tolerance (at least two iterations);
//! * the **divergence-free solve** ([Bender 2017] Algorithm 2) iterates
//!   `κ^v_i = max(Dρ_i/Dt, 0) α_i / Δt` and `v_i += Δt a_i(κ^v)` until
//!   `⟨max(Dρ_i/Dt, 0)⟩ Δt / ρ0` is at most its tolerance (at least one iteration); a particle
//!   with fewer than [`MIN_NEIGHBOURS_FOR_DIVERGENCE`] neighbours (at a free surface) is left out,
//!
//! where `Dρ_i/Dt = Σ_j m_j (v_i − v_j)·∇W_ij + Σ_b Ψ_b v_i·∇W_ib` (the SPH continuity equation, walls
//! at rest; [`density_rate`]) and the pressure acceleration of a stiffness field `κ` (m²/s²) is
//! `a_i = −Σ_j m_j (κ_i/ρ_i + κ_j/ρ_j) ∇W_ij − Σ_b Ψ_b (κ_i/ρ_i) ∇W_ib` ([Bender 2017] §3;
//! the wall term mirrors the particle's own pressure as [Akinci 2012] eq. 10 does). Only
//! compression is corrected (`max(…, 0)`): a free surface is not pulled together.
//!
//! Warm start ([Bender 2017]; a share of one half, [`WARM_START_SHARE`]): each solve begins by applying, where the particle is
//! compressed now, half of the stiffness it summed over its iterations in the previous step,
//! rescaled to the new `Δt`. Units: SI.

use crate::kernel::CubicSpline;
use loam_base::grid::NeighbourBatch;
use loam_base::{BoundarySet, NeighborGrid, Real, SolveRanks, Vec3};
use rayon::prelude::*;

/// Particles with fewer water and wall neighbours than this are left out of the divergence
/// solve, as SPlisHSPlasH does in 3D: their density estimate is deficient (a free surface), so
/// a divergence there is not a compression.
pub const MIN_NEIGHBOURS_FOR_DIVERGENCE: usize = 20;

/// The warm start's share of the previous step's stiffness, in both solves. SPlisHSPlasH 2.19
/// starts its divergence-free solve from this share and its constant-density solve from the
/// whole previous stiffness, but its memory leaves the warm start out where loam's includes it
/// (`iterate`); with loam's memory a share of 1 made the dam break's step collapse
/// (benches/README, issue 13).
pub const WARM_START_SHARE: Real = 0.5;

/// Particles per chunk of [`Neighbourhoods`]: each chunk is filled by one task, into buffers
/// kept from step to step.
const CHUNK: usize = 512;

/// A stored `m_j ∇W_ij` (kg/m⁴), in f32: the lists are read twice per solve
/// iteration, and at 16 bytes a water entry (index and gradient) instead of 32 the iterations
/// move half the memory. The gradient is computed in f64 and rounded once (relative error
/// 6e-8, far below the solves' tolerances); every sum over it is accumulated in f64. Rounding is
/// odd-symmetric, so the stored pair gradients stay exactly antisymmetric and the pressure
/// accelerations still exchange momentum without creating any.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StoredGradient([f32; 3]);

impl StoredGradient {
    fn new(gradient: &Vec3) -> Self {
        StoredGradient([gradient.x as f32, gradient.y as f32, gradient.z as f32])
    }

    /// The gradient in f64, kg/m⁴.
    #[inline]
    pub fn get(&self) -> Vec3 {
        let [x, y, z] = self.0;
        Vec3::new(x as Real, y as Real, z as Real)
    }
}

/// One water neighbour `j` of a particle: its index and `m_j ∇W_ij` (kg/m⁴).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WaterNeighbour {
    /// The neighbour's index among the water particles.
    pub index: u32,
    /// `m_j ∇W_ij`, kg/m⁴.
    pub mass_gradient: StoredGradient,
}

/// The kernel values and gradients of a [`NeighbourBatch`], by component: evaluated in one
/// loop over the batch ([`CubicSpline::value_and_gradient`] for each pair, bit for bit), which
/// the compiler can vectorise.
#[derive(Debug, Clone, Copy)]
struct KernelBatch {
    value: [Real; NeighbourBatch::CAPACITY],
    gradient_x: [Real; NeighbourBatch::CAPACITY],
    gradient_y: [Real; NeighbourBatch::CAPACITY],
    gradient_z: [Real; NeighbourBatch::CAPACITY],
}

impl Default for KernelBatch {
    fn default() -> Self {
        let zeros = [0.0; NeighbourBatch::CAPACITY];
        KernelBatch {
            value: zeros,
            gradient_x: zeros,
            gradient_y: zeros,
            gradient_z: zeros,
        }
    }
}

impl KernelBatch {
    #[inline]
    fn evaluate(&mut self, kernel: &CubicSpline, batch: &NeighbourBatch) {
        for m in 0..batch.len.next_multiple_of(4).min(NeighbourBatch::CAPACITY) {
            let d = Vec3::new(batch.dx[m], batch.dy[m], batch.dz[m]);
            let (value, gradient) = kernel.value_and_gradient(&d, batch.r2[m]);
            self.value[m] = value;
            (self.gradient_x[m], self.gradient_y[m], self.gradient_z[m]) = (gradient.x, gradient.y, gradient.z);
        }
    }

    #[inline]
    fn gradient(&self, m: usize) -> Vec3 {
        Vec3::new(self.gradient_x[m], self.gradient_y[m], self.gradient_z[m])
    }
}

/// The neighbour rows of [`CHUNK`] consecutive particles.
#[derive(Debug, Clone, Default)]
struct Chunk {
    water_start: Vec<u32>,
    water: Vec<WaterNeighbour>,
}

/// Each water particle's water neighbours within the support with `m_j ∇W_ij` (kg/m⁴), in
/// compressed rows (by chunks of particles), and its walls' `Σ_b Ψ_b ∇W_ib` (kg/m⁴,
/// `Ψ_b = ρ0 V_b`). Built once per step: the positions do not move during the solves.
///
/// The build also sums, per particle, the kernel over the same pairs in the same order as the
/// density summation does (`Σ_j m_j W_ij`, itself included, and `Σ_b V_b W_ib`), so that the
/// step's density comes from this one pass over the grid ([`crate::density::fluid_fields_from_sums`]).
#[derive(Debug, Clone, Default)]
pub struct Neighbourhoods {
    len: usize,
    chunks: Vec<Chunk>,
    /// `Σ_j m_j W_ij` of each particle, kg/m³.
    water_kernel_sums: Vec<Real>,
    /// `Σ_b V_b W_ib` of each particle (dimensionless).
    wall_kernel_sums: Vec<Real>,
    /// `Σ_b Ψ_b ∇W_ib` of each particle, kg/m⁴: the walls are at rest and every sum over them
    /// in the solves is linear in the gradient, so the sum is all they need.
    wall_gradient_sums: Vec<Vec3>,
    /// The number of wall neighbours of each particle.
    wall_counts: Vec<u32>,
    /// The water sums of each particle's DFSPH factor, from the stored gradients.
    factor_sums: Vec<FactorSums>,
}

/// The water neighbours' part of a DFSPH factor's denominator ([`factor`]): `Σ_j m_j∇W_ij` and
/// `Σ_j |m_j∇W_ij|²` (kg/m⁴, kg²/m⁸), summed in the list's order from the stored gradients.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FactorSums {
    gradient_sum: Vec3,
    square_sum: Real,
}

impl FactorSums {
    #[inline]
    fn add(&mut self, mass_gradient: &Vec3) {
        self.gradient_sum += mass_gradient;
        self.square_sum += mass_gradient.norm_squared();
    }

    /// The factor `α_i` (m⁵/kg) of a particle of density `density` (kg/m³) whose walls give
    /// `wall_gradient_sum` (kg/m⁴): [`factor`]'s formula.
    pub fn factor(&self, density: Real, wall_gradient_sum: &Vec3) -> Real {
        let denominator = (self.gradient_sum + wall_gradient_sum).norm_squared() + self.square_sum;
        if denominator > Real::EPSILON * density * density {
            density / denominator
        } else {
            0.0
        }
    }
}

impl Neighbourhoods {
    /// The neighbourhoods of `positions` (masses `mass`, kg) in `grid` (built on `positions`
    /// with a cell of at least the support), and of the walls with `boundary` (volumes filled,
    /// [`crate::akinci::boundary_volumes`]) in their grid; `rest_density` in kg/m³.
    pub fn build(
        kernel: &CubicSpline,
        positions: &[Vec3],
        mass: &[Real],
        grid: &NeighborGrid,
        boundary: Option<(&BoundarySet, &NeighborGrid)>,
        rest_density: Real,
    ) -> Self {
        let mut out = Neighbourhoods::default();
        out.rebuild(kernel, positions, mass, grid, boundary, rest_density);
        out
    }

    /// [`Neighbourhoods::build`] into the buffers of the last step.
    pub fn rebuild(
        &mut self,
        kernel: &CubicSpline,
        positions: &[Vec3],
        mass: &[Real],
        grid: &NeighborGrid,
        boundary: Option<(&BoundarySet, &NeighborGrid)>,
        rest_density: Real,
    ) {
        let support = kernel.support_radius();
        let n = positions.len();
        self.len = n;
        self.chunks.resize_with(n.div_ceil(CHUNK), Chunk::default);
        self.water_kernel_sums.resize(n, 0.0);
        self.wall_kernel_sums.resize(n, 0.0);
        self.wall_gradient_sums.resize(n, Vec3::zeros());
        self.wall_counts.resize(n, 0);
        self.factor_sums.resize(n, FactorSums::default());
        self.chunks
            .par_iter_mut()
            .zip(positions.par_chunks(CHUNK))
            .zip(self.water_kernel_sums.par_chunks_mut(CHUNK))
            .zip(self.wall_kernel_sums.par_chunks_mut(CHUNK))
            .zip(self.wall_gradient_sums.par_chunks_mut(CHUNK))
            .zip(self.wall_counts.par_chunks_mut(CHUNK))
            .zip(self.factor_sums.par_chunks_mut(CHUNK))
            .for_each(
                |((((((chunk, xs), water_sums), wall_sums), wall_gradients), wall_counts), factor_sums)| {
                    chunk.water.clear();
                    chunk.water_start.clear();
                    chunk.water_start.push(0);
                    let (mut batch, mut kernels) = (NeighbourBatch::default(), KernelBatch::default());
                    let walls = wall_sums.iter_mut().zip(wall_gradients).zip(wall_counts);
                    for (((x, water_sum), ((wall_sum, wall_gradient), wall_count)), factor_out) in
                        xs.iter().zip(water_sums).zip(walls).zip(factor_sums)
                    {
                        let mut sum: Real = 0.0;
                        let mut factor_sums = FactorSums::default();
                        grid.for_each_neighbour_batch(x, support, &mut batch, |batch| {
                            kernels.evaluate(kernel, batch);
                            for m in 0..batch.len {
                                let j = batch.index[m];
                                let mass_j = mass[j as usize];
                                sum += mass_j * kernels.value[m];
                                if batch.r2[m] > 0.0 {
                                    let mass_gradient = StoredGradient::new(&(kernels.gradient(m) * mass_j));
                                    factor_sums.add(&mass_gradient.get());
                                    chunk.water.push(WaterNeighbour {
                                        index: j,
                                        mass_gradient,
                                    });
                                }
                            }
                        });
                        *water_sum = sum;
                        let (mut volume_sum, mut gradient_sum, mut count): (Real, Vec3, u32) = (0.0, Vec3::zeros(), 0);
                        if let Some((b, wall_grid)) = boundary {
                            wall_grid.for_each_neighbour_batch(x, support, &mut batch, |batch| {
                                kernels.evaluate(kernel, batch);
                                for m in 0..batch.len {
                                    let volume = b.volume[batch.index[m] as usize];
                                    volume_sum += volume * kernels.value[m];
                                    gradient_sum += kernels.gradient(m) * (rest_density * volume);
                                }
                                count += batch.len as u32;
                            });
                        }
                        (*wall_sum, *wall_gradient, *wall_count) = (volume_sum, gradient_sum, count);
                        *factor_out = factor_sums;
                        chunk.water_start.push(chunk.water.len() as u32);
                    }
                },
            );
    }

    /// Per particle, `Σ_j m_j W_ij` (kg/m³, itself included) and `Σ_b V_b W_ib` of the last
    /// build: the density summation's sums, bit for bit.
    pub fn kernel_sums(&self) -> (&[Real], &[Real]) {
        (&self.water_kernel_sums, &self.wall_kernel_sums)
    }

    /// The number of particles.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Particle `i`'s water neighbours `j` with `m_j ∇W_ij` (its offsets `x_i − x_j` are the
    /// positions' difference, bit for bit the grid's).
    #[inline]
    pub fn water_of(&self, i: usize) -> &[WaterNeighbour] {
        let (c, k) = (&self.chunks[i / CHUNK], i % CHUNK);
        &c.water[c.water_start[k] as usize..c.water_start[k + 1] as usize]
    }

    /// Particle `i`'s DFSPH factor `α_i` (m⁵/kg) at density `density` (kg/m³): [`factor`] from
    /// the sums of the build, bit for bit, without another pass over the lists.
    #[inline]
    pub fn factor(&self, i: usize, density: Real) -> Real {
        self.factor_sums[i].factor(density, &self.wall_gradient_sums[i])
    }

    /// `Σ_b Ψ_b ∇W_ib` of particle `i`'s wall neighbours, kg/m⁴.
    #[inline]
    pub fn wall_gradient_sum(&self, i: usize) -> Vec3 {
        self.wall_gradient_sums[i]
    }

    /// Particle `i`'s neighbours, water and walls (itself not counted).
    pub fn neighbour_count(&self, i: usize) -> usize {
        self.water_of(i).len() + self.wall_counts[i] as usize
    }
}

/// The DFSPH factor `α_i = ρ_i / (|Σ_j m_j∇W_ij + Σ_b Ψ_b∇W_ib|² + Σ_j |m_j∇W_ij|²)`
/// ([Bender 2017] eq. 11 with [Akinci 2012] walls), m⁵/kg: the stiffness per density error of
/// one Jacobi step, from the water neighbours and the walls' `Σ_b Ψ_b∇W_ib` (kg/m⁴). 0 for a
/// particle without neighbours (nothing to push against).
pub fn factor(density: Real, water: &[WaterNeighbour], wall_gradient_sum: &Vec3) -> Real {
    let mut sums = FactorSums::default();
    for n in water {
        sums.add(&n.mass_gradient.get());
    }
    sums.factor(density, wall_gradient_sum)
}

/// `Dρ_i/Dt = Σ_j m_j (v_i − v_j)·∇W_ij + Σ_b Ψ_b v_i·∇W_ib` (the continuity equation with walls
/// at rest, [Bender 2017] §3), kg/(m³ s).
pub fn density_rate(neighbours: &Neighbourhoods, i: usize, velocity: &[Vec3]) -> Real {
    let vi = velocity[i];
    let water: Real = neighbours
        .water_of(i)
        .iter()
        .map(|n| (vi - velocity[n.index as usize]).dot(&n.mass_gradient.get()))
        .sum();
    let walls = vi.dot(&neighbours.wall_gradient_sum(i));
    water + walls
}

/// The pressure acceleration of a stiffness field `κ` (m²/s²) on particle `i`, given as
/// `kappa_over_density[j] = κ_j/ρ_j` (m⁵/(kg s²); one division per particle, not per pair),
/// `a_i = −Σ_j m_j (κ_i/ρ_i + κ_j/ρ_j) ∇W_ij − Σ_b Ψ_b (κ_i/ρ_i) ∇W_ib` ([Bender 2017] §3), m/s².
pub fn pressure_acceleration(neighbours: &Neighbourhoods, i: usize, kappa_over_density: &[Real]) -> Vec3 {
    let own = kappa_over_density[i];
    let mut a = Vec3::zeros();
    for n in neighbours.water_of(i) {
        a -= n.mass_gradient.get() * (own + kappa_over_density[n.index as usize]);
    }
    a - neighbours.wall_gradient_sum(i) * own
}

/// Tolerances and iteration limits of the two solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveSettings {
    /// The largest average compression `⟨max(ρ*_i − ρ0, 0)⟩ / ρ0` the constant-density solve
    /// accepts (dimensionless; 5e-4 is 0.05 %).
    pub density_tolerance: Real,
    /// The largest average `⟨max(Dρ_i/Dt, 0)⟩ Δt / ρ0` the divergence-free solve accepts
    /// (dimensionless; 1e-3 is 0.1 %).
    pub divergence_tolerance: Real,
    /// Iterations of the constant-density solve at least (2 in [Bender 2017]).
    pub min_density_iterations: u32,
    /// Iterations of either solve at most; the solve reports when it stopped there.
    pub max_iterations: u32,
    /// Whether each solve starts from half its previous stiffness (the warm start).
    pub warm_start: bool,
}

impl Default for SolveSettings {
    fn default() -> Self {
        SolveSettings {
            density_tolerance: 5e-4,
            divergence_tolerance: 1e-3,
            min_density_iterations: 2,
            max_iterations: 100,
            warm_start: true,
        }
    }
}

/// How a solve ended: iterations, the error reached (in the units of its tolerance) and
/// whether it reached the tolerance.
pub use loam_base::SolveOutcome as SolveReport;

/// The solves' memory between steps: the factors of the current step and the stiffness each
/// solve summed in the last one (for the warm start), per particle.
#[derive(Debug, Clone, Default)]
pub struct PressureSolver {
    factors: Vec<Real>,
    /// `Σ κ Δt²` of the last constant-density solve, m².
    density_stiffness: Vec<Real>,
    /// `Σ κ^v Δt` of the last divergence-free solve, m²/s.
    divergence_stiffness: Vec<Real>,
    /// The step of the last constant-density solve, s (0 before the first).
    density_dt: Real,
    /// The iterations' per-particle buffers, kept from solve to solve.
    scratch: Scratch,
    /// The other ranks of this step, in a run over several processes
    /// ([`PressureSolver::set_ranks`]).
    ranks: Option<std::sync::Arc<dyn SolveRanks>>,
}

/// The per-particle buffers of a solve's iterations ([`iterate`]): the stiffness summed so far,
/// the stiffness of the current iteration and the same over the density.
#[derive(Debug, Clone, Default)]
struct Scratch {
    total: Vec<Real>,
    kappa: Vec<Real>,
    kappa_over_density: Vec<Real>,
}

impl PressureSolver {
    /// Links the solves to the other ranks of a run over several processes, for this step
    /// (`None`: one process): the error is the average over every rank's own particles, and
    /// the ghosts' velocities are their owners' after each update.
    pub fn set_ranks(&mut self, ranks: Option<std::sync::Arc<dyn SolveRanks>>) {
        self.ranks = ranks;
    }

    /// Computes this step's factors from the densities (kg/m³). Forgets the warm start when
    /// the number of particles changed.
    pub fn prepare(&mut self, neighbours: &Neighbourhoods, density: &[Real]) {
        let n = neighbours.len();
        self.factors = (0..n)
            .into_par_iter()
            .map(|i| neighbours.factor(i, density[i]))
            .collect();
        for memory in [&mut self.density_stiffness, &mut self.divergence_stiffness] {
            if memory.len() != n {
                *memory = vec![0.0; n];
            }
        }
    }

    /// The pressure of the last constant-density solve, `p_i = κ_i ρ_i` (Pa) with `κ_i` the
    /// stiffness it summed over its iterations (m²/s²): the pressure
    /// whose symmetric SPH gradient `−Σ_j m_j (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij` is the solve's
    /// acceleration ([Bender 2017] §3). 0 before the first solve.
    pub fn pressure(&self, density: &[Real], out: &mut [Real]) {
        let dt = self.density_dt;
        for (i, p) in out.iter_mut().enumerate() {
            let kappa = match self.density_stiffness.get(i) {
                Some(m) if dt > 0.0 => m / (dt * dt),
                _ => 0.0,
            };
            *p = kappa * density[i];
        }
    }

    /// The memory between steps, `[Δt of the last density solve, n, the n density and the n
    /// divergence stiffness sums]` (for checkpoints).
    pub fn memory(&self) -> Vec<Real> {
        let mut out = vec![self.density_dt, self.density_stiffness.len() as Real];
        out.extend_from_slice(&self.density_stiffness);
        out.extend_from_slice(&self.divergence_stiffness);
        out
    }

    /// The stiffness sums of [`PressureSolver::memory`] per particle: `[density, divergence]`
    /// for each, interleaved.
    pub fn particle_memory(&self) -> Vec<Real> {
        self.density_stiffness
            .iter()
            .zip(&self.divergence_stiffness)
            .flat_map(|(a, b)| [*a, *b])
            .collect()
    }

    /// Replaces the stiffness sums by `memory` ([`PressureSolver::particle_memory`]'s layout;
    /// empty: none), keeping the last step's Δt; false, and nothing changed, for an odd length.
    pub fn set_particle_memory(&mut self, memory: &[Real]) -> bool {
        if !memory.len().is_multiple_of(2) {
            return false;
        }
        self.density_stiffness = memory.iter().step_by(2).copied().collect();
        self.divergence_stiffness = memory.iter().skip(1).step_by(2).copied().collect();
        true
    }

    /// Restores [`PressureSolver::memory`]; false, and nothing changed, when it is malformed.
    pub fn restore(&mut self, memory: &[Real]) -> bool {
        let [dt, n, rest @ ..] = memory else { return false };
        let n = *n as usize;
        if rest.len() != 2 * n || !(dt.is_finite() && *dt >= 0.0) {
            return false;
        }
        self.density_dt = *dt;
        self.density_stiffness = rest[..n].to_vec();
        self.divergence_stiffness = rest[n..].to_vec();
        true
    }

    /// The particles were reordered, `new[i] = old[permutation[i]]`: the warm-start memory
    /// follows them (the factors are recomputed each step).
    pub fn permute(&mut self, permutation: &[u32]) {
        for memory in [&mut self.density_stiffness, &mut self.divergence_stiffness] {
            if memory.len() == permutation.len() {
                *memory = permutation.iter().map(|&k| memory[k as usize]).collect();
            }
        }
    }

    /// The factors of [`PressureSolver::prepare`], m⁵/kg.
    pub fn factors(&self) -> &[Real] {
        &self.factors
    }

    /// The constant-density solve on the predicted velocities `velocity` (m/s) over the step
    /// `dt` (s). [`PressureSolver::prepare`] must have been called for this step.
    pub fn solve_density(
        &mut self,
        neighbours: &Neighbourhoods,
        density: &[Real],
        velocity: &mut [Vec3],
        dt: Real,
        rest_density: Real,
        settings: &SolveSettings,
    ) -> SolveReport {
        self.density_dt = dt;
        let factors = &self.factors;
        let source = |i: usize, v: &[Vec3]| {
            let predicted = density[i] + dt * density_rate(neighbours, i, v);
            (predicted - rest_density).max(0.0)
        };
        let stiffness = |i: usize, excess: Real| excess * factors[i] / (dt * dt);
        iterate(
            neighbours,
            density,
            velocity,
            dt,
            Solve {
                source: &source,
                stiffness: &stiffness,
                error_scale: 1.0 / rest_density,
                tolerance: settings.density_tolerance,
                min_iterations: settings.min_density_iterations.max(1),
                max_iterations: settings.max_iterations,
                memory: (&mut self.density_stiffness, dt * dt),
                warm_start: settings.warm_start,
                ranks: self.ranks.as_deref(),
            },
            &mut self.scratch,
        )
    }

    /// The divergence-free solve on the velocities `velocity` (m/s) at the start of a step of
    /// `dt` (s). [`PressureSolver::prepare`] must have been called for this step.
    pub fn solve_divergence(
        &mut self,
        neighbours: &Neighbourhoods,
        density: &[Real],
        velocity: &mut [Vec3],
        dt: Real,
        rest_density: Real,
        settings: &SolveSettings,
    ) -> SolveReport {
        let factors = &self.factors;
        let source = |i: usize, v: &[Vec3]| {
            if neighbours.neighbour_count(i) < MIN_NEIGHBOURS_FOR_DIVERGENCE {
                return 0.0;
            }
            density_rate(neighbours, i, v).max(0.0)
        };
        let stiffness = |i: usize, rate: Real| rate * factors[i] / dt;
        iterate(
            neighbours,
            density,
            velocity,
            dt,
            Solve {
                source: &source,
                stiffness: &stiffness,
                error_scale: dt / rest_density,
                tolerance: settings.divergence_tolerance,
                min_iterations: 1,
                max_iterations: settings.max_iterations,
                memory: (&mut self.divergence_stiffness, dt),
                warm_start: settings.warm_start,
                ranks: self.ranks.as_deref(),
            },
            &mut self.scratch,
        )
    }
}

/// One of the two solves: its per-particle source (the clamped density excess or rate), the
/// stiffness that source asks for, and how its error is measured.
struct Solve<'a> {
    source: &'a (dyn Fn(usize, &[Vec3]) -> Real + Sync),
    stiffness: &'a (dyn Fn(usize, Real) -> Real + Sync),
    /// The average source times this is the error.
    error_scale: Real,
    tolerance: Real,
    min_iterations: u32,
    max_iterations: u32,
    /// The summed stiffness of the last step, as `κ × time_power` (so that it does not
    /// depend on the step), and this step's `time_power`; rewritten by every solve.
    memory: (&'a mut Vec<Real>, Real),
    /// Whether the solve starts from a share of the memory.
    warm_start: bool,
    /// The other ranks, in a run over several processes: the error is the average over every
    /// rank's own particles, and the ghosts' velocities are their owners' after each update.
    ranks: Option<&'a dyn SolveRanks>,
}

/// The Jacobi iterations shared by both solves ([Bender 2017] Algorithms 2 and 3).
fn iterate(
    neighbours: &Neighbourhoods,
    density: &[Real],
    velocity: &mut [Vec3],
    dt: Real,
    solve: Solve<'_>,
    scratch: &mut Scratch,
) -> SolveReport {
    let n = neighbours.len();
    let Solve {
        source,
        stiffness,
        error_scale,
        tolerance,
        min_iterations,
        max_iterations,
        memory: (memory, time_power),
        warm_start,
        ranks,
    } = solve;
    let refresh = |v: &mut [Vec3]| {
        if let Some(r) = ranks {
            r.refresh(v);
        }
    };
    // The ghosts' velocities as their owners have them (a ghost's own forces are incomplete
    // at the halo's edge).
    refresh(velocity);
    let Scratch {
        total,
        kappa,
        kappa_over_density,
    } = scratch;
    for buffer in [&mut *total, &mut *kappa, &mut *kappa_over_density] {
        buffer.clear();
        buffer.resize(n, 0.0);
    }
    if warm_start {
        // Only where the particle is compressed now: a surface that has relaxed keeps no push.
        total
            .par_iter_mut()
            .zip(kappa_over_density.par_iter_mut())
            .enumerate()
            .for_each(|(i, (start, start_over_density))| {
                if source(i, velocity) > 0.0 {
                    *start = WARM_START_SHARE * memory[i] / time_power;
                    *start_over_density = *start / density[i];
                }
            });
        apply(neighbours, velocity, dt, kappa_over_density);
        refresh(velocity);
    }
    let mut report = SolveReport {
        iterations: 0,
        error: Real::INFINITY,
        converged: false,
    };
    if n == 0 && ranks.is_none() {
        report.error = 0.0;
        report.converged = true;
        return report;
    }
    loop {
        // The sources and the stiffness they ask for, in one pass; the error from their sum.
        let sum: Real = kappa
            .par_iter_mut()
            .zip(kappa_over_density.par_iter_mut())
            .enumerate()
            .map(|(i, (k, k_rho))| {
                let s = source(i, velocity);
                *k = stiffness(i, s);
                *k_rho = *k / density[i];
                s
            })
            .sum();
        report.error = match ranks {
            None => sum / n as Real * error_scale,
            Some(r) => {
                // Over every rank's own particles.
                let mut totals = [0.0, 0.0];
                for i in (0..n).filter(|&i| r.owns(i)) {
                    totals[0] += source(i, velocity);
                    totals[1] += 1.0;
                }
                r.sum(&mut totals);
                if totals[1] > 0.0 {
                    totals[0] / totals[1] * error_scale
                } else {
                    0.0
                }
            }
        };
        let done = report.error <= tolerance;
        if done && report.iterations >= min_iterations {
            report.converged = true;
            break;
        }
        if report.iterations >= max_iterations {
            break;
        }
        apply(neighbours, velocity, dt, kappa_over_density);
        refresh(velocity);
        for (t, k) in total.iter_mut().zip(kappa.iter()) {
            *t += k;
        }
        report.iterations += 1;
    }
    for (m, t) in memory.iter_mut().zip(total.iter()) {
        *m = t * time_power;
    }
    report
}

/// `v_i += Δt a_i(κ)` for every particle, with `kappa_over_density` = `κ_j/ρ_j` (in place: the
/// acceleration reads only `κ/ρ`).
fn apply(neighbours: &Neighbourhoods, velocity: &mut [Vec3], dt: Real, kappa_over_density: &[Real]) {
    velocity
        .par_iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v += pressure_acceleration(neighbours, i, kappa_over_density) * dt);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::density::update_fluid_fields;
    use crate::params::{Water, WaterParams};
    use loam_base::ParticleSet;
    use loam_base::term::FluidFields;
    use proptest::prelude::*;

    const RADIUS: Real = 0.01;

    fn water() -> Water {
        WaterParams::new(RADIUS, 20.0).validate().unwrap()
    }

    /// An `n³` lattice at `scale` times the rest spacing `2r`, jittered by `jitter` spacings.
    fn block(n: usize, scale: Real, jitter: &[Vec3]) -> Vec<Vec3> {
        let s = 2.0 * RADIUS * scale;
        let mut out = Vec::new();
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = jitter.get(out.len()).copied().unwrap_or_default() * s;
                    out.push(Vec3::new(i as Real, j as Real, k as Real) * s + d);
                }
            }
        }
        out
    }

    /// A floor of wall particles under an `n × n` lattice (two layers, the rest spacing).
    fn floor(n: usize) -> BoundarySet {
        let s = 2.0 * RADIUS;
        let mut walls = Vec::new();
        for layer in 1..=2 {
            for j in -3..(n as i64 + 3) {
                for i in -3..(n as i64 + 3) {
                    walls.push(Vec3::new(i as Real * s, j as Real * s, -(layer as Real) * s));
                }
            }
        }
        BoundarySet::new(walls)
    }

    /// A tank around an `n × n` base: the floor and four side walls `height` layers high, two
    /// layers thick, at the rest spacing.
    fn tank(n: usize, height: usize) -> BoundarySet {
        let s = 2.0 * RADIUS;
        let mut walls = floor(n).position;
        let n = n as i64;
        for k in -2..height as i64 {
            for a in -2..n + 2 {
                for layer in 1..=2 {
                    let z = k as Real * s;
                    let (lo, hi) = (-(layer as Real) * s, (n - 1 + layer) as Real * s);
                    let a = a as Real * s;
                    walls.extend([
                        Vec3::new(lo, a, z),
                        Vec3::new(hi, a, z),
                        Vec3::new(a, lo, z),
                        Vec3::new(a, hi, z),
                    ]);
                }
            }
        }
        BoundarySet::new(walls)
    }

    struct Setup {
        water: Water,
        mass: Vec<Real>,
        density: Vec<Real>,
        neighbours: Neighbourhoods,
    }

    fn setup(positions: Vec<Vec3>, walls: Option<BoundarySet>) -> Setup {
        let water = water();
        let support = water.kernel.support_radius();
        let set = ParticleSet::at_rest(positions, water.particle_mass(), RADIUS);
        let mut grid = NeighborGrid::new(support);
        grid.rebuild(&set.position);
        let walls = walls.map(|mut b| {
            let mut g = NeighborGrid::new(support);
            g.rebuild(&b.position);
            b.volume = crate::akinci::boundary_volumes(&water.kernel, &b.position, &g);
            (b, g)
        });
        let boundary = walls.as_ref().map(|(b, g)| (b, g));
        let mut fields = FluidFields::default();
        update_fluid_fields(&water, &set, &grid, boundary, None, &mut fields);
        let neighbours = Neighbourhoods::build(
            &water.kernel,
            &set.position,
            &set.mass,
            &grid,
            boundary,
            water.rest_density,
        );
        Setup {
            water,
            mass: set.mass,
            density: fields.density,
            neighbours,
        }
    }

    /// The average compression the velocities `v` predict after `dt`, computed here from the
    /// definition (not by the solver).
    fn predicted_compression(s: &Setup, v: &[Vec3], dt: Real) -> Real {
        let n = s.density.len();
        let sum: Real = (0..n)
            .map(|i| (s.density[i] + dt * density_rate(&s.neighbours, i, v) - s.water.rest_density).max(0.0))
            .sum();
        sum / n as Real / s.water.rest_density
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// A uniform translation neither compresses nor expands the water (no walls).
        #[test]
        fn a_translation_has_no_density_rate(
            jitter in prop::collection::vec(prop::array::uniform3(-0.2f64..0.2), 125),
            u in prop::array::uniform3(-3.0f64..3.0),
        ) {
            let jitter: Vec<Vec3> = jitter.iter().map(|a| Vec3::from(*a)).collect();
            let s = setup(block(5, 1.0, &jitter), None);
            let v = vec![Vec3::from(u); s.density.len()];
            let speed = Vec3::from(u).norm().max(1e-3);
            for i in 0..s.density.len() {
                let rate = density_rate(&s.neighbours, i, &v);
                prop_assert!(rate.abs() * RADIUS / speed <= 1e-9 * s.water.rest_density, "{rate}");
            }
        }

        /// Pressure accelerations exchange momentum between particles and create none
        /// (`Σ m_i a_i = 0` without walls), whatever the stiffness field.
        #[test]
        fn pressure_accelerations_conserve_momentum(
            jitter in prop::collection::vec(prop::array::uniform3(-0.2f64..0.2), 125),
            kappa in prop::collection::vec(0.0f64..5.0, 125),
        ) {
            let jitter: Vec<Vec3> = jitter.iter().map(|a| Vec3::from(*a)).collect();
            let s = setup(block(5, 0.98, &jitter), None);
            let kappa_over_density: Vec<Real> = kappa.iter().zip(&s.density).map(|(k, rho)| k / rho).collect();
            let (mut total, mut scale) = (Vec3::zeros(), 0.0);
            for i in 0..s.density.len() {
                let a = pressure_acceleration(&s.neighbours, i, &kappa_over_density) * s.mass[i];
                total += a;
                scale += a.norm();
            }
            prop_assert!(total.norm() <= 1e-12 * scale.max(1e-30), "{} of {}", total.norm(), scale);
        }
    }

    /// The density from the lists' kernel sums is the density summation's, bit for bit, with
    /// walls and with a water porosity (the pore model's superficial density).
    #[test]
    fn density_from_the_lists_is_the_summation() {
        let jitter: Vec<Vec3> = (0..216)
            .map(|k| {
                let t = k as Real;
                Vec3::new((t * 0.37).sin(), (t * 0.71).cos(), (t * 1.13).sin()) * 0.15
            })
            .collect();
        let positions = block(6, 0.99, &jitter);
        let porosity: Vec<Real> = (0..positions.len())
            .map(|k| 0.4 + 0.5 * ((k % 7) as Real / 7.0))
            .collect();
        let s = setup(positions.clone(), Some(floor(6)));
        let water = s.water;
        let support = water.kernel.support_radius();
        let set = ParticleSet::at_rest(positions, water.particle_mass(), RADIUS);
        let mut grid = NeighborGrid::new(support);
        grid.rebuild(&set.position);
        let mut walls = floor(6);
        let mut wall_grid = NeighborGrid::new(support);
        wall_grid.rebuild(&walls.position);
        walls.volume = crate::akinci::boundary_volumes(&water.kernel, &walls.position, &wall_grid);
        for porosity in [None, Some(porosity.as_slice())] {
            let mut summed = FluidFields::default();
            update_fluid_fields(&water, &set, &grid, Some((&walls, &wall_grid)), porosity, &mut summed);
            let (water_sums, wall_sums) = s.neighbours.kernel_sums();
            let mut from_lists = FluidFields::default();
            crate::density::fluid_fields_from_sums(&water, water_sums, wall_sums, porosity, &mut from_lists);
            assert_eq!(summed.density, from_lists.density);
            assert_eq!(summed.pressure, from_lists.pressure);
            assert!(wall_sums.iter().any(|&w| w > 0.1), "the floor is seen");
        }
        // The factors kept from the build are the formula's over the stored lists, bit for bit.
        for i in 0..s.neighbours.len() {
            let n = &s.neighbours;
            let rho = s.density[i];
            assert_eq!(
                n.factor(i, rho),
                factor(rho, n.water_of(i), &n.wall_gradient_sum(i)),
                "particle {i}"
            );
        }
    }

    /// The factor is positive inside the water and 0 for a particle alone.
    #[test]
    fn factor_is_positive_inside_and_zero_alone() {
        let s = setup(block(5, 1.0, &[]), None);
        let centre = 62; // (2, 2, 2)
        assert!(s.neighbours.neighbour_count(centre) > 20);
        let alpha = factor(
            s.density[centre],
            s.neighbours.water_of(centre),
            &s.neighbours.wall_gradient_sum(centre),
        );
        assert!(alpha > 0.0 && alpha.is_finite(), "{alpha}");
        let alone = setup(vec![Vec3::zeros()], None);
        assert_eq!(
            factor(alone.density[0], alone.neighbours.water_of(0), &Vec3::zeros()),
            0.0
        );
    }

    /// A block compressed to 97 % of the rest spacing at rest: the constant-density solve
    /// finds velocities whose predicted compression after the step is within the tolerance
    /// (measured here from the definition), starting from well above it.
    #[test]
    fn a_compressed_block_is_brought_to_the_rest_density() {
        let s = setup(block(8, 0.97, &[]), None);
        let dt = 1e-3;
        let settings = SolveSettings::default();
        let mut v = vec![Vec3::zeros(); s.density.len()];
        let before = predicted_compression(&s, &v, dt);
        assert!(before > 20.0 * settings.density_tolerance, "{before}");
        let mut solver = PressureSolver::default();
        solver.prepare(&s.neighbours, &s.density);
        let report = solver.solve_density(&s.neighbours, &s.density, &mut v, dt, s.water.rest_density, &settings);
        let after = predicted_compression(&s, &v, dt);
        assert!(report.converged, "{report:?}");
        assert!(after <= settings.density_tolerance, "{after} ({report:?})");
        assert!((after - report.error).abs() <= 1e-12, "{after} vs {report:?}");
        // The block is pushed apart: the outer particles move outwards.
        let centre = Vec3::repeat(3.5 * 2.0 * RADIUS * 0.97);
        let outward = block(8, 0.97, &[])
            .iter()
            .zip(&v)
            .filter(|(x, _)| (*x - centre).norm() > 0.06)
            .all(|(x, vi)| vi.dot(&(x - centre)) >= 0.0);
        assert!(outward);
    }

    /// A converging flow in a block at the rest spacing: the divergence-free solve leaves an
    /// average compression rate within its tolerance, from well above it.
    #[test]
    fn a_converging_flow_is_made_divergence_free() {
        let s = setup(block(8, 1.0, &[]), None);
        let dt = 1e-3;
        let settings = SolveSettings::default();
        let centre = Vec3::repeat(3.5 * 2.0 * RADIUS);
        let positions = block(8, 1.0, &[]);
        let mut v: Vec<Vec3> = positions.iter().map(|x| (centre - x) * 10.0).collect();
        let rate = |v: &[Vec3]| -> Real {
            let n = s.density.len();
            let sum: Real = (0..n)
                .filter(|&i| s.neighbours.neighbour_count(i) >= MIN_NEIGHBOURS_FOR_DIVERGENCE)
                .map(|i| density_rate(&s.neighbours, i, v).max(0.0))
                .sum();
            sum / n as Real * dt / s.water.rest_density
        };
        assert!(rate(&v) > 5.0 * settings.divergence_tolerance, "{}", rate(&v));
        let mut solver = PressureSolver::default();
        solver.prepare(&s.neighbours, &s.density);
        let report = solver.solve_divergence(&s.neighbours, &s.density, &mut v, dt, s.water.rest_density, &settings);
        assert!(report.converged, "{report:?}");
        assert!(rate(&v) <= settings.divergence_tolerance, "{} ({report:?})", rate(&v));
    }

    /// With a tolerance it cannot reach in the allowed iterations the solve stops there and
    /// says so, with the (finite) error it reached.
    #[test]
    fn the_iteration_limit_is_reported() {
        let s = setup(block(8, 0.97, &[]), None);
        let settings = SolveSettings {
            density_tolerance: 1e-12,
            max_iterations: 3,
            ..SolveSettings::default()
        };
        let mut v = vec![Vec3::zeros(); s.density.len()];
        let mut solver = PressureSolver::default();
        solver.prepare(&s.neighbours, &s.density);
        let report = solver.solve_density(&s.neighbours, &s.density, &mut v, 1e-3, s.water.rest_density, &settings);
        assert!(!report.converged);
        assert_eq!(report.iterations, 3);
        assert!(
            report.error.is_finite() && report.error > settings.density_tolerance,
            "{report:?}"
        );
    }

    /// How a column settled: solver iterations over all steps (both solves), the largest
    /// speed at the end (m/s), the lowest particle (m) and the largest average compression
    /// after any step.
    struct Settled {
        iterations: u32,
        max_speed: Real,
        lowest: Real,
        worst_compression: Real,
    }

    /// A 6 × 6 × 8 column on a floor under gravity for `steps` steps of `dt` with both solves,
    /// symplectic Euler as in the step: divergence solve, `v += g dt`, density solve,
    /// `x += v dt`.
    fn settle(steps: usize, dt: Real, settings: &SolveSettings) -> Settled {
        let water = water();
        let support = water.kernel.support_radius();
        let mut positions = block(6, 1.0, &[]);
        positions.extend(
            block(6, 1.0, &[])
                .iter()
                .take(72)
                .map(|x| x + Vec3::new(0.0, 0.0, 12.0 * RADIUS)),
        );
        let mut set = ParticleSet::at_rest(positions, water.particle_mass(), RADIUS);
        let mut walls = tank(6, 12);
        let mut wall_grid = NeighborGrid::new(support);
        wall_grid.rebuild(&walls.position);
        walls.volume = crate::akinci::boundary_volumes(&water.kernel, &walls.position, &wall_grid);
        let mut grid = NeighborGrid::new(support);
        let mut fields = FluidFields::default();
        let mut solver = PressureSolver::default();
        let g = Vec3::new(0.0, 0.0, -9.81);
        let mut out = Settled {
            iterations: 0,
            max_speed: 0.0,
            lowest: Real::INFINITY,
            worst_compression: 0.0,
        };
        for _ in 0..steps {
            grid.rebuild(&set.position);
            update_fluid_fields(&water, &set, &grid, Some((&walls, &wall_grid)), None, &mut fields);
            let nh = Neighbourhoods::build(
                &water.kernel,
                &set.position,
                &set.mass,
                &grid,
                Some((&walls, &wall_grid)),
                water.rest_density,
            );
            solver.prepare(&nh, &fields.density);
            let d = solver.solve_divergence(
                &nh,
                &fields.density,
                &mut set.velocity,
                dt,
                water.rest_density,
                settings,
            );
            for v in &mut set.velocity {
                *v += g * dt;
            }
            let p = solver.solve_density(
                &nh,
                &fields.density,
                &mut set.velocity,
                dt,
                water.rest_density,
                settings,
            );
            out.iterations += d.iterations + p.iterations;
            out.worst_compression = out.worst_compression.max(p.error);
            for (x, v) in set.position.iter_mut().zip(&set.velocity) {
                *x += v * dt;
            }
        }
        out.max_speed = set.velocity.iter().map(|v| v.norm()).fold(0.0, Real::max);
        out.lowest = set.position.iter().map(|x| x.z).fold(Real::INFINITY, Real::min);
        out
    }

    /// A column in a tank settling under gravity for 0.2 s: every step ends within the
    /// density tolerance, no particle reaches the floor's wall particles, and the warm start
    /// saves iterations (observed: 349 against 456 over 100 steps).
    #[test]
    fn a_column_settles_in_a_tank_and_the_warm_start_saves_iterations() {
        let run = |warm_start| {
            let settings = SolveSettings {
                warm_start,
                ..SolveSettings::default()
            };
            let settled = settle(100, 2e-3, &settings);
            assert!(settled.worst_compression <= settings.density_tolerance);
            assert!(
                settled.lowest > -2.0 * RADIUS,
                "a particle reached the floor: {}",
                settled.lowest
            );
            assert!(settled.max_speed < 1.0, "{} m/s", settled.max_speed);
            settled.iterations
        };
        let (cold, warm) = (run(false), run(true));
        assert!((warm as Real) < 0.9 * cold as Real, "warm {warm}, cold {cold}");
    }

    /// Water falling onto a floor for one step: the walls take part in the solve (without
    /// them a uniform fall compresses nothing), which slows the bottom layer and leaves the
    /// predicted compression within the tolerance.
    #[test]
    fn walls_push_back() {
        let s = setup(block(6, 1.0, &[]), Some(floor(6)));
        let dt = 2e-3;
        let settings = SolveSettings::default();
        let mut v = vec![Vec3::new(0.0, 0.0, -1.0); s.density.len()];
        assert!(predicted_compression(&s, &v, dt) > 5.0 * settings.density_tolerance);
        let mut solver = PressureSolver::default();
        solver.prepare(&s.neighbours, &s.density);
        let report = solver.solve_density(&s.neighbours, &s.density, &mut v, dt, s.water.rest_density, &settings);
        assert!(report.converged, "{report:?}");
        assert!(predicted_compression(&s, &v, dt) <= settings.density_tolerance);
        let bottom = v[..36].iter().map(|vi| vi.z).sum::<Real>() / 36.0;
        assert!(bottom > -0.95, "the bottom layer still falls at {bottom} m/s");
    }
}
