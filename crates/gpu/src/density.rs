//! SPH density and Tait pressure on the GPU (`shaders/sph_density.wgsl`): the twin of
//! [`sph_core::density::update_fluid_fields`] (water among walls; the porosity of soil is not
//! on the GPU yet).

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::grid::{GpuGrid, GridKernels, GridUniform, WALL_GRID, WATER_GRID, pack_positions};
use crate::step::group;
use bytemuck::{Pod, Zeroable};
use loam_base::{BoundarySet, NeighborGrid, ParticleSet, Real, Vec3};
use sph_core::Water;

crate::sources::shaders! {
    sph_density => with_grid { "Fluid" => FluidUniform },
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct FluidUniform {
    kernel: [f32; 4],
    eos: [f32; 4],
}

/// The density/pressure pipeline, made once per device.
#[derive(Debug)]
pub struct FluidFieldsKernel {
    pipeline: Pipeline,
}

/// Density (kg/m³) and pressure (Pa) of every water particle, on the device.
#[derive(Debug)]
pub struct GpuFluidFields {
    /// `array<f32>`, one per water particle.
    pub density: wgpu::Buffer,
    /// `array<f32>`, one per water particle.
    pub pressure: wgpu::Buffer,
    particles: usize,
}

impl GpuFluidFields {
    /// Reads both fields back as `f64`.
    pub fn read(&self, gpu: &Gpu) -> Result<(Vec<Real>, Vec<Real>), GpuError> {
        let d: Vec<f32> = gpu.read_back("density", &self.density, self.particles)?;
        let p: Vec<f32> = gpu.read_back("pressure", &self.pressure, self.particles)?;
        Ok((
            d.into_iter().map(Real::from).collect(),
            p.into_iter().map(Real::from).collect(),
        ))
    }
}

impl FluidFieldsKernel {
    /// Compiles the kernel.
    pub fn new(gpu: &Gpu) -> Result<Self, GpuError> {
        let source = wgsl::sph_density();
        Ok(FluidFieldsKernel {
            pipeline: gpu.pipeline("sph density", &source, "update_fluid_fields")?,
        })
    }

    /// Density and pressure of the `particles` water particles at `water_position` (the
    /// buffer `water_grid` was built from), with the walls of `walls` (payload: volume), into
    /// the buffers of `previous` when it has as many particles.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        gpu: &Gpu,
        water: &Water,
        water_position: &wgpu::Buffer,
        particles: usize,
        water_grid: &GpuGrid,
        walls: Option<&GpuGrid>,
        previous: Option<GpuFluidFields>,
    ) -> Result<GpuFluidFields, GpuError> {
        let kernel = water.kernel;
        let uniform = gpu.uniform(
            "sph density",
            &FluidUniform {
                kernel: [
                    kernel.support_radius() as f32,
                    kernel.value_at_zero() as f32,
                    water.rest_density as f32,
                    water.stiffness as f32,
                ],
                eos: [
                    water.negative_pressure_scale as f32,
                    water.exponent as f32,
                    particles as f32,
                    if walls.is_some_and(|w| !w.is_empty()) { 1.0 } else { 0.0 },
                ],
            },
        );
        if particles >= 1 << 24 {
            // The particle count travels as an f32 in the uniform (exact below 2²⁴).
            return Err(GpuError::TooMany {
                what: "sph density: water particles",
                count: particles as u64,
                limit: 1 << 24,
            });
        }
        let (density, pressure) = match previous {
            Some(f) if f.particles == particles => (f.density, f.pressure),
            _ => (
                gpu.storage("density", 4 * particles as u64)?,
                gpu.storage("pressure", 4 * particles as u64)?,
            ),
        };
        // An empty wall grid only where there are no walls.
        let empty;
        let wall_bindings: [_; 3] = match walls {
            Some(w) => w.named(WALL_GRID),
            None => {
                empty = EmptyGrid::new(gpu)?;
                empty.or_grid(None, WALL_GRID)
            }
        };
        let mut bindings = vec![
            ("fluid", &uniform),
            ("water_position", water_position),
            ("density", &density),
            ("pressure", &pressure),
        ];
        bindings.extend(water_grid.named::<3>(WATER_GRID));
        bindings.extend(wall_bindings);
        let bind = gpu.bind(&self.pipeline, &bindings)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::DENSITY, "sph density"),
            &self.pipeline,
            &bind,
            particles as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        Ok(GpuFluidFields {
            density,
            pressure,
            particles,
        })
    }
}

/// A grid with no particle, bound where a kernel has no walls.
#[derive(Debug)]
pub(crate) struct EmptyGrid {
    pub(crate) uniform: wgpu::Buffer,
    pub(crate) cell_start: wgpu::Buffer,
    pub(crate) sorted: wgpu::Buffer,
    pub(crate) sorted_index: wgpu::Buffer,
}

impl EmptyGrid {
    /// The buffers of `grid`, or this empty grid's where there is none, under the first `N` of
    /// `names` (see [`GpuGrid::named`]).
    pub(crate) fn or_grid<'a, const N: usize>(
        &'a self,
        grid: Option<&'a GpuGrid>,
        names: [&'static str; 4],
    ) -> [(&'static str, &'a wgpu::Buffer); N] {
        match grid {
            Some(g) => g.named(names),
            None => {
                let buffers = [&self.uniform, &self.cell_start, &self.sorted, &self.sorted_index];
                std::array::from_fn(|i| (names[i], buffers[i]))
            }
        }
    }

    pub(crate) fn new(gpu: &Gpu) -> Result<Self, GpuError> {
        Ok(EmptyGrid {
            uniform: gpu.uniform("empty grid", &GridUniform::zeroed_with_dims([1, 1, 1, 0])),
            cell_start: gpu.upload("empty grid offsets", &[0u32, 0])?,
            sorted: gpu.upload("empty grid positions", &[[0f32; 4]])?,
            sorted_index: gpu.upload("empty grid indices", &[0u32])?,
        })
    }
}

/// The kernels of the fluid pre-pass (grid and density), made once per device.
#[derive(Debug)]
pub struct FluidPrePass {
    grid: GridKernels,
    density: FluidFieldsKernel,
}

impl FluidPrePass {
    /// Compiles the kernels.
    pub fn new(gpu: &Gpu) -> Result<Self, GpuError> {
        Ok(FluidPrePass {
            grid: GridKernels::new(gpu)?,
            density: FluidFieldsKernel::new(gpu)?,
        })
    }

    /// The grid kernels.
    pub fn grid_kernels(&self) -> &GridKernels {
        &self.grid
    }

    /// The density kernel.
    pub fn density_kernel(&self) -> &FluidFieldsKernel {
        &self.density
    }

    /// Uploads the water (and walls, with their volumes), bins both on the GPU into the cells
    /// the CPU plans for them and returns the density and pressure of every water particle,
    /// as [`sph_core::density::update_fluid_fields`] computes them without soil.
    pub fn fluid_fields(
        &self,
        gpu: &Gpu,
        water: &Water,
        particles: &ParticleSet,
        boundary: Option<&BoundarySet>,
    ) -> Result<(Vec<Real>, Vec<Real>), GpuError> {
        let support = water.kernel.support_radius();
        let mut water_plan = NeighborGrid::new(support);
        water_plan.plan(&particles.position);
        let frame: Vec3 = water_plan.origin();
        let packed = pack_positions(&particles.position, &particles.mass, frame);
        let water_position = gpu.upload("water positions", &packed)?;
        let water_grid = GpuGrid::build(gpu, &self.grid, &water_position, particles.len(), &water_plan, frame)?;
        let wall_grid = match boundary {
            Some(b) if !b.is_empty() => {
                let mut plan = NeighborGrid::new(support);
                plan.plan(&b.position);
                let packed = pack_positions(&b.position, &b.volume, frame);
                let buffer = gpu.upload("wall positions", &packed)?;
                Some(GpuGrid::build(gpu, &self.grid, &buffer, b.len(), &plan, frame)?)
            }
            _ => None,
        };
        self.density
            .run(
                gpu,
                water,
                &water_position,
                particles.len(),
                &water_grid,
                wall_grid.as_ref(),
                None,
            )?
            .read(gpu)
    }
}
