//! The whole step on the device, in the CPU solver's stage order (`solver::Solver::step`):
//!
//! 1–2. water grid, density and pressure, WCSPH and wall forces ([`GpuWater::prepare`]);
//! 2a. the coupling fields on a soil grid at the SPH support ([`GpuCoupling::fields`]);
//! 3.  DEM contact and the capillary bridge ([`GpuSoil::forces`]), then buoyancy and adhesion
//!     ([`GpuCoupling::explicit_forces`]); the maxima for the time-step bounds;
//! 4.  (the host chooses `dt`) the contact history ([`GpuSoil::advance_history`]) and the
//!     relaxed drag ([`GpuCoupling::drag`]);
//! 4s. with soil sub-steps, the grains' `k` steps in the water's ([`GpuStep::finish_soil_substeps`]);
//! 5.  symplectic Euler for both groups.
//!
//! The solver's GPU backend and `loam-bench-gpu` drive the device through this type.

use crate::context::{Gpu, GpuError};
use crate::{CouplingStepConfig, GpuCoupling, GpuSoil, GpuWater, SoilStepConfig, StepMaxima, WaterStepConfig};
use loam_base::{Real, State, Term, Vec3};
use seepage::CouplingParams;
use sph_core::Water;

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
    /// Stage 3 with `sph.dfsph`: its laminar viscosity and the walls' friction, one kernel.
    pub const DFSPH_WATER_FORCES: &str = "sph.dfsph viscosity + sph.akinci_boundary";
    /// Stage 2a: porosities, mean water velocity, saturation.
    pub const COUPLING_FIELDS: &str = "coupling fields";
    /// The maxima of the time-step bounds.
    pub const MAXIMA: &str = "maxima";
    /// Stage 5: symplectic Euler.
    pub const INTEGRATE: &str = "integrate";
    /// Stage 4s: the soil's sub-steps' own bookkeeping (the held forces).
    pub const SOIL_SUBSTEPS: &str = "soil sub-steps";
}

/// What the step's kernels are built from: the solver's validated terms and the scene's
/// settings. Each host module takes its own terms from `terms` by type
/// ([`WaterStepConfig::from_terms`], [`SoilStepConfig::from_terms`],
/// [`CouplingStepConfig::from_terms`]), so the solver names none of them.
#[derive(Clone, Copy)]
pub struct StepTerms<'a> {
    /// The active terms (only those of [`crate::GPU_TERMS`] have kernels).
    pub terms: &'a [Box<dyn Term>],
    /// The water material, when the scene has water.
    pub water: Option<Water>,
    /// Whether the scene has a soil material (grains then move under gravity even where no
    /// soil term acts on them).
    pub soil_material: bool,
    /// `[coupling]` of the scene.
    pub coupling: &'a CouplingParams,
    /// Gravity, m/s².
    pub gravity: Vec3,
    /// `[solver] reorder_interval`.
    pub reorder_interval: u32,
}

/// The first of `terms` of type `T` (a host module's own term, validated by the solver).
pub fn term_of<T: Clone + 'static>(terms: &[Box<dyn Term>]) -> Option<T> {
    terms.iter().find_map(|t| t.as_any().downcast_ref::<T>().cloned())
}

/// Whether `terms` has a term of type `T`.
pub(crate) fn has_term<T: 'static>(terms: &[Box<dyn Term>]) -> bool {
    terms.iter().any(|t| t.as_any().is::<T>())
}

/// The kernel configurations a scene needs, decided without an adapter ([`StepPlan::new`]),
/// then compiled ([`StepPlan::build`]).
#[derive(Debug, Clone)]
pub struct StepPlan {
    /// The water step, when the scene has water and `sph.wcsph` or `sph.dfsph`.
    pub water: Option<WaterStepConfig>,
    /// The soil step, when the scene has grains to move.
    pub soil: Option<SoilStepConfig>,
    /// The coupling, when a term reads the coupling fields.
    pub coupling: Option<CouplingStepConfig>,
    /// Whether the water sees its walls (`sph.akinci_boundary`).
    pub water_walls: bool,
}

impl StepPlan {
    /// Which host modules run, each with its terms. Refuses (with [`GpuError::Unsupported`])
    /// the combinations the kernels do not have: walls or coupling without `sph.wcsph` or
    /// `sph.dfsph`, the intrinsic pore model.
    pub fn new(t: &StepTerms<'_>) -> Result<Self, GpuError> {
        let water = WaterStepConfig::from_terms(t);
        let water_walls = has_term::<sph_core::AkinciBoundary>(t.terms);
        if water.is_none() && water_walls {
            return Err(GpuError::Unsupported(
                "`sph.akinci_boundary` without `sph.wcsph` or `sph.dfsph`".into(),
            ));
        }
        let coupling = CouplingStepConfig::from_terms(t)?;
        if coupling.is_some() && water.is_none() {
            return Err(GpuError::Unsupported(
                "the water–soil coupling without `sph.wcsph` or `sph.dfsph`".into(),
            ));
        }
        let soil = SoilStepConfig::from_terms(t, coupling.is_some());
        Ok(StepPlan {
            water,
            soil,
            coupling,
            water_walls,
        })
    }

    /// Compiles the kernels of the plan on `gpu`.
    pub fn build(self, gpu: &Gpu) -> Result<GpuStep, GpuError> {
        Ok(GpuStep {
            water: self.water.map(|c| GpuWater::new(gpu, c)).transpose()?,
            soil: self.soil.map(|c| GpuSoil::new(gpu, c)).transpose()?,
            coupling: self.coupling.map(|c| GpuCoupling::new(gpu, c)).transpose()?,
            water_walls: self.water_walls,
            soil_substeps: false,
        })
    }
}

/// The kernels of the active terms, each group's part `None` when the scene lacks it.
#[derive(Debug, Default)]
pub struct GpuStep {
    /// The water (`sph.wcsph` or `sph.dfsph`, `sph.akinci_boundary`).
    pub water: Option<GpuWater>,
    /// The soil (`dem.contact`, `capillary.bridge`; present whenever grains are coupled).
    pub soil: Option<GpuSoil>,
    /// The coupling terms (`seepage.*`, `adhesion.akinci`, and `Γ(S)`'s saturation).
    pub coupling: Option<GpuCoupling>,
    /// Whether the water sees its walls (`sph.akinci_boundary`).
    pub water_walls: bool,
    /// Whether the grains may take sub-steps ([`GpuStep::enable_soil_substeps`]): the step's
    /// start is then kept at stage 3.
    pub(crate) soil_substeps: bool,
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

    /// Lets the grains take sub-steps in the water's step ([`GpuStep::finish_soil_substeps`]).
    pub fn enable_soil_substeps(&mut self) {
        self.soil_substeps = true;
    }

    /// Stages 1–3: every explicit force of the current state, and the maxima.
    pub fn forces(&mut self, gpu: &Gpu) -> Result<CoupledMaxima, GpuError> {
        // The CPU's order: the coupling fields from the velocities before the divergence-free
        // solve of `sph.dfsph` (stage 2b), then the water's forces.
        if let Some(w) = self.water.as_mut() {
            w.prepare_density(gpu)?;
        }
        self.coupling_fields(gpu)?;
        if let Some(w) = self.water.as_mut() {
            w.prepare_forces(gpu)?;
        }
        self.soil_forces(gpu)?;
        let keep = self.soil_substeps && self.water.is_some();
        if let (true, Some(s)) = (keep, self.soil.as_mut()) {
            s.keep_own_forces(gpu)?;
        }
        self.coupling_forces(gpu)?;
        if let (true, Some(s)) = (keep, self.soil.as_ref()) {
            s.keep_step_start(gpu)?;
        }
        self.maxima(gpu)
    }

    /// Stages 4a–4s with `substeps` soil sub-steps in the water's step `dt` (s), twin of the
    /// CPU's `solver::cpu_substeps`: the drag's rates and pairs from the step's start, then per
    /// sub-step of `Δt_s = dt / substeps` the grains' own forces at their current positions
    /// (the first from stage 3) with the water's terms' forces held, the contact history, the
    /// drag relaxed over `Δt_s`, symplectic Euler over `Δt_s`; then the water's reaction, the
    /// sum of the sub-steps'. Returns the soil's maxima after the last sub-step (where one is
    /// not finite, [`GpuSoil::restore_step_start`] puts the grains back).
    pub fn finish_soil_substeps(&mut self, gpu: &Gpu, dt: Real, substeps: u32) -> Result<[Real; 3], GpuError> {
        let (Some(w), Some(s)) = (self.water.as_ref(), self.soil.as_mut()) else {
            return Err(GpuError::Order("soil sub-steps without water and grains on the device"));
        };
        let sub_dt = dt / Real::from(substeps.max(1));
        let saturation = self.coupling.as_ref().and_then(|c| c.saturation());
        if let Some(c) = self.coupling.as_ref() {
            c.begin_drag_substeps(gpu, w, s)?;
        }
        for j in 0..substeps {
            if j > 0 {
                s.forces(gpu, saturation)?;
                s.add_held_forces(gpu)?;
            }
            s.advance_history(gpu, sub_dt)?;
            if let Some(c) = self.coupling.as_ref() {
                c.drag_substep(gpu, w, s, sub_dt)?;
            }
            s.integrate(gpu, sub_dt)?;
        }
        if let Some(c) = self.coupling.as_ref() {
            c.end_drag_substeps(gpu, w, s, dt)?;
        }
        s.maxima(gpu)
    }

    /// Stage 5 for the water alone (after [`GpuStep::finish_soil_substeps`] moved the grains).
    pub fn integrate_water(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        match self.water.as_mut() {
            Some(w) => w.integrate(gpu, dt),
            None => Ok(()),
        }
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

    /// Stage 4c with `sph.dfsph`: the constant-density solve over `horizon` (s) for the step
    /// `dt` (s), after the implicit parts; `None` without it.
    pub fn project(&mut self, gpu: &Gpu, dt: Real, horizon: Real) -> Result<Option<loam_base::SolveOutcome>, GpuError> {
        match self.water.as_mut() {
            Some(w) => w.project(gpu, dt, horizon),
            None => Ok(None),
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

    /// Stages 4–5 (the projection's horizon the step itself).
    pub fn finish(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        self.implicit(gpu, dt)?;
        self.project(gpu, dt, dt)?;
        self.integrate(gpu, dt)
    }
}
