//! The two pressure solves of `sph.dfsph` on the GPU (`shaders/dfsph.wgsl`): the twins of
//! [`sph_core::dfsph::PressureSolver`] — the factors, the divergence-free solve and the
//! constant-density solve with their warm starts ([Bender 2017] Algorithms 2 and 3, [Akinci 2012]
//! walls) — on water already on the device (positions with their masses, velocities,
//! densities, the water grid and the wall grid).
//!
//! **Convergence without a read-back per iteration.** Each iteration's `stiffness` pass writes
//! one partial sum of the sources per workgroup; the host reads those back (one small copy and
//! one wait) only every [`GpuPressureSolver::check_every`] iterations from the minimum on, and
//! at the iteration limit, and queues the iterations in between without waiting. With
//! `check_every = 1` the solve stops where the CPU's does; with `k` it takes at most `k − 1`
//! iterations more, each of which only lowers the error further. The water step
//! ([`crate::GpuWater`]) runs them at stages 2b and 4c, with or without grains in the water
//! (the coupling terms read the pressure field the solve leaves at 2b, `κρ`, as on the CPU).

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::density::EmptyGrid;
use crate::grid::{GpuGrid, WALL_GRID, WATER_GRID};
use bytemuck::{Pod, Zeroable};
use loam_base::{Real, SolveOutcome, Vec3};
use sph_core::Water;
use sph_core::dfsph::{MIN_NEIGHBOURS_FOR_DIVERGENCE, SolveSettings, WARM_START_SHARE};

crate::sources::shaders! {
    dfsph => with_grid { "Dfsph" => DfsphUniform },
}

/// The stage the solves' kernels report under (the term's id).
const GROUP: &str = sph_core::Dfsph::ID;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct DfsphUniform {
    kernel: [f32; 4],
    solve: [f32; 4],
    flags: [u32; 4],
    gravity: [f32; 4],
}

/// Which of the two solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PressureSolve {
    /// The constant-density solve on the predicted velocities ([Bender 2017] Algorithm 3).
    Density,
    /// The divergence-free solve on the velocities at the start of the step (Algorithm 2).
    Divergence,
}

/// The water the solves act on, on the device.
#[derive(Debug, Clone, Copy)]
pub struct DeviceWater<'a> {
    /// The material (kernel, rest density).
    pub water: &'a Water,
    /// `vec4<f32>` per particle: xyz the position in the grid's frame, w the mass (kg).
    pub position: &'a wgpu::Buffer,
    /// `vec4<f32>` per particle: xyz the velocity (m/s), changed in place by the solves.
    pub velocity: &'a wgpu::Buffer,
    /// `f32` per particle: the density (kg/m³) of this step.
    pub density: &'a wgpu::Buffer,
    /// The number of water particles.
    pub particles: usize,
    /// The water grid, built on `position`.
    pub grid: &'a GpuGrid,
    /// The wall grid (payload: volume, m³), if there are walls.
    pub walls: Option<&'a GpuGrid>,
}

/// The solves' pipelines, made once per device.
#[derive(Debug)]
pub struct DfsphKernels {
    factors: Pipeline,
    stiffness: Pipeline,
    warm_start: Pipeline,
    apply: Pipeline,
    finish: Pipeline,
    predict: Pipeline,
    correct: Pipeline,
    pressure_field: Pipeline,
    permute: Pipeline,
    empty: EmptyGrid,
}

impl DfsphKernels {
    /// Compiles the kernels.
    pub fn new(gpu: &Gpu) -> Result<Self, GpuError> {
        let source = wgsl::dfsph();
        let pipeline = |entry| gpu.pipeline("sph.dfsph", &source, entry);
        Ok(DfsphKernels {
            factors: pipeline("factors")?,
            stiffness: pipeline("stiffness")?,
            warm_start: pipeline("warm_start")?,
            apply: pipeline("apply")?,
            finish: pipeline("finish")?,
            predict: pipeline("predict")?,
            correct: pipeline("correct")?,
            pressure_field: pipeline("pressure_field")?,
            permute: pipeline("permute")?,
            empty: EmptyGrid::new(gpu)?,
        })
    }
}

/// The solves' buffers from step to step: the factors and neighbour counts of this step, the
/// stiffness of the iteration and its sum, and each solve's memory for the warm start (the
/// twin of [`sph_core::dfsph::PressureSolver`]'s fields).
#[derive(Debug)]
pub struct GpuPressureSolver {
    /// Iterations between two convergence checks (at least 1).
    pub check_every: u32,
    particles: usize,
    buffers: Option<Buffers>,
    /// The step of the last constant-density solve, s (0 before the first).
    density_dt: Real,
}

#[derive(Debug)]
struct Buffers {
    factor: wgpu::Buffer,
    neighbour_count: wgpu::Buffer,
    kappa: wgpu::Buffer,
    total: wgpu::Buffer,
    /// `Σ κ Δt²` of the last constant-density solve, m².
    density_memory: wgpu::Buffer,
    /// `Σ κ^v Δt` of the last divergence-free solve, m²/s.
    divergence_memory: wgpu::Buffer,
    /// One partial sum of the sources per workgroup of `stiffness`.
    partial: wgpu::Buffer,
    workgroups: usize,
}

impl GpuPressureSolver {
    /// A solver that checks convergence every `check_every` iterations (0 is taken as 1).
    pub fn new(check_every: u32) -> Self {
        GpuPressureSolver {
            check_every: check_every.max(1),
            particles: 0,
            buffers: None,
            density_dt: 0.0,
        }
    }

    /// Computes this step's factors and neighbour counts (twin of `PressureSolver::prepare`);
    /// forgets the warm start when the number of particles changed.
    pub fn prepare(&mut self, gpu: &Gpu, kernels: &DfsphKernels, w: &DeviceWater<'_>) -> Result<(), GpuError> {
        if w.particles >= 1 << 24 {
            // The particle count travels as an f32 in the uniform (exact below 2²⁴).
            return Err(GpuError::TooMany {
                what: "sph.dfsph: water particles",
                count: w.particles as u64,
                limit: 1 << 24,
            });
        }
        if self.buffers.is_none() || self.particles != w.particles {
            self.buffers = Some(Buffers::new(gpu, w.particles)?);
            self.particles = w.particles;
        }
        let uniform = gpu.uniform("sph.dfsph factors", &uniform(w, 0.0, 1.0, 0.0, PressureSolve::Density));
        let bind = self.bind(gpu, kernels, &kernels.factors, w, &uniform, PressureSolve::Density)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(GROUP, "sph.dfsph factors"),
            &kernels.factors,
            &bind,
            w.particles as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// One solve over the step `dt` (s) with `settings` (twin of
    /// `PressureSolver::{solve_density, solve_divergence}`); [`GpuPressureSolver::prepare`]
    /// must have run for this step. The error is the one of the last check.
    pub fn solve(
        &mut self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        w: &DeviceWater<'_>,
        which: PressureSolve,
        dt: Real,
        settings: &SolveSettings,
    ) -> Result<SolveOutcome, GpuError> {
        if w.particles == 0 {
            return Ok(SolveOutcome {
                iterations: 0,
                error: 0.0,
                converged: true,
            });
        }
        let (time_power, scale, tolerance, min_iterations) = match which {
            PressureSolve::Density => {
                self.density_dt = dt;
                let min = settings.min_density_iterations.max(1);
                (dt * dt, 1.0 / w.water.rest_density, settings.density_tolerance, min)
            }
            PressureSolve::Divergence => (dt, dt / w.water.rest_density, settings.divergence_tolerance, 1),
        };
        let share = if settings.warm_start { WARM_START_SHARE } else { 0.0 };
        let uniform = gpu.uniform("sph.dfsph solve", &uniform(w, dt, time_power, share, which));
        let bind = |p: &Pipeline| self.bind(gpu, kernels, p, w, &uniform, which);
        let (warm, stiffness, apply, finish) = (
            bind(&kernels.warm_start)?,
            bind(&kernels.stiffness)?,
            bind(&kernels.apply)?,
            bind(&kernels.finish)?,
        );
        let items = w.particles as u64;
        let pass = |encoder: &mut wgpu::CommandEncoder, pipeline: &Pipeline, group: &wgpu::BindGroup, label| {
            gpu.dispatch(
                encoder,
                Kernel::new(GROUP, label),
                pipeline,
                group,
                items,
                WORKGROUP_SIZE,
            )
        };
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        pass(&mut encoder, &kernels.warm_start, &warm, "sph.dfsph warm start")?;
        pass(&mut encoder, &kernels.apply, &apply, "sph.dfsph apply")?;
        let mut outcome = SolveOutcome {
            iterations: 0,
            error: Real::INFINITY,
            converged: false,
        };
        loop {
            pass(&mut encoder, &kernels.stiffness, &stiffness, "sph.dfsph stiffness")?;
            let it = outcome.iterations;
            let check = it >= settings.max_iterations
                || (it >= min_iterations && (it - min_iterations).is_multiple_of(self.check_every));
            if check {
                gpu.queue().submit([std::mem::replace(
                    &mut encoder,
                    gpu.device().create_command_encoder(&Default::default()),
                )
                .finish()]);
                outcome.error = self.source_sum(gpu)? / w.particles as Real * scale;
                if outcome.error <= tolerance && it >= min_iterations {
                    outcome.converged = true;
                    break;
                }
                if it >= settings.max_iterations {
                    break;
                }
            }
            pass(&mut encoder, &kernels.apply, &apply, "sph.dfsph apply")?;
            outcome.iterations += 1;
        }
        pass(&mut encoder, &kernels.finish, &finish, "sph.dfsph finish")?;
        gpu.queue().submit([encoder.finish()]);
        Ok(outcome)
    }

    /// The factors of this step, m⁵/kg.
    pub fn factors(&self, gpu: &Gpu) -> Result<Vec<Real>, GpuError> {
        self.read(gpu, "sph.dfsph factors", |b| &b.factor)
    }

    /// The memory of `which` for the next step's warm start: `Σκ Δt²` (m², density) or
    /// `Σκ^v Δt` (m²/s, divergence).
    pub fn memory(&self, gpu: &Gpu, which: PressureSolve) -> Result<Vec<Real>, GpuError> {
        self.read(gpu, "sph.dfsph memory", |b| b.memory(which))
    }

    /// The warm-start memory in the CPU solver's layout (`[Δt, n, Σκ Δt² × n, Σκ^v Δt × n]`,
    /// [`sph_core::dfsph::PressureSolver::memory`]; empty before the first solve), the device's
    /// order undone with `to_host` (a device array into the host's order).
    pub fn memory_for_host(
        &self,
        gpu: &Gpu,
        to_host: impl Fn(Vec<Real>) -> Result<Vec<Real>, GpuError>,
    ) -> Result<Vec<Real>, GpuError> {
        if self.buffers.is_none() || self.density_dt <= 0.0 {
            return Ok(Vec::new());
        }
        let density = to_host(self.memory(gpu, PressureSolve::Density)?)?;
        let divergence = to_host(self.memory(gpu, PressureSolve::Divergence)?)?;
        let mut out = vec![self.density_dt, density.len() as Real];
        out.extend(density);
        out.extend(divergence);
        Ok(out)
    }

    /// Restores [`GpuPressureSolver::memory_for_host`]'s layout for `particles` particles in
    /// the host's order (the device's right after an upload); `false`, and the solves start
    /// cold, when it is empty or for another number of particles.
    pub fn restore_memory(&mut self, gpu: &Gpu, memory: &[Real], particles: usize) -> Result<bool, GpuError> {
        let [dt, n, rest @ ..] = memory else { return Ok(false) };
        if *n as usize != particles || rest.len() != 2 * particles || !(dt.is_finite() && *dt > 0.0) {
            return Ok(false);
        }
        if self.buffers.is_none() || self.particles != particles {
            self.buffers = Some(Buffers::new(gpu, particles)?);
            self.particles = particles;
        }
        let b = self.buffers.as_ref().expect("made above");
        let f32s = |v: &[Real]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let (density, divergence) = rest.split_at(particles);
        gpu.queue()
            .write_buffer(&b.density_memory, 0, bytemuck::cast_slice(&f32s(density)));
        gpu.queue()
            .write_buffer(&b.divergence_memory, 0, bytemuck::cast_slice(&f32s(divergence)));
        self.density_dt = *dt;
        Ok(true)
    }

    /// The pressure of the last constant-density solve, `p_i = κ_i ρ_i` (Pa; twin of
    /// `PressureSolver::pressure`), for the densities `density` (kg/m³).
    pub fn pressure(&self, gpu: &Gpu, density: &[Real]) -> Result<Vec<Real>, GpuError> {
        let dt = self.density_dt;
        let memory = self.memory(gpu, PressureSolve::Density)?;
        Ok(memory
            .iter()
            .zip(density)
            .map(|(m, rho)| if dt > 0.0 { m / (dt * dt) * rho } else { 0.0 })
            .collect())
    }

    /// The constant-density solve of a step (twin of `Projection::project` of `sph.dfsph`):
    /// `v* = v + Δt (F/m + g)` into `predicted` from the velocities of `w`, the solve on it over
    /// `horizon` (s, at least `dt`), and `force` (N, `vec4<f32>` per particle) replaced by the
    /// force that takes each particle to its solved `v*` in the step `dt`.
    #[allow(clippy::too_many_arguments)]
    pub fn project(
        &mut self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        w: &DeviceWater<'_>,
        predicted: &wgpu::Buffer,
        force: &wgpu::Buffer,
        gravity: Vec3,
        dt: Real,
        horizon: Real,
        settings: &SolveSettings,
    ) -> Result<SolveOutcome, GpuError> {
        let mut u = uniform(w, dt, 1.0, 0.0, PressureSolve::Density);
        u.gravity = [gravity.x as f32, gravity.y as f32, gravity.z as f32, dt as f32];
        let uniform = gpu.uniform("sph.dfsph step", &u);
        let on_predicted = DeviceWater {
            velocity: predicted,
            ..*w
        };
        let extra = [("water_velocity", w.velocity), ("force", force)];
        self.dispatch_one(
            gpu,
            kernels,
            &kernels.predict,
            &on_predicted,
            &uniform,
            &extra,
            "sph.dfsph predict",
        )?;
        let outcome = self.solve(
            gpu,
            kernels,
            &on_predicted,
            PressureSolve::Density,
            horizon.max(dt),
            settings,
        )?;
        self.dispatch_one(
            gpu,
            kernels,
            &kernels.correct,
            &on_predicted,
            &uniform,
            &extra,
            "sph.dfsph correct",
        )?;
        Ok(outcome)
    }

    /// Writes `p_i = κ_i ρ_i` of the last constant-density solve into `pressure` (Pa, `f32` per
    /// particle; 0 before the first solve), with the densities of `w`.
    pub fn write_pressure(
        &self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        w: &DeviceWater<'_>,
        pressure: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let dt = self.density_dt;
        let time_power = if dt > 0.0 { dt * dt } else { Real::INFINITY };
        let uniform = gpu.uniform(
            "sph.dfsph pressure",
            &uniform(w, dt, time_power, 0.0, PressureSolve::Density),
        );
        let extra = [("pressure", pressure)];
        self.dispatch_one(
            gpu,
            kernels,
            &kernels.pressure_field,
            w,
            &uniform,
            &extra,
            "sph.dfsph pressure",
        )
    }

    /// The water was reordered on the device, `new[k] = old[sorted_index[k]]`: both memories
    /// follow (twin of `PressureSolver::permute`).
    pub fn permute(&mut self, gpu: &Gpu, kernels: &DfsphKernels, sorted_index: &wgpu::Buffer) -> Result<(), GpuError> {
        let Some(b) = &self.buffers else { return Ok(()) };
        let particles = self.particles;
        let mut u = DfsphUniform::zeroed();
        u.kernel[3] = particles as f32;
        let uniform = gpu.uniform("sph.dfsph permute", &u);
        for which in [PressureSolve::Density, PressureSolve::Divergence] {
            let memory = b.memory(which);
            let bind = gpu.bind(
                &kernels.permute,
                &[
                    ("params", &uniform),
                    ("water_sorted_index", sorted_index),
                    ("memory", memory),
                    ("kappa", &b.kappa),
                ],
            )?;
            let mut encoder = gpu.device().create_command_encoder(&Default::default());
            gpu.dispatch(
                &mut encoder,
                Kernel::new(GROUP, "sph.dfsph permute"),
                &kernels.permute,
                &bind,
                particles as u64,
                WORKGROUP_SIZE,
            )?;
            encoder.copy_buffer_to_buffer(&b.kappa, 0, memory, 0, 4 * particles as u64);
            gpu.queue().submit([encoder.finish()]);
        }
        Ok(())
    }

    /// One dispatch of `pipeline` over the particles of `w`, submitted.
    #[allow(clippy::too_many_arguments)]
    fn dispatch_one(
        &self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        pipeline: &Pipeline,
        w: &DeviceWater<'_>,
        uniform: &wgpu::Buffer,
        extra: &[(&'static str, &wgpu::Buffer)],
        label: &'static str,
    ) -> Result<(), GpuError> {
        let bind = self.bind_with(gpu, kernels, pipeline, w, uniform, PressureSolve::Density, extra)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(GROUP, label),
            pipeline,
            &bind,
            w.particles as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    fn read(
        &self,
        gpu: &Gpu,
        what: &'static str,
        pick: impl Fn(&Buffers) -> &wgpu::Buffer,
    ) -> Result<Vec<Real>, GpuError> {
        let Some(b) = &self.buffers else { return Ok(Vec::new()) };
        let values: Vec<f32> = gpu.read_back(what, pick(b), self.particles)?;
        Ok(values.into_iter().map(Real::from).collect())
    }

    /// The sum of the last `stiffness` pass's sources (the partial sums added in f64).
    fn source_sum(&self, gpu: &Gpu) -> Result<Real, GpuError> {
        let Some(b) = &self.buffers else { return Ok(0.0) };
        let partial: Vec<f32> = gpu.read_back("sph.dfsph error", &b.partial, b.workgroups)?;
        Ok(partial.into_iter().map(Real::from).sum())
    }

    fn bind(
        &self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        pipeline: &Pipeline,
        w: &DeviceWater<'_>,
        uniform: &wgpu::Buffer,
        which: PressureSolve,
    ) -> Result<wgpu::BindGroup, GpuError> {
        self.bind_with(gpu, kernels, pipeline, w, uniform, which, &[])
    }

    /// [`GpuPressureSolver::bind`] with the buffers of the step's entry points (`extra`).
    #[allow(clippy::too_many_arguments)]
    fn bind_with(
        &self,
        gpu: &Gpu,
        kernels: &DfsphKernels,
        pipeline: &Pipeline,
        w: &DeviceWater<'_>,
        uniform: &wgpu::Buffer,
        which: PressureSolve,
        extra: &[(&'static str, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        let b = self.buffers.as_ref().ok_or(GpuError::Wgpu {
            what: "sph.dfsph",
            reason: "a solve before `prepare`".into(),
        })?;
        let memory = b.memory(which);
        let mut bindings = vec![
            ("params", uniform),
            ("position", w.position),
            ("velocity", w.velocity),
            ("density", w.density),
            ("factor", &b.factor),
            ("neighbour_count", &b.neighbour_count),
            ("kappa", &b.kappa),
            ("total", &b.total),
            ("memory", memory),
            ("partial", &b.partial),
        ];
        bindings.extend(w.grid.named::<4>(WATER_GRID));
        bindings.extend(kernels.empty.or_grid::<3>(w.walls, WALL_GRID));
        bindings.extend_from_slice(extra);
        gpu.bind(pipeline, &bindings)
    }
}

impl Buffers {
    /// The warm-start memory of `which`.
    fn memory(&self, which: PressureSolve) -> &wgpu::Buffer {
        match which {
            PressureSolve::Density => &self.density_memory,
            PressureSolve::Divergence => &self.divergence_memory,
        }
    }

    fn new(gpu: &Gpu, particles: usize) -> Result<Self, GpuError> {
        let (x, y) = gpu.workgroups("sph.dfsph", particles as u64, WORKGROUP_SIZE)?;
        let workgroups = x as usize * y as usize;
        let per_particle = |what| gpu.storage(what, 4 * particles as u64);
        Ok(Buffers {
            factor: per_particle("sph.dfsph factors")?,
            neighbour_count: per_particle("sph.dfsph neighbour counts")?,
            kappa: per_particle("sph.dfsph stiffness")?,
            total: per_particle("sph.dfsph summed stiffness")?,
            density_memory: per_particle("sph.dfsph density memory")?,
            divergence_memory: per_particle("sph.dfsph divergence memory")?,
            partial: gpu.storage("sph.dfsph partial sums", 4 * workgroups as u64)?,
            workgroups,
        })
    }
}

/// The solves' uniform: the kernel, the step and the solve.
fn uniform(w: &DeviceWater<'_>, dt: Real, time_power: Real, share: Real, which: PressureSolve) -> DfsphUniform {
    let kernel = w.water.kernel;
    DfsphUniform {
        kernel: [
            kernel.support_radius() as f32,
            kernel.value_at_zero() as f32,
            w.water.rest_density as f32,
            w.particles as f32,
        ],
        solve: [dt as f32, time_power as f32, share as f32, 0.0],
        flags: [
            u32::from(w.walls.is_some_and(|g| !g.is_empty())),
            MIN_NEIGHBOURS_FOR_DIVERGENCE as u32,
            u32::from(which == PressureSolve::Divergence),
            0,
        ],
        gravity: [0.0; 4],
    }
}
