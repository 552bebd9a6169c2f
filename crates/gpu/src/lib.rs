//! GPU versions of loam's terms through wgpu (WGSL compute shaders).
//!
//! **Status (issue 6, in progress):** the water step runs on the GPU ([`water::GpuWater`]): the
//! neighbour search ([`grid`]: cell counting with atomics, prefix sum, scatter, per-cell sort),
//! the SPH density and Tait pressure with Akinci walls ([`density`]), the WCSPH pressure and
//! viscosity and the Akinci wall pressure and friction (`shaders/sph_forces.wgsl`), the
//! time-step maxima (`shaders/step_reduce.wgsl`) and symplectic Euler (`shaders/integrate.wgsl`);
//! the solver's GPU backend (`solver` feature `gpu`, `loam run --backend gpu`) drives it. DEM
//! contact, the capillary bridge, the seepage terms and adhesion are not on the GPU yet.
//!
//! Each WGSL function is the twin of a Rust formula, with the same name stem and arguments,
//! and its comment names the twin (`cubic_spline_value` ↔ `sph_core::CubicSpline::value`,
//! `tait_pressure` ↔ `sph_core::eos::tait_pressure`, `monaghan_pi` ↔
//! `sph_core::viscosity::monaghan_pi`, `cell_coords` ↔ `loam_base::grid`).
//! Constants derived from parameters (kernel normalisation, Tait stiffness) are computed once
//! in Rust and passed in uniforms. The GPU computes in f32 (positions relative to a frame
//! point inside the domain); the CPU in f64.
//!
//! Without an adapter [`Gpu::open`] returns [`GpuError::NoAdapter`] (no panic); on Linux
//! without a GPU, Mesa's lavapipe (`apt-get install mesa-vulkan-drivers libvulkan1`) provides a
//! CPU Vulkan adapter that runs every kernel. Tests skip with a message when no adapter exists,
//! and fail instead when `LOAM_REQUIRE_GPU=1` (CI).

pub mod context;
pub mod coupling;
pub mod density;
pub mod grid;
pub mod soil;
pub mod step;
pub mod water;

pub use context::{Gpu, GpuError, REQUIRE_GPU_VAR, skip_test};
pub use coupling::{CouplingStepConfig, GpuCoupling};
pub use density::{FluidFieldsKernel, FluidPrePass, GpuFluidFields};
pub use grid::{GpuGrid, GridKernels, pack_positions};
pub use soil::{CONTACT_SLOTS, GpuSoil, SoilStepConfig};
pub use step::{CoupledMaxima, GpuStep};
pub use water::{GpuWater, StepMaxima, WaterStepConfig};

#[cfg(test)]
mod tests;
