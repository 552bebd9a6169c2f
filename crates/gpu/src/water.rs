//! The water step on the GPU: neighbour search, density and pressure, WCSPH and Akinci forces,
//! the time-step maxima and symplectic Euler, with the state kept on the device between
//! uploads. Twins: the CPU solver's stages 1–5 for the terms `sph.wcsph` or `sph.dfsph` (its
//! divergence-free solve at stage 2b and constant-density solve at 4c, [`crate::dfsph`]) and
//! `sph.akinci_boundary` (`solver::Solver::step`).
//!
//! The host chooses the step from the maxima the GPU reduces (so the bounds are the CPU's own
//! formulas, `sph_core::time_step`), and plans the grid's cells at each upload over the
//! particles' box padded by a margin; particles that leave it are clamped into the border cells,
//! which keeps the search exact (only slower) until the next upload re-plans.

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::density::FluidPrePass;
use crate::dfsph::{DeviceWater, DfsphKernels, GpuPressureSolver, PressureSolve};
use crate::grid::{GpuGrid, WALL_GRID, WATER_GRID, pack_positions, padded_plan};
use crate::step::{StepTerms, group, term_of};
use bytemuck::{Pod, Zeroable};
use loam_base::{NeighborGrid, Real, SolveOutcome, State, Vec3};
use sph_core::Water;

fn no_state() -> GpuError {
    GpuError::Wgpu {
        what: "water step",
        reason: "no state uploaded".into(),
    }
}

crate::sources::shaders! {
    sph_forces => with_grid { "Forces" => ForcesUniform },
    step_reduce => with_grid { "Reduce" => ReduceUniform },
    integrate => with_grid { "Integrate" => IntegrateUniform },
    water_reorder => with_grid { "Reorder" => [u32; 4] },
}

/// What the water step needs from the scene: the material, the WCSPH or DFSPH and the wall
/// parameters.
#[derive(Debug, Clone, Copy)]
pub struct WaterStepConfig {
    /// The water material (kernel, equation of state).
    pub water: Water,
    /// Artificial viscosity `α` of `sph.wcsph` (with `dfsph`: its kinematic viscosity, m²/s).
    pub viscosity: Real,
    /// `sph.dfsph` instead of `sph.wcsph`: its solves.
    pub dfsph: Option<DfsphStepConfig>,
    /// Friction `σ` of `sph.akinci_boundary` (its viscosity acts with `α = σ/2`).
    pub wall_friction: Real,
    /// Gravity, m/s².
    pub gravity: Vec3,
    /// Steps between reorders of the water in cell order (`[solver] reorder_interval`; 0: never),
    /// counted by the state's step index as on the CPU.
    pub reorder_interval: u32,
}

/// The solves of `sph.dfsph` in the water step.
#[derive(Debug, Clone, Copy)]
pub struct DfsphStepConfig {
    /// Tolerances and iteration limits.
    pub settings: sph_core::dfsph::SolveSettings,
    /// Whether the divergence-free solve runs at the start of each step.
    pub divergence_solve: bool,
    /// Iterations between two convergence read-backs ([`GpuPressureSolver::check_every`]).
    pub check_every: u32,
}

/// The iterations between two convergence read-backs of the GPU's DFSPH solves: one read-back
/// costs a queue round trip, an iteration more only lowers the error (`loam-bench-gpu --dfsph`).
pub const DFSPH_CHECK_EVERY: u32 = 2;

/// The terms these kernels run (the GPU registration of the water; see [`crate::GPU_TERMS`]).
pub const TERMS: &[&str] = &[sph_core::Wcsph::ID, sph_core::Dfsph::ID, sph_core::AkinciBoundary::ID];

impl WaterStepConfig {
    /// The water step of a scene: with water and `sph.wcsph` or `sph.dfsph`, else `None`.
    pub fn from_terms(t: &StepTerms<'_>) -> Option<Self> {
        let wcsph = term_of::<sph_core::Wcsph>(t.terms);
        let dfsph = term_of::<sph_core::Dfsph>(t.terms);
        let (viscosity, dfsph) = match (wcsph, dfsph) {
            (Some(w), _) => (w.viscosity(), None),
            (None, Some(d)) => (
                d.kinematic_viscosity(),
                Some(DfsphStepConfig {
                    settings: *d.solve_settings(),
                    divergence_solve: d.divergence_solve(),
                    check_every: DFSPH_CHECK_EVERY,
                }),
            ),
            (None, None) => return None,
        };
        let walls = term_of::<sph_core::AkinciBoundary>(t.terms);
        Some(WaterStepConfig {
            water: t.water?,
            viscosity,
            dfsph,
            wall_friction: walls.map_or(0.0, |w| w.friction()),
            gravity: t.gravity,
            reorder_interval: t.reorder_interval,
        })
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct ForcesUniform {
    kernel: [f32; 4],
    coef: [f32; 4],
    flags: [u32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct ReduceUniform {
    gravity: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct IntegrateUniform {
    gravity_dt: [f32; 4],
    count: [u32; 4],
}

/// The maxima of one step's state (for the time-step bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMaxima {
    /// Largest water speed, m/s.
    pub max_speed: Real,
    /// Largest water acceleration `|F/m + g|`, m/s².
    pub max_acceleration: Real,
    /// False when a velocity or acceleration is not finite (the host then looks for it).
    pub finite: bool,
}

/// The water of a state on the device, and the kernels that step it.
#[derive(Debug)]
pub struct GpuWater {
    config: WaterStepConfig,
    prepass: FluidPrePass,
    forces: Pipeline,
    reduce: Pipeline,
    integrate: Pipeline,
    reorder: Pipeline,
    empty: crate::density::EmptyGrid,
    resident: Option<Resident>,
    dfsph: Option<DfsphState>,
}

/// The DFSPH solves of the water step (configured by [`WaterStepConfig::dfsph`]) and what
/// they keep between steps.
#[derive(Debug)]
struct DfsphState {
    kernels: DfsphKernels,
    solver: GpuPressureSolver,
    /// The step the divergence-free solve looks over: the last step's horizon, s.
    previous_dt: Real,
    /// The outcome of this step's divergence-free solve.
    divergence: Option<SolveOutcome>,
}

/// The CPU solver's default `reorder_interval`, for callers that drive the kernels themselves
/// (benchmarks, tests).
pub const DEFAULT_REORDER_INTERVAL: u32 = 25;

/// Buffers of the uploaded state.
#[derive(Debug)]
struct Resident {
    frame: Vec3,
    plan: NeighborGrid,
    particles: usize,
    position: wgpu::Buffer,
    velocity: wgpu::Buffer,
    force: wgpu::Buffer,
    walls: Option<(wgpu::Buffer, GpuGrid)>,
    fields: Option<crate::GpuFluidFields>,
    /// The water grid of the last [`GpuWater::prepare`].
    grid: Option<GpuGrid>,
    /// Host index of each device particle (the device reorders its water for locality).
    order: wgpu::Buffer,
    /// Buffers the reorder writes into (position, velocity, order), then swapped in; the
    /// second also holds the DFSPH solve's predicted velocities.
    spare: [wgpu::Buffer; 3],
    /// The step index of the state on the device (the uploaded state's, then counted).
    steps: u64,
    /// The maxima reduction's uniform and result (`u32` × 4), made once per upload.
    maxima: (wgpu::Buffer, wgpu::Buffer),
}

/// The device buffers of the uploaded water, for the coupling kernels.
pub(crate) struct WaterView<'a> {
    /// xyz: position in the frame, w: mass.
    pub(crate) position: &'a wgpu::Buffer,
    pub(crate) velocity: &'a wgpu::Buffer,
    pub(crate) force: &'a wgpu::Buffer,
    pub(crate) grid: &'a GpuGrid,
    pub(crate) walls: Option<&'a GpuGrid>,
    pub(crate) fields: &'a crate::GpuFluidFields,
}

impl GpuWater {
    /// Compiles the kernels.
    pub fn new(gpu: &Gpu, config: WaterStepConfig) -> Result<Self, GpuError> {
        Ok(GpuWater {
            config,
            prepass: FluidPrePass::new(gpu)?,
            forces: gpu.pipeline("water forces", &wgsl::sph_forces(), "water_forces")?,
            reduce: gpu.pipeline("step maxima", &wgsl::step_reduce(), "step_maxima")?,
            integrate: gpu.pipeline("integrate", &wgsl::integrate(), "integrate")?,
            reorder: gpu.pipeline("water reorder", &wgsl::water_reorder(), "reorder_water")?,
            empty: crate::density::EmptyGrid::new(gpu)?,
            resident: None,
            dfsph: match config.dfsph {
                Some(c) => Some(DfsphState {
                    kernels: DfsphKernels::new(gpu)?,
                    solver: GpuPressureSolver::new(c.check_every),
                    previous_dt: 0.0,
                    divergence: None,
                }),
                None => None,
            },
        })
    }

    /// `sph.dfsph`'s warm-start memory in the host's order and the CPU solver's layout, for
    /// the solver's term (checkpoints, the next upload); empty without it or before its first
    /// solve.
    pub fn dfsph_memory(&self, gpu: &Gpu) -> Result<Vec<Real>, GpuError> {
        match self.dfsph.as_ref() {
            Some(d) => d.solver.memory_for_host(gpu, |device| self.to_host_order(gpu, device)),
            None => Ok(Vec::new()),
        }
    }

    /// Restores [`GpuWater::dfsph_memory`] after an upload (the device's water is then in the
    /// host's order); `false` where it does not fit the uploaded water (the solves start cold).
    pub fn restore_dfsph_memory(&mut self, gpu: &Gpu, memory: &[Real]) -> Result<bool, GpuError> {
        let particles = self.resident()?.particles;
        match self.dfsph.as_mut() {
            Some(d) => d.solver.restore_memory(gpu, memory, particles),
            None => Ok(false),
        }
    }

    /// The step the DFSPH divergence-free solve looks over at the next step, s (the solver's
    /// `previous_dt` at each upload; then each step's horizon).
    pub fn set_previous_dt(&mut self, dt: Real) {
        if let Some(d) = self.dfsph.as_mut() {
            d.previous_dt = dt;
        }
    }

    /// The outcome of this step's DFSPH divergence-free solve (`None` without `sph.dfsph`).
    pub fn divergence_outcome(&self) -> Option<SolveOutcome> {
        self.dfsph.as_ref().and_then(|d| d.divergence)
    }

    /// Uploads the water of `state`, and its walls with `with_walls` (wall volumes must be
    /// filled, as the solver does when `sph.akinci_boundary` runs), and plans the grid over the
    /// water's box padded by a tenth of its size and two cells.
    pub fn upload(&mut self, gpu: &Gpu, state: &State, with_walls: bool) -> Result<(), GpuError> {
        self.upload_in_frame(gpu, state, with_walls, None).map(|_| ())
    }

    /// [`GpuWater::upload`] with positions relative to `frame` (`None`: the grid's origin);
    /// returns the frame.
    pub fn upload_in_frame(
        &mut self,
        gpu: &Gpu,
        state: &State,
        with_walls: bool,
        frame: Option<Vec3>,
    ) -> Result<Vec3, GpuError> {
        let water = &state.water;
        if water.len() >= 1 << 24 {
            // The kernels receive the particle count as an f32 (exact below 2²⁴).
            return Err(GpuError::TooMany {
                what: "water step: water particles",
                count: water.len() as u64,
                limit: 1 << 24,
            });
        }
        let support = self.config.water.kernel.support_radius();
        let plan = padded_plan(support, &water.position);
        let frame = frame.unwrap_or_else(|| plan.origin());
        let position = gpu.upload("water positions", &pack_positions(&water.position, &water.mass, frame))?;
        let zeros = vec![0.0; water.len()];
        let velocity = gpu.upload(
            "water velocities",
            &pack_positions(&water.velocity, &zeros, Vec3::zeros()),
        )?;
        let force = gpu.storage("water forces", 16 * water.len() as u64)?;
        let walls = if !with_walls || state.boundary.is_empty() {
            None
        } else {
            let b = &state.boundary;
            let mut wall_plan = NeighborGrid::new(support);
            wall_plan.plan(&b.position);
            let buffer = gpu.upload("wall positions", &pack_positions(&b.position, &b.volume, frame))?;
            let grid = GpuGrid::build(gpu, self.prepass.grid_kernels(), &buffer, b.len(), &wall_plan, frame)?;
            Some((buffer, grid))
        };
        self.resident = Some(Resident {
            frame,
            plan,
            particles: water.len(),
            position,
            velocity,
            force,
            walls,
            fields: None,
            grid: None,
            order: gpu.upload("water order", &(0..water.len() as u32).collect::<Vec<u32>>())?,
            spare: [
                gpu.storage("water positions", 16 * water.len() as u64)?,
                gpu.storage("water velocities", 16 * water.len() as u64)?,
                gpu.storage("water order", 4 * water.len() as u64)?,
            ],
            steps: state.step,
            maxima: {
                let g = self.config.gravity;
                let n = water.len() as f32;
                (
                    gpu.uniform(
                        "step maxima",
                        &ReduceUniform {
                            gravity: [g.x as f32, g.y as f32, g.z as f32, n],
                        },
                    ),
                    gpu.storage("step maxima", 16)?,
                )
            },
        });
        Ok(frame)
    }

    fn resident(&self) -> Result<&Resident, GpuError> {
        self.resident.as_ref().ok_or_else(no_state)
    }

    /// Neighbour search, density and pressure, forces and the maxima of the current state.
    pub fn forces_and_maxima(&mut self, gpu: &Gpu) -> Result<StepMaxima, GpuError> {
        self.prepare(gpu)?;
        self.maxima(gpu)
    }

    /// Neighbour search, density and pressure, and the WCSPH and wall forces of the current
    /// state into the force accumulators (overwritten): [`GpuWater::prepare_density`], then
    /// [`GpuWater::prepare_forces`].
    pub fn prepare(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        self.prepare_density(gpu)?;
        self.prepare_forces(gpu)
    }

    /// Stages 0–2: the reorder (every `reorder_interval` steps), the water grid, density and
    /// Tait pressure.
    pub fn prepare_density(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        let cfg = self.config;
        let r = self.resident.as_mut().ok_or_else(no_state)?;
        let n = r.particles;
        let every = u64::from(cfg.reorder_interval);
        if every > 0
            && r.steps.is_multiple_of(every)
            && let Some(previous) = r.grid.as_ref()
        {
            // Stage 0 — locality: the arrays in the previous grid's cell order.
            let uniform = gpu.uniform("water reorder", &[n as u32, 0, 0, 0]);
            let bind = gpu.bind(
                &self.reorder,
                &[
                    ("params", &uniform),
                    ("sorted_index", &previous.sorted_index),
                    ("position", &r.position),
                    ("velocity", &r.velocity),
                    ("order", &r.order),
                    ("out_position", &r.spare[0]),
                    ("out_velocity", &r.spare[1]),
                    ("out_order", &r.spare[2]),
                ],
            )?;
            let mut encoder = gpu.device().create_command_encoder(&Default::default());
            gpu.dispatch(
                &mut encoder,
                Kernel::new(group::REORDER, "water reorder"),
                &self.reorder,
                &bind,
                n as u64,
                WORKGROUP_SIZE,
            )?;
            gpu.queue().submit([encoder.finish()]);
            let [x, v, o] = &mut r.spare;
            std::mem::swap(&mut r.position, x);
            std::mem::swap(&mut r.velocity, v);
            std::mem::swap(&mut r.order, o);
            if let Some(d) = self.dfsph.as_mut() {
                d.solver.permute(gpu, &d.kernels, &previous.sorted_index)?;
            }
        }
        let grid = GpuGrid::rebuild(
            gpu,
            self.prepass.grid_kernels(),
            &r.position,
            n,
            &r.plan,
            r.frame,
            r.grid.take(),
        )?;
        let walls = r.walls.as_ref().map(|(_, g)| g);
        let fields =
            self.prepass
                .density_kernel()
                .run(gpu, &cfg.water, &r.position, n, &grid, walls, r.fields.take())?;
        r.fields = Some(fields);
        r.grid = Some(grid);
        Ok(())
    }

    /// Stage 2b with `sph.dfsph` (its factors and divergence-free solve; the pressure field
    /// becomes the last constant-density solve's, `κρ`, as on the CPU), then the water forces
    /// of stage 3 into the force accumulators (overwritten), after [`GpuWater::prepare_density`].
    pub fn prepare_forces(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        let cfg = self.config;
        let r = self.resident.as_mut().ok_or_else(no_state)?;
        let n = r.particles;
        let (Some(grid), Some(fields)) = (r.grid.as_ref(), r.fields.as_ref()) else {
            return Err(GpuError::Wgpu {
                what: "water step",
                reason: "the water grid and density are not computed yet".into(),
            });
        };
        let walls = r.walls.as_ref().map(|(_, g)| g);
        if let (Some(d), Some(dc)) = (self.dfsph.as_mut(), cfg.dfsph) {
            // Stage 2b — the factors and the divergence-free solve ([Bender 2017] Algorithm 2).
            let w = DeviceWater {
                water: &cfg.water,
                position: &r.position,
                velocity: &r.velocity,
                density: &fields.density,
                particles: n,
                grid,
                walls,
            };
            d.solver.prepare(gpu, &d.kernels, &w)?;
            d.divergence = Some(if dc.divergence_solve && d.previous_dt > 0.0 {
                d.solver.solve(
                    gpu,
                    &d.kernels,
                    &w,
                    PressureSolve::Divergence,
                    d.previous_dt,
                    &dc.settings,
                )?
            } else {
                SolveOutcome {
                    iterations: 0,
                    error: 0.0,
                    converged: true,
                }
            });
            // The pressure the coupling terms read at stage 3 (buoyancy's ∇p).
            d.solver.write_pressure(gpu, &d.kernels, &w, &fields.pressure)?;
        }
        let kernel = cfg.water.kernel;
        let uniform = gpu.uniform(
            "water forces",
            &ForcesUniform {
                kernel: [
                    kernel.support_radius() as f32,
                    kernel.value_at_zero() as f32,
                    kernel.smoothing_length() as f32,
                    cfg.water.speed_of_sound as f32,
                ],
                coef: [
                    cfg.viscosity as f32,
                    (0.5 * cfg.wall_friction) as f32,
                    cfg.water.rest_density as f32,
                    n as f32,
                ],
                flags: [u32::from(walls.is_some()), u32::from(cfg.dfsph.is_some()), 0, 0],
            },
        );
        let mut bindings = vec![
            ("params", &uniform),
            ("position", &r.position),
            ("velocity", &r.velocity),
            ("density", &fields.density),
            ("pressure", &fields.pressure),
            ("force", &r.force),
        ];
        bindings.extend(grid.named::<4>(WATER_GRID));
        bindings.extend(self.empty.or_grid::<3>(walls, WALL_GRID));
        let bind = gpu.bind(&self.forces, &bindings)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(
                match cfg.dfsph {
                    Some(_) => group::DFSPH_WATER_FORCES,
                    None => group::WATER_FORCES,
                },
                "water forces",
            ),
            &self.forces,
            &bind,
            n as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// The maxima of |v| and |F/m + g| over the water, with the forces now on the device
    /// (one read-back).
    pub fn maxima(&self, gpu: &Gpu) -> Result<StepMaxima, GpuError> {
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        let maxima = self.record_maxima(gpu, &mut encoder)?;
        gpu.queue().submit([encoder.finish()]);
        let bits: Vec<u32> = gpu.read_back("step maxima", &maxima, 2)?;
        Ok(Self::maxima_from(&bits))
    }

    /// Records the maxima reduction into `encoder`; returns the buffer it fills (`u32` × 4:
    /// the ordered bits of |v|² and |F/m + g|²).
    pub(crate) fn record_maxima(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<wgpu::Buffer, GpuError> {
        let r = self.resident()?;
        let (uniform, maxima) = &r.maxima;
        encoder.clear_buffer(maxima, 0, None);
        let reduce_bind = gpu.bind(
            &self.reduce,
            &[
                ("params", uniform),
                ("position", &r.position),
                ("velocity", &r.velocity),
                ("force", &r.force),
                ("maxima", maxima),
            ],
        )?;
        gpu.dispatch(
            encoder,
            Kernel::new(group::MAXIMA, "step maxima"),
            &self.reduce,
            &reduce_bind,
            r.particles as u64,
            WORKGROUP_SIZE,
        )?;
        Ok(maxima.clone())
    }

    /// The maxima from the first two values [`GpuWater::record_maxima`] wrote.
    pub(crate) fn maxima_from(bits: &[u32]) -> StepMaxima {
        let [v2, a2] = [f32::from_bits(bits[0]), f32::from_bits(bits[1])];
        StepMaxima {
            max_speed: Real::from(v2).sqrt(),
            max_acceleration: Real::from(a2).sqrt(),
            finite: bits[0] < 0x7f80_0000 && bits[1] < 0x7f80_0000,
        }
    }

    /// Sets every water force on the device to zero (to look at one coupling term alone).
    pub fn clear_forces(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let r = self.resident()?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        encoder.clear_buffer(&r.force, 0, None);
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// The device buffers after [`GpuWater::prepare`].
    pub(crate) fn view(&self) -> Result<WaterView<'_>, GpuError> {
        let r = self.resident()?;
        let not_prepared = || GpuError::Wgpu {
            what: "water step",
            reason: "the water grid and density are not computed yet".into(),
        };
        Ok(WaterView {
            position: &r.position,
            velocity: &r.velocity,
            force: &r.force,
            grid: r.grid.as_ref().ok_or_else(not_prepared)?,
            walls: r.walls.as_ref().map(|(_, g)| g),
            fields: r.fields.as_ref().ok_or_else(not_prepared)?,
        })
    }

    /// The water's material.
    pub fn material(&self) -> &Water {
        &self.config.water
    }

    /// Stage 4c with `sph.dfsph`: the constant-density solve over `horizon` (s, at least
    /// `dt`) on the velocities the step `dt` would reach, its result turned into the water's
    /// forces, and the pressure field `κρ` of the solve. `None` without `sph.dfsph`.
    pub fn project(&mut self, gpu: &Gpu, dt: Real, horizon: Real) -> Result<Option<SolveOutcome>, GpuError> {
        let (Some(d), Some(dc)) = (self.dfsph.as_mut(), self.config.dfsph) else {
            return Ok(None);
        };
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let (Some(grid), Some(fields)) = (r.grid.as_ref(), r.fields.as_ref()) else {
            return Err(GpuError::Wgpu {
                what: "water step",
                reason: "the water grid and density are not computed yet".into(),
            });
        };
        let w = DeviceWater {
            water: &self.config.water,
            position: &r.position,
            velocity: &r.velocity,
            density: &fields.density,
            particles: r.particles,
            grid,
            walls: r.walls.as_ref().map(|(_, g)| g),
        };
        let outcome = d.solver.project(
            gpu,
            &d.kernels,
            &w,
            &r.spare[1],
            &r.force,
            self.config.gravity,
            dt,
            horizon,
            &dc.settings,
        )?;
        d.solver.write_pressure(gpu, &d.kernels, &w, &fields.pressure)?;
        d.previous_dt = horizon.max(dt);
        Ok(Some(outcome))
    }

    /// Symplectic Euler with the step `dt` (s) and the forces of the last
    /// [`GpuWater::forces_and_maxima`].
    pub fn integrate(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        let g = self.config.gravity;
        let r = self.resident()?;
        let uniform = gpu.uniform(
            "integrate",
            &IntegrateUniform {
                gravity_dt: [g.x as f32, g.y as f32, g.z as f32, dt as f32],
                count: [r.particles as u32, 0, 0, 0],
            },
        );
        let bind = gpu.bind(
            &self.integrate,
            &[
                ("params", &uniform),
                ("position", &r.position),
                ("velocity", &r.velocity),
                ("force", &r.force),
            ],
        )?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::INTEGRATE, "integrate"),
            &self.integrate,
            &bind,
            r.particles as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        if let Some(r) = self.resident.as_mut() {
            r.steps += 1;
        }
        Ok(())
    }

    /// The host index of each device particle, read back.
    fn host_order(&self, gpu: &Gpu) -> Result<Vec<u32>, GpuError> {
        let r = self.resident()?;
        gpu.read_back("water order", &r.order, r.particles)
    }

    /// A per-water-particle array read from the device (in its order) put in the host's order
    /// (the device reorders its water every `reorder_interval` steps).
    pub fn to_host_order<T: Copy + Default>(&self, gpu: &Gpu, device: Vec<T>) -> Result<Vec<T>, GpuError> {
        if device.is_empty() {
            return Ok(device);
        }
        let order = self.host_order(gpu)?;
        let mut out = vec![T::default(); device.len()];
        for (k, &i) in order.iter().enumerate().take(device.len()) {
            out[i as usize] = device[k];
        }
        Ok(out)
    }

    /// Writes the device's water positions and velocities into `state` (f32 → f64).
    pub fn download(&self, gpu: &Gpu, state: &mut State) -> Result<(), GpuError> {
        let r = self.resident()?;
        let x: Vec<[f32; 4]> = gpu.read_back("water positions", &r.position, r.particles)?;
        let v: Vec<[f32; 4]> = gpu.read_back("water velocities", &r.velocity, r.particles)?;
        let order = self.host_order(gpu)?;
        let to_vec = |p: &[f32; 4]| Vec3::new(p[0].into(), p[1].into(), p[2].into());
        let w = &mut state.water;
        for (k, &i) in order.iter().enumerate().take(w.len()) {
            w.position[i as usize] = r.frame + to_vec(&x[k]);
            w.velocity[i as usize] = to_vec(&v[k]);
        }
        Ok(())
    }

    /// Density and pressure of the last [`GpuWater::forces_and_maxima`] (empty before).
    pub fn fluid_fields(&self, gpu: &Gpu) -> Result<(Vec<Real>, Vec<Real>), GpuError> {
        match self.resident()?.fields.as_ref() {
            Some(f) => {
                let (density, pressure) = f.read(gpu)?;
                Ok((self.to_host_order(gpu, density)?, self.to_host_order(gpu, pressure)?))
            }
            None => Ok((Vec::new(), Vec::new())),
        }
    }

    /// The forces of the last [`GpuWater::forces_and_maxima`] (N).
    pub fn forces(&self, gpu: &Gpu) -> Result<Vec<Vec3>, GpuError> {
        let r = self.resident()?;
        let f: Vec<[f32; 4]> = gpu.read_back("water forces", &r.force, r.particles)?;
        let f: Vec<Vec3> = f
            .iter()
            .map(|p| Vec3::new(p[0].into(), p[1].into(), p[2].into()))
            .collect();
        self.to_host_order(gpu, f)
    }
}
