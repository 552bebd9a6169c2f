//! The whole step on the device, in the CPU solver's stage order (`solver::Solver::step`):
//!
//! 1–2. water grid, density and pressure, WCSPH and wall forces ([`GpuWater::prepare`]);
//! 2a. the coupling fields on a soil grid at the SPH support ([`GpuCoupling::fields`]);
//! 3.  DEM contact and the capillary bridge ([`GpuSoil::forces`]), then buoyancy and adhesion
//!     ([`GpuCoupling::explicit_forces`]); the maxima for the time-step bounds;
//! 4.  (the host chooses `dt`) the contact history ([`GpuSoil::advance_history`]) and the
//!     relaxed drag ([`GpuCoupling::drag`]);
//! 5.  symplectic Euler for both groups.
//!
//! The solver's GPU backend and `loam-bench-gpu` drive the device through this type.

use crate::context::{Gpu, GpuError};
use crate::{GpuCoupling, GpuSoil, GpuWater, StepMaxima};
use loam_base::{Real, State, Vec3};

/// The shared stages a kernel's time is reported under when it serves several terms
/// (a term's own kernels report under its id; see [`crate::Kernel`]).
pub mod group {
    /// Stage 0: the water in cell order.
    pub const REORDER: &str = "reorder";
    /// Stage 1: binning, prefix sums, scatter, sort.
    pub const NEIGHBOUR_SEARCH: &str = "neighbour search";
    /// Stage 2: density and Tait pressure.
    pub const DENSITY: &str = "density";
    /// Stage 3: the WCSPH and Akinci wall forces, one kernel for both terms.
    pub const WATER_FORCES: &str = "sph.wcsph + sph.akinci_boundary";
    /// Stage 2a: porosities, mean water velocity, saturation.
    pub const COUPLING_FIELDS: &str = "coupling fields";
    /// The maxima of the time-step bounds.
    pub const MAXIMA: &str = "maxima";
    /// Stage 5: symplectic Euler.
    pub const INTEGRATE: &str = "integrate";
}

/// Every group a kernel reports under, in step order (for tables of device time).
pub const KERNEL_GROUPS: [&str; 12] = [
    group::REORDER,
    group::NEIGHBOUR_SEARCH,
    group::DENSITY,
    group::WATER_FORCES,
    group::COUPLING_FIELDS,
    dem_core::DemContact::ID,
    capillary::CapillaryBridge::ID,
    seepage::Buoyancy::ID,
    adhesion::Adhesion::ID,
    group::MAXIMA,
    seepage::Drag::ID,
    group::INTEGRATE,
];

/// The kernels of the active terms, each group's part `None` when the scene lacks it.
#[derive(Debug, Default)]
pub struct GpuStep {
    /// The water (`sph.wcsph`, `sph.akinci_boundary`).
    pub water: Option<GpuWater>,
    /// The soil (`dem.contact`, `capillary.bridge`; present whenever grains are coupled).
    pub soil: Option<GpuSoil>,
    /// The coupling terms (`seepage.*`, `adhesion.akinci`, and `Γ(S)`'s saturation).
    pub coupling: Option<GpuCoupling>,
    /// Whether the water sees its walls (`sph.akinci_boundary`).
    pub water_walls: bool,
}

/// The maxima of one step's state, for the time-step bounds and the finiteness check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoupledMaxima {
    /// The water's (none without water).
    pub water: Option<StepMaxima>,
    /// The soil's largest speed (m/s), `|F/m + g|` (m/s²) and `|τ/I|` (rad/s²); infinite
    /// where a value is not finite (none without soil).
    pub soil: Option<[Real; 3]>,
    /// The most contacts of a grain that had more than [`crate::CONTACT_SLOTS`] (whose
    /// histories the device keeps) at a history update since the upload; 0 when none had.
    pub most_contacts: u32,
}

impl CoupledMaxima {
    /// True when every maximum is finite.
    pub fn finite(&self) -> bool {
        self.water.is_none_or(|m| m.finite) && self.soil.is_none_or(|s| s.iter().all(|x| x.is_finite()))
    }
}

impl GpuStep {
    /// Uploads the state (water and soil in one frame) and the remembered saturation.
    pub fn upload(&mut self, gpu: &Gpu, state: &State, saturation_memory: &[Real]) -> Result<(), GpuError> {
        let mut frame: Option<Vec3> = None;
        if let Some(w) = self.water.as_mut() {
            frame = Some(w.upload_in_frame(gpu, state, self.water_walls, None)?);
        }
        if let Some(s) = self.soil.as_mut() {
            frame = Some(s.upload(gpu, state, frame)?);
        }
        if let (Some(c), Some(frame)) = (self.coupling.as_mut(), frame) {
            c.upload(gpu, state, frame, saturation_memory)?;
        }
        Ok(())
    }

    /// Stages 1–3: every explicit force of the current state, and the maxima.
    pub fn forces(&mut self, gpu: &Gpu) -> Result<CoupledMaxima, GpuError> {
        self.prepare_water(gpu)?;
        self.coupling_fields(gpu)?;
        self.soil_forces(gpu)?;
        self.coupling_forces(gpu)?;
        self.maxima(gpu)
    }

    /// Stages 1–2 (water grid, density, WCSPH and wall forces).
    pub fn prepare_water(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        match self.water.as_mut() {
            Some(w) => w.prepare(gpu),
            None => Ok(()),
        }
    }

    /// Stage 2a (the coupling fields).
    pub fn coupling_fields(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        match (self.coupling.as_mut(), self.water.as_ref(), self.soil.as_ref()) {
            (Some(c), Some(w), Some(s)) => c.fields(gpu, w, s),
            _ => Ok(()),
        }
    }

    /// Stage 3, soil part (contact and bridge; the soil accumulators are zeroed first).
    pub fn soil_forces(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        let saturation = self.coupling.as_ref().and_then(|c| c.saturation());
        match self.soil.as_mut() {
            Some(s) => s.forces(gpu, saturation),
            None => Ok(()),
        }
    }

    /// Stage 3, coupling part (buoyancy and adhesion on both groups).
    pub fn coupling_forces(&self, gpu: &Gpu) -> Result<(), GpuError> {
        match (self.coupling.as_ref(), self.water.as_ref(), self.soil.as_ref()) {
            (Some(c), Some(w), Some(s)) => c.explicit_forces(gpu, w, s),
            _ => Ok(()),
        }
    }

    /// The maxima of both groups with the forces now on the device (one read-back).
    pub fn maxima(&self, gpu: &Gpu) -> Result<CoupledMaxima, GpuError> {
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        let water = self
            .water
            .as_ref()
            .map(|w| w.record_maxima(gpu, &mut encoder))
            .transpose()?;
        let soil = self
            .soil
            .as_ref()
            .map(|s| s.record_maxima(gpu, &mut encoder))
            .transpose()?;
        gpu.queue().submit([encoder.finish()]);
        let buffers: Vec<&wgpu::Buffer> = water.iter().chain(soil.iter()).collect();
        let bits = gpu.read_back_all("step maxima", &buffers, 4)?;
        let mut parts = bits.chunks(4);
        let water = water.map(|_| GpuWater::maxima_from(parts.next().expect("water maxima")));
        let (soil, most_contacts) = match soil {
            Some(_) => {
                let (m, most) = GpuSoil::maxima_from(parts.next().expect("soil maxima"));
                (Some(m), most)
            }
            None => (None, 0),
        };
        Ok(CoupledMaxima {
            water,
            soil,
            most_contacts,
        })
    }

    /// Stage 4 with the chosen step `dt` (s): the contact history and the relaxed drag.
    pub fn implicit(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        if let Some(s) = self.soil.as_mut() {
            s.advance_history(gpu, dt)?;
        }
        match (self.coupling.as_ref(), self.water.as_ref(), self.soil.as_ref()) {
            (Some(c), Some(w), Some(s)) => c.drag(gpu, w, s, dt),
            _ => Ok(()),
        }
    }

    /// Stage 5: symplectic Euler for both groups.
    pub fn integrate(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        if let Some(w) = self.water.as_mut() {
            w.integrate(gpu, dt)?;
        }
        if let Some(s) = self.soil.as_ref() {
            s.integrate(gpu, dt)?;
        }
        Ok(())
    }

    /// Stages 4–5.
    pub fn finish(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        self.implicit(gpu, dt)?;
        self.integrate(gpu, dt)
    }
}
