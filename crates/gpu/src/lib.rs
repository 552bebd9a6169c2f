//! GPU versions of loam's terms through wgpu (WGSL compute shaders).
//!
//! **Every term of loam runs on the GPU**, driven stage by stage in the CPU solver's order by
//! [`step::GpuStep`] (the solver's GPU backend, `solver` feature `gpu`, `loam run --backend
//! gpu`, and `loam-bench-gpu` use it):
//! * the neighbour search ([`grid`]: cell counting with atomics, prefix sum, scatter, per-cell
//!   sort), one grid per group and per reach;
//! * water ([`water::GpuWater`]): SPH density and Tait pressure with Akinci walls
//!   ([`density`]), WCSPH pressure and viscosity, Akinci wall pressure and friction
//!   (`shaders/sph_forces.wgsl`), the time-step maxima and symplectic Euler;
//! * soil ([`soil::GpuSoil`]): DEM contact — linear or Hertz, no-tension damping, tangential
//!   spring with Coulomb cap, rotation and rolling resistance — with the contact history on the
//!   device (`shaders/dem_contact.wgsl`), the capillary bridge with Γ(S)
//!   (`shaders/capillary_bridge.wgsl`), the soil's maxima and its integration with rotation;
//! * the coupling ([`coupling::GpuCoupling`]): porosities, mean water velocity and saturation
//!   with memory (`shaders/coupling_fields.wgsl`), buoyancy (`shaders/seepage_buoyancy.wgsl`),
//!   adhesion (`shaders/adhesion.wgsl`) and the exactly relaxed seepage drag
//!   (`shaders/seepage_drag.wgsl`). Not on the GPU: the experimental intrinsic pore model
//!   (refused with [`GpuError::Unsupported`]).
//! * the pressure solves of `sph.dfsph` ([`dfsph::GpuPressureSolver`]: factors, the
//!   divergence-free and constant-density solves with warm start, convergence checked every
//!   few iterations; `shaders/dfsph.wgsl`), tested against the CPU's, in the water step with
//!   the laminar viscosity, with the water–soil coupling;
//! * the grains' sub-steps in the water's step ([`GpuStep::finish_soil_substeps`]).
//!
//! Each WGSL function is the twin of a Rust formula, with the same name stem and arguments,
//! and its comment names the twin (`cubic_spline_value` ↔ `sph_core::CubicSpline::value`,
//! `tait_pressure` ↔ `sph_core::eos::tait_pressure`, `monaghan_pi` ↔
//! `sph_core::viscosity::monaghan_pi`, `cell_coords` ↔ `loam_base::grid`, `contact` ↔
//! `dem_core::term::DemContact::contact`, `bridge_force` ↔ `capillary::rabinovich::bridge_force`,
//! `relaxation_factor` ↔ `seepage::formulas::relaxation_factor`, `adhesion_spline` ↔
//! `adhesion::spline::adhesion_spline`, …). Neighbour loops are written once
//! (`grid::shader` expands `// @neighbors` lines).
//! Constants derived from parameters (kernel normalisation, Tait stiffness) are computed once
//! in Rust and passed in uniforms. The GPU computes in f32 (positions relative to a frame
//! point inside the domain); the CPU in f64.
//!
//! Without an adapter [`Gpu::open`] returns [`GpuError::NoAdapter`] (no panic); on Linux
//! without a GPU, Mesa's lavapipe (`apt-get install mesa-vulkan-drivers libvulkan1`) provides a
//! CPU Vulkan adapter that runs every kernel. Tests skip with a message when no adapter exists,
//! and fail instead when `LOAM_REQUIRE_GPU=1` (CI). Where the adapter has timestamp queries,
//! [`Gpu::start_profile`] / [`Gpu::take_profile`] time every dispatch on the device.

pub mod context;
pub mod coupling;
pub mod density;
pub mod dfsph;
pub mod grid;
pub mod soil;
mod sources;
pub mod step;
pub mod water;

pub use context::{Gpu, GpuError, Kernel, ProfiledKernel, REQUIRE_GPU_VAR, WORKGROUP_SIZE, skip_test};
pub use coupling::{CouplingStepConfig, GpuCoupling};
pub use density::{FluidFieldsKernel, FluidPrePass, GpuFluidFields};
pub use dfsph::{DeviceWater, DfsphKernels, GpuPressureSolver, PressureSolve};
pub use grid::{GpuGrid, GridKernels, pack_positions};
pub use soil::{CONTACT_SLOTS, DeviceHistory, GpuSoil, SoilStepConfig};
pub use step::{CoupledMaxima, GpuStep, StepPlan, StepTerms, group, term_of};
pub use water::{DEFAULT_REORDER_INTERVAL, GpuWater, StepMaxima, WaterStepConfig};

/// The GPU registration: the terms whose kernels this crate has, each list declared by its
/// host module next to its pipelines ([`water::TERMS`], [`soil::TERMS`], [`coupling::TERMS`]);
/// each host module takes its terms from the solver's by type and dispatches them with
/// [`Kernel`]s that report under the term's id. The solver's term registry marks the same
/// terms `GpuSupport::Kernels` (checked by a test in `solver`).
pub const GPU_TERMS: [&[&str]; 3] = [water::TERMS, soil::TERMS, coupling::TERMS];

#[cfg(test)]
mod tests;
