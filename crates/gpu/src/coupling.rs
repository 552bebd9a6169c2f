//! The water–soil coupling on the GPU: the coupling fields (`shaders/coupling_fields.wgsl`,
//! twin of `seepage::update_coupling_fields`), buoyancy (`shaders/seepage_buoyancy.wgsl`, twin
//! of `seepage.buoyancy`), adhesion (`shaders/adhesion.wgsl`, twin of `adhesion.akinci`) and
//! the relaxed seepage drag (`shaders/seepage_drag.wgsl`, twin of `seepage.drag`).
//!
//! The kernels read the water and soil buffers of [`GpuWater`] and [`GpuSoil`] (uploaded in
//! one frame) and add their forces to those accumulators. The grains are binned once more per
//! step into a grid whose cell is the SPH support (the CPU's `soil_support_grid`).

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::grid::{GpuGrid, GridKernels, SOIL_GRID, WALL_GRID, WATER_GRID, padded_plan};
use crate::step::{StepTerms, group, has_term, term_of};
use crate::{GpuSoil, GpuWater};
use bytemuck::{Pod, Zeroable};
use loam_base::term::CouplingFields;
use loam_base::{NeighborGrid, Real, State, Vec3};
use seepage::{CouplingParams, PorePressure};
use sph_core::Water;

crate::sources::shaders! {
    coupling_fields => with_grid_and_curve { "Coupling" => FieldsUniform },
    seepage_drag => with_grid_and_curve { "Drag" => DragUniform },
    seepage_buoyancy => with_grid_and_curve { "Buoyancy" => BuoyancyUniform },
    adhesion => with_grid_and_curve { "Adhesion" => AdhesionUniform },
}

/// The coupling terms on the device (each `None`/`false` when the scene does not use it).
#[derive(Debug, Clone)]
pub struct CouplingStepConfig {
    /// The water material (kernel, rest density).
    pub water: Water,
    /// `[coupling]` of the scene (the superficial pore model only).
    pub params: CouplingParams,
    /// `seepage.drag`.
    pub drag: Option<seepage::Drag>,
    /// `seepage.buoyancy`.
    pub buoyancy: bool,
    /// `adhesion.akinci`.
    pub adhesion: Option<adhesion::Adhesion>,
    /// Gravity, m/s².
    pub gravity: Vec3,
}

/// The terms these kernels run (the GPU registration of the coupling; see
/// [`crate::GPU_TERMS`]).
pub const TERMS: &[&str] = &[seepage::Drag::ID, seepage::Buoyancy::ID, adhesion::Adhesion::ID];

impl CouplingStepConfig {
    /// The coupling of a scene: whenever a term reads the coupling fields (the bridge through
    /// Γ(S) too), else `None`. The intrinsic pore model is refused.
    pub fn from_terms(t: &StepTerms<'_>) -> Result<Option<Self>, GpuError> {
        let drag = term_of::<seepage::Drag>(t.terms);
        let buoyancy = has_term::<seepage::Buoyancy>(t.terms);
        let adhesion = term_of::<adhesion::Adhesion>(t.terms);
        let wet_bridge = term_of::<capillary::CapillaryBridge>(t.terms).is_some_and(|b| b.is_saturation_dependent());
        if !(drag.is_some() || buoyancy || adhesion.is_some() || wet_bridge) {
            return Ok(None);
        }
        check_pore_model(t.coupling)?;
        let Some(water) = t.water else {
            return Err(GpuError::Unsupported("the water–soil coupling without water".into()));
        };
        Ok(Some(CouplingStepConfig {
            water,
            params: t.coupling.clone(),
            drag,
            buoyancy,
            adhesion,
            gravity: t.gravity,
        }))
    }
}

/// The intrinsic pore model is refused (its smoothed porosity in the equation of state is not
/// on the GPU).
fn check_pore_model(params: &CouplingParams) -> Result<(), GpuError> {
    match params.pore_pressure {
        PorePressure::Intrinsic => Err(GpuError::Unsupported(
            "the intrinsic pore model (`[coupling] pore_pressure = \"intrinsic\"`)".into(),
        )),
        _ => Ok(()),
    }
}

/// `Coupling` of `coupling_fields.wgsl` (the same fields in the same order).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct FieldsUniform {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    min_porosity: f32,
    water_count: u32,
    grain_count: u32,
    superficial: u32,
    remember_wetness: u32,
}

/// `Drag` of `seepage_drag.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct DragUniform {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    /// γ_w = ρ_w g, N/m³.
    unit_weight: f32,
    water_count: u32,
    grain_count: u32,
    pad0: u32,
    pad1: u32,
    /// The chosen step (or soil sub-step), s.
    dt: f32,
    /// The water's step, s (the reaction after soil sub-steps).
    water_dt: f32,
    pad3: f32,
    pad4: f32,
}

/// `Buoyancy` of `seepage_buoyancy.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct BuoyancyUniform {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    pad0: f32,
    /// m/s² (w unused).
    gravity: [f32; 4],
    water_count: u32,
    grain_count: u32,
    walls: u32,
    superficial: u32,
}

/// `Adhesion` of `adhesion.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct AdhesionUniform {
    support_radius: f32,
    kernel_at_zero: f32,
    rest_density: f32,
    /// `0.007 / h^3.25` of the spline, m^-3.25.
    spline_scale: f32,
    /// Γ(S): (β_0, S_mc, β_mc, β_sat).
    curve: [f32; 4],
    water_count: u32,
    grain_count: u32,
    pad0: u32,
    pad1: u32,
}

const _: () = assert!(std::mem::size_of::<FieldsUniform>() == 32);
const _: () = assert!(std::mem::size_of::<DragUniform>() == 48);
const _: () = assert!(std::mem::size_of::<BuoyancyUniform>() == 48);
const _: () = assert!(std::mem::size_of::<AdhesionUniform>() == 48);

/// Which particles a pass runs over.
#[derive(Debug, Clone, Copy)]
enum Over {
    Water,
    Grains,
}

/// What the explicit coupling forces read: the water and the grains on the device, the
/// coupling's resident buffers and the soil grid at the SPH support.
struct Inputs<'a> {
    w: crate::water::WaterView<'a>,
    s: crate::soil::SoilView<'a>,
    r: &'a Resident,
    grid: &'a GpuGrid,
}

/// The coupling kernels and the per-particle fields on the device.
#[derive(Debug)]
pub struct GpuCoupling {
    config: CouplingStepConfig,
    grid_kernels: GridKernels,
    water_fields: Pipeline,
    grain_fields: Pipeline,
    grain_beta: Pipeline,
    water_drag_rate: Pipeline,
    grain_drag: Pipeline,
    water_drag: Pipeline,
    grain_drag_substep: Pipeline,
    water_drag_substep: Pipeline,
    water_drag_reaction: Pipeline,
    pressure_gradient: Pipeline,
    grain_buoyancy: Pipeline,
    water_buoyancy: Pipeline,
    water_adhesion: Pipeline,
    grain_adhesion: Pipeline,
    empty: crate::density::EmptyGrid,
    resident: Option<Resident>,
}

#[derive(Debug)]
struct Resident {
    frame: Vec3,
    plan: NeighborGrid,
    water: usize,
    grains: usize,
    water_solid_fraction: wgpu::Buffer,
    water_porosity: wgpu::Buffer,
    water_displaced_fraction: wgpu::Buffer,
    soil_water_fraction: wgpu::Buffer,
    soil_porosity: wgpu::Buffer,
    soil_mean_water_velocity: wgpu::Buffer,
    soil_saturation: wgpu::Buffer,
    soil_wetted_fraction: wgpu::Buffer,
    saturation_memory: wgpu::Buffer,
    drag_coefficient: wgpu::Buffer,
    beta: wgpu::Buffer,
    water_rate: wgpu::Buffer,
    on_soil: wgpu::Buffer,
    gradient: wgpu::Buffer,
    per_grain: wgpu::Buffer,
    on_water: wgpu::Buffer,
    /// The grains' positions at the step's start, held over soil sub-steps (vec4, w: radius).
    soil_start_position: wgpu::Buffer,
    /// `δv_i` of the drag over soil sub-steps, m/s (vec4).
    water_velocity_change: wgpu::Buffer,
    /// The grains binned at the SPH support, from the last [`GpuCoupling::fields`].
    support_grid: Option<GpuGrid>,
}

fn no_state() -> GpuError {
    GpuError::Wgpu {
        what: "coupling",
        reason: "no state uploaded, or no fields computed".into(),
    }
}

impl GpuCoupling {
    /// Compiles the kernels. The intrinsic pore model is refused (its smoothed porosity in the
    /// equation of state is not on the GPU).
    pub fn new(gpu: &Gpu, config: CouplingStepConfig) -> Result<Self, GpuError> {
        check_pore_model(&config.params)?;
        let fields = wgsl::coupling_fields();
        let drag = wgsl::seepage_drag();
        let buoyancy = wgsl::seepage_buoyancy();
        let adhesion = wgsl::adhesion();
        Ok(GpuCoupling {
            grid_kernels: GridKernels::new(gpu)?,
            water_fields: gpu.pipeline("coupling: water fields", &fields, "water_fields")?,
            grain_fields: gpu.pipeline("coupling: grain fields", &fields, "grain_fields")?,
            grain_beta: gpu.pipeline("seepage drag: β", &drag, "grain_beta")?,
            water_drag_rate: gpu.pipeline("seepage drag: water rate", &drag, "water_drag_rate")?,
            grain_drag: gpu.pipeline("seepage drag: grains", &drag, "grain_drag")?,
            water_drag: gpu.pipeline("seepage drag: water", &drag, "water_drag")?,
            grain_drag_substep: gpu.pipeline("seepage drag: grains (sub-step)", &drag, "grain_drag_substep")?,
            water_drag_substep: gpu.pipeline("seepage drag: water (sub-step)", &drag, "water_drag_substep")?,
            water_drag_reaction: gpu.pipeline("seepage drag: water reaction", &drag, "water_drag_reaction")?,
            pressure_gradient: gpu.pipeline("buoyancy: pressure gradient", &buoyancy, "pressure_gradient")?,
            grain_buoyancy: gpu.pipeline("buoyancy: grains", &buoyancy, "grain_buoyancy")?,
            water_buoyancy: gpu.pipeline("buoyancy: water", &buoyancy, "water_buoyancy")?,
            water_adhesion: gpu.pipeline("adhesion: water", &adhesion, "water_adhesion")?,
            grain_adhesion: gpu.pipeline("adhesion: grains", &adhesion, "grain_adhesion")?,
            empty: crate::density::EmptyGrid::new(gpu)?,
            config,
            resident: None,
        })
    }

    /// Allocates the fields for the water and soil of `state` (uploaded to `water` and `soil`
    /// in one frame) and uploads the remembered saturation `memory` (one per grain; missing
    /// entries are 0) and each grain's `C_d`.
    pub fn upload(&mut self, gpu: &Gpu, state: &State, frame: Vec3, memory: &[Real]) -> Result<(), GpuError> {
        let (nw, ns) = (state.water.len(), state.soil.len());
        let support = self.config.water.kernel.support_radius();
        let plan = padded_plan(support, &state.soil.position);
        let memory: Vec<f32> = (0..ns).map(|k| memory.get(k).copied().unwrap_or(0.0) as f32).collect();
        let cd: Vec<f32> = (0..ns)
            .map(|k| self.config.drag.as_ref().map_or(1.0, |d| d.grain_drag_coefficient(k)) as f32)
            .collect();
        let f = |what, n: usize| gpu.storage(what, 4 * n as u64);
        let v = |what, n: usize| gpu.storage(what, 16 * n as u64);
        self.resident = Some(Resident {
            frame,
            plan,
            water: nw,
            grains: ns,
            water_solid_fraction: f("water solid fraction", nw)?,
            water_porosity: f("water porosity", nw)?,
            water_displaced_fraction: f("water displaced fraction", nw)?,
            soil_water_fraction: f("soil water fraction", ns)?,
            soil_porosity: f("soil porosity", ns)?,
            soil_mean_water_velocity: v("soil mean water velocity", ns)?,
            soil_saturation: f("soil saturation", ns)?,
            soil_wetted_fraction: f("soil wetted fraction", ns)?,
            saturation_memory: gpu.upload("saturation memory", &memory)?,
            drag_coefficient: gpu.upload("drag coefficient", &cd)?,
            beta: f("drag β", ns)?,
            water_rate: f("water drag rate", nw)?,
            on_soil: v("drag on soil", ns)?,
            gradient: v("pressure gradient", nw)?,
            per_grain: v("buoyancy per grain", ns)?,
            on_water: v("adhesion on water", nw)?,
            soil_start_position: v("grains at the step's start", ns)?,
            water_velocity_change: v("drag: water velocity change", nw)?,
            support_grid: None,
        });
        Ok(())
    }

    /// The support radius (m), the kernel's value at 0 (m⁻³) and the rest density (kg/m³).
    fn kernel_constants(&self) -> (f32, f32, f32) {
        let w = &self.config.water;
        (
            w.kernel.support_radius() as f32,
            w.kernel.value_at_zero() as f32,
            w.rest_density as f32,
        )
    }

    /// Bins the grains at the SPH support and computes the coupling fields (after
    /// [`GpuWater::prepare`], which binned the water).
    pub fn fields(&mut self, gpu: &Gpu, water: &GpuWater, soil: &GpuSoil) -> Result<(), GpuError> {
        let w = water.view()?;
        let s = soil.view()?;
        let (support_radius, kernel_at_zero, rest_density) = self.kernel_constants();
        let r = self.resident.as_mut().ok_or_else(no_state)?;
        if s.frame != r.frame || s.grains != r.grains {
            return Err(GpuError::Wgpu {
                what: "coupling fields",
                reason: "the soil was uploaded in another frame or with another count than the coupling".into(),
            });
        }
        let grid = GpuGrid::rebuild(
            gpu,
            &self.grid_kernels,
            s.position,
            s.grains,
            &r.plan,
            r.frame,
            r.support_grid.take(),
        )?;
        let w_ = &self.config;
        let uniform = gpu.uniform(
            "coupling fields",
            &FieldsUniform {
                support_radius,
                kernel_at_zero,
                rest_density,
                min_porosity: w_.params.min_porosity as f32,
                water_count: r.water as u32,
                grain_count: r.grains as u32,
                superficial: u32::from(w_.params.pore_pressure == PorePressure::Superficial),
                remember_wetness: u32::from(w_.params.remember_wetness),
            },
        );
        // One list for both entry points (each binds the names it uses).
        let mut bindings = vec![
            ("params", &uniform),
            ("water_position", w.position),
            ("water_velocity", w.velocity),
            ("soil_position", s.position),
            ("soil_velocity", s.velocity),
            ("water_solid_fraction", &r.water_solid_fraction),
            ("water_porosity", &r.water_porosity),
            ("water_displaced_fraction", &r.water_displaced_fraction),
            ("soil_water_fraction", &r.soil_water_fraction),
            ("soil_porosity", &r.soil_porosity),
            ("soil_mean_water_velocity", &r.soil_mean_water_velocity),
            ("soil_saturation", &r.soil_saturation),
            ("soil_wetted_fraction", &r.soil_wetted_fraction),
            ("saturation_memory", &r.saturation_memory),
        ];
        bindings.extend(w.grid.named::<4>(WATER_GRID));
        bindings.extend(grid.named::<3>(SOIL_GRID));
        let water_bind = gpu.bind(&self.water_fields, &bindings)?;
        let grain_bind = gpu.bind(&self.grain_fields, &bindings)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::COUPLING_FIELDS, "coupling: water fields"),
            &self.water_fields,
            &water_bind,
            r.water as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.dispatch(
            &mut encoder,
            Kernel::new(group::COUPLING_FIELDS, "coupling: grain fields"),
            &self.grain_fields,
            &grain_bind,
            r.grains as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        r.support_grid = Some(grid);
        Ok(())
    }

    /// Each grain's saturation (`array<f32>`) of the last [`GpuCoupling::fields`], for `Γ(S)`.
    pub fn saturation(&self) -> Option<&wgpu::Buffer> {
        self.resident.as_ref().map(|r| &r.soil_saturation)
    }

    /// Adds buoyancy and adhesion (the explicit coupling forces) to the water's and the soil's
    /// accumulators, after [`GpuCoupling::fields`] and [`GpuWater::prepare`].
    pub fn explicit_forces(&self, gpu: &Gpu, water: &GpuWater, soil: &GpuSoil) -> Result<(), GpuError> {
        let w = water.view()?;
        let s = soil.view()?;
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let grid = r.support_grid.as_ref().ok_or_else(no_state)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        let on = Inputs { w, s, r, grid };
        if self.config.buoyancy {
            self.record_buoyancy(gpu, &mut encoder, &on)?;
        }
        if let Some(a) = &self.config.adhesion {
            self.record_adhesion(gpu, &mut encoder, a, &on)?;
        }
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// `seepage.buoyancy` (eq. 14–15, ERRATA 18): the pressure gradient at the water, its
    /// average on the grains, and the reaction on the water.
    fn record_buoyancy(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder, on: &Inputs<'_>) -> Result<(), GpuError> {
        let (w, s, r, grid) = (&on.w, &on.s, on.r, on.grid);
        let (nw, ns) = (r.water as u64, r.grains as u64);
        let g = self.config.gravity;
        let uniform = gpu.uniform("buoyancy", &{
            let (support_radius, kernel_at_zero, rest_density) = self.kernel_constants();
            BuoyancyUniform {
                support_radius,
                kernel_at_zero,
                rest_density,
                pad0: 0.0,
                gravity: [g.x as f32, g.y as f32, g.z as f32, 0.0],
                water_count: r.water as u32,
                grain_count: r.grains as u32,
                walls: u32::from(w.walls.is_some()),
                superficial: u32::from(self.config.params.pore_pressure == PorePressure::Superficial),
            }
        });
        // One list for the three entry points (each binds the names it uses).
        let mut bindings = vec![
            ("params", &uniform),
            ("water_position", w.position),
            ("density", &w.fields.density),
            ("pressure", &w.fields.pressure),
            ("water_solid_fraction", &r.water_solid_fraction),
            ("water_porosity", &r.water_porosity),
            ("water_displaced_fraction", &r.water_displaced_fraction),
            ("soil_position", s.position),
            ("soil_wetted_fraction", &r.soil_wetted_fraction),
            ("gradient", &r.gradient),
            ("per_grain", &r.per_grain),
            ("water_force", w.force),
            ("soil_force", s.force),
        ];
        bindings.extend(w.grid.named::<4>(WATER_GRID));
        bindings.extend(grid.named::<4>(SOIL_GRID));
        bindings.extend(self.empty.or_grid::<3>(w.walls, WALL_GRID));
        for (what, pipeline, n) in [
            ("buoyancy: pressure gradient", &self.pressure_gradient, nw),
            ("buoyancy: grains", &self.grain_buoyancy, ns),
            ("buoyancy: water", &self.water_buoyancy, nw),
        ] {
            let bind = gpu.bind(pipeline, &bindings)?;
            gpu.dispatch(
                encoder,
                Kernel::new(seepage::Buoyancy::ID, what),
                pipeline,
                &bind,
                n,
                WORKGROUP_SIZE,
            )?;
        }
        Ok(())
    }

    /// `adhesion.akinci` (eq. 16–17, ERRATA 20 and 22): the pull on the water and its reaction
    /// on the grains.
    fn record_adhesion(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        a: &adhesion::Adhesion,
        on: &Inputs<'_>,
    ) -> Result<(), GpuError> {
        let (w, s, r, grid) = (&on.w, &on.s, on.r, on.grid);
        let (nw, ns) = (r.water as u64, r.grains as u64);
        let c = a.curve();
        let uniform = gpu.uniform("adhesion", &{
            let (support_radius, kernel_at_zero, rest_density) = self.kernel_constants();
            AdhesionUniform {
                support_radius,
                kernel_at_zero,
                rest_density,
                spline_scale: adhesion::spline::adhesion_spline_scale(self.config.water.kernel.support_radius()) as f32,
                curve: [
                    c.initial as f32,
                    c.optimum_saturation as f32,
                    c.optimum as f32,
                    c.saturated as f32,
                ],
                water_count: r.water as u32,
                grain_count: r.grains as u32,
                pad0: 0,
                pad1: 0,
            }
        });
        // One list for both entry points (each binds the names it uses).
        let mut bindings = vec![
            ("params", &uniform),
            ("water_position", w.position),
            ("soil_position", s.position),
            ("soil_velocity", s.velocity),
            ("soil_saturation", &r.soil_saturation),
            ("water_solid_fraction", &r.water_solid_fraction),
            ("on_water", &r.on_water),
            ("water_force", w.force),
            ("soil_force", s.force),
        ];
        bindings.extend(w.grid.named::<4>(WATER_GRID));
        bindings.extend(grid.named::<4>(SOIL_GRID));
        let on_water = gpu.bind(&self.water_adhesion, &bindings)?;
        let on_grains = gpu.bind(&self.grain_adhesion, &bindings)?;
        gpu.dispatch(
            encoder,
            Kernel::new(adhesion::Adhesion::ID, "adhesion: water"),
            &self.water_adhesion,
            &on_water,
            nw,
            WORKGROUP_SIZE,
        )?;
        gpu.dispatch(
            encoder,
            Kernel::new(adhesion::Adhesion::ID, "adhesion: grains"),
            &self.grain_adhesion,
            &on_grains,
            ns,
            WORKGROUP_SIZE,
        )?;
        Ok(())
    }

    /// Adds the seepage drag relaxed over the step `dt` (s) to both accumulators (after
    /// [`GpuCoupling::fields`]).
    pub fn drag(&self, gpu: &Gpu, water: &GpuWater, soil: &GpuSoil, dt: Real) -> Result<(), GpuError> {
        let passes = [
            ("seepage drag: β", &self.grain_beta, Over::Grains),
            ("seepage drag: water rate", &self.water_drag_rate, Over::Water),
            ("seepage drag: grains", &self.grain_drag, Over::Grains),
            ("seepage drag: water", &self.water_drag, Over::Water),
        ];
        self.drag_passes(gpu, water, soil, &passes, [dt, dt], false)
    }

    /// Soil sub-steps, first part: `β_k` and `Λ_i` of the step's start, the grains' positions
    /// kept (the pairs `w_ik` are held over the sub-steps) and the water's velocity changes
    /// zeroed (twin of `seepage::Drag::relax`).
    pub fn begin_drag_substeps(&self, gpu: &Gpu, water: &GpuWater, soil: &GpuSoil) -> Result<(), GpuError> {
        if self.config.drag.is_none() {
            return Ok(());
        }
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let s = soil.view()?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(s.position, 0, &r.soil_start_position, 0, 16 * r.grains as u64);
        encoder.clear_buffer(&r.water_velocity_change, 0, None);
        gpu.queue().submit([encoder.finish()]);
        let passes = [
            ("seepage drag: β", &self.grain_beta, Over::Grains),
            ("seepage drag: water rate", &self.water_drag_rate, Over::Water),
        ];
        self.drag_passes(gpu, water, soil, &passes, [0.0, 0.0], true)
    }

    /// One soil sub-step of `sub_dt` (s): the drag on the grains relaxed over it towards the
    /// mean water velocity changed by the earlier sub-steps, and the water's velocity change
    /// (twin of `DragRelaxation::sub_step`).
    pub fn drag_substep(&self, gpu: &Gpu, water: &GpuWater, soil: &GpuSoil, sub_dt: Real) -> Result<(), GpuError> {
        let passes = [
            (
                "seepage drag: grains (sub-step)",
                &self.grain_drag_substep,
                Over::Grains,
            ),
            ("seepage drag: water (sub-step)", &self.water_drag_substep, Over::Water),
        ];
        self.drag_passes(gpu, water, soil, &passes, [sub_dt, 0.0], true)
    }

    /// Soil sub-steps, last part: the water's reaction over its step `water_dt` (s), the sum
    /// of the sub-steps' (twin of `DragRelaxation::water_reaction`).
    pub fn end_drag_substeps(
        &self,
        gpu: &Gpu,
        water: &GpuWater,
        soil: &GpuSoil,
        water_dt: Real,
    ) -> Result<(), GpuError> {
        let passes = [("seepage drag: water reaction", &self.water_drag_reaction, Over::Water)];
        self.drag_passes(gpu, water, soil, &passes, [0.0, water_dt], true)
    }

    /// Runs drag `passes` with `[dt, water_dt]` (s); `held` binds the grains' positions kept at
    /// the step's start in place of the current ones.
    fn drag_passes(
        &self,
        gpu: &Gpu,
        water: &GpuWater,
        soil: &GpuSoil,
        passes: &[(&'static str, &Pipeline, Over)],
        [dt, water_dt]: [Real; 2],
        held: bool,
    ) -> Result<(), GpuError> {
        let Some(d) = &self.config.drag else {
            return Ok(());
        };
        let w = water.view()?;
        let s = soil.view()?;
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let grid = r.support_grid.as_ref().ok_or_else(no_state)?;
        let (support_radius, kernel_at_zero, rest_density) = self.kernel_constants();
        let uniform = gpu.uniform(
            "seepage drag",
            &DragUniform {
                support_radius,
                kernel_at_zero,
                rest_density,
                unit_weight: d.unit_weight() as f32,
                water_count: r.water as u32,
                grain_count: r.grains as u32,
                pad0: 0,
                pad1: 0,
                dt: dt as f32,
                water_dt: water_dt as f32,
                pad3: 0.0,
                pad4: 0.0,
            },
        );
        // One list for every entry point (each binds the names it uses).
        let mut bindings = vec![
            ("params", &uniform),
            ("water_position", w.position),
            ("soil_position", if held { &r.soil_start_position } else { s.position }),
            ("soil_velocity", s.velocity),
            ("soil_porosity", &r.soil_porosity),
            ("soil_water_fraction", &r.soil_water_fraction),
            ("soil_wetted_fraction", &r.soil_wetted_fraction),
            ("soil_mean_water_velocity", &r.soil_mean_water_velocity),
            ("grain_drag_coefficient", &r.drag_coefficient),
            ("beta", &r.beta),
            ("water_rate", &r.water_rate),
            ("on_soil", &r.on_soil),
            ("water_force", w.force),
            ("soil_force", s.force),
            ("water_velocity_change", &r.water_velocity_change),
        ];
        bindings.extend(w.grid.named::<4>(WATER_GRID));
        bindings.extend(grid.named::<4>(SOIL_GRID));
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        for (what, pipeline, over) in passes {
            let n = match over {
                Over::Water => r.water,
                Over::Grains => r.grains,
            };
            let bind = gpu.bind(pipeline, &bindings)?;
            gpu.dispatch(
                &mut encoder,
                Kernel::new(seepage::Drag::ID, what),
                pipeline,
                &bind,
                n as u64,
                WORKGROUP_SIZE,
            )?;
        }
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// The coupling fields of the last [`GpuCoupling::fields`], read back (the smoothed
    /// porosity, an intrinsic-model field, stays empty).
    pub fn read_fields(&self, gpu: &Gpu) -> Result<CouplingFields, GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let scalars = |what, b, n| -> Result<Vec<Real>, GpuError> {
            Ok(gpu.read_back::<f32>(what, b, n)?.into_iter().map(Real::from).collect())
        };
        let (nw, ns) = (r.water, r.grains);
        Ok(CouplingFields {
            water_solid_fraction: scalars("water solid fraction", &r.water_solid_fraction, nw)?,
            water_porosity: scalars("water porosity", &r.water_porosity, nw)?,
            water_porosity_smoothed: Vec::new(),
            water_displaced_fraction: scalars("water displaced fraction", &r.water_displaced_fraction, nw)?,
            soil_water_fraction: scalars("soil water fraction", &r.soil_water_fraction, ns)?,
            soil_porosity: scalars("soil porosity", &r.soil_porosity, ns)?,
            soil_mean_water_velocity: gpu
                .read_back::<[f32; 4]>("soil mean water velocity", &r.soil_mean_water_velocity, ns)?
                .iter()
                .map(|p| Vec3::new(p[0].into(), p[1].into(), p[2].into()))
                .collect(),
            soil_saturation: scalars("soil saturation", &r.soil_saturation, ns)?,
            soil_wetted_fraction: scalars("soil wetted fraction", &r.soil_wetted_fraction, ns)?,
        })
    }

    /// The remembered saturation of every grain, read back.
    pub fn saturation_memory(&self, gpu: &Gpu) -> Result<Vec<Real>, GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        Ok(gpu
            .read_back::<f32>("saturation memory", &r.saturation_memory, r.grains)?
            .into_iter()
            .map(Real::from)
            .collect())
    }
}
