//! The soil on the GPU: DEM contact with its history (`shaders/dem_contact.wgsl`, twin of
//! `dem.contact`), the capillary bridge with `Γ(S)` (`shaders/capillary_bridge.wgsl`, twin of
//! `capillary.bridge`) and the soil's symplectic Euler with rotation
//! (`shaders/soil_integrate.wgsl`, twin of `solver::integrate` and `solver::integrate_rotation`).
//!
//! The contact history (tangential and rolling springs) lives on the device: each grain keeps
//! up to [`CONTACT_SLOTS`] contacts keyed by the partner's stable id (wall particles: `WALL |
//! index`), as seen from itself. It survives re-uploads of the same grains (same ids in the
//! same order, as the soil group is never reordered), so a run split into frames keeps its
//! springs. A grain with more contacts than slots loses the history of the extra ones; the
//! step's maxima carry the count (`GpuStep::maxima`, so the solver stops at that step with
//! [`GpuError::TooMany`]), and [`GpuSoil::check_history`] reports it too.

use crate::context::{Gpu, GpuError, Kernel, Pipeline, WORKGROUP_SIZE};
use crate::grid::{GpuGrid, GridKernels, SOIL_GRID, WALL_GRID, pack_positions, padded_plan};
use crate::step::{StepTerms, group, term_of};
use bytemuck::{Pod, Zeroable};
use capillary::CapillaryBridge;
use dem_core::{ContactLaw, DemContact};
use loam_base::{NeighborGrid, Real, State, Vec3};

crate::sources::shaders! {
    dem_contact => with_grid { "Contact" => ContactUniform },
    soil_integrate => with_grid { "Integrate" => IntegrateUniform },
    capillary_bridge => with_curve { "Bridge" => BridgeUniform },
}

/// Contacts (grains and wall particles) whose history one grain keeps on the device. A dense
/// packing of equal spheres has 12 neighbours; a grain in a sampled corner touches a few wall
/// particles more.
pub const CONTACT_SLOTS: u32 = 20;

const EMPTY: u32 = u32::MAX;

/// The contact history on the device as a checkpoint keeps it: the ids of the grains it
/// belongs to (in their order at the upload), and each used slot — its index
/// (`grain × CONTACT_SLOTS + slot`), its key (the partner) and its springs (tangential and
/// rolling, m, as the shader's f32).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeviceHistory {
    /// The grains' ids.
    pub ids: Vec<u32>,
    /// The used slots: index, key, `[tangential xyz, rolling xyz]`.
    pub slots: Vec<(u32, u32, [f32; 6])>,
}

/// The soil terms on the device (each `None` when the scene does not use it).
#[derive(Debug, Clone)]
pub struct SoilStepConfig {
    /// `dem.contact`.
    pub contact: Option<DemContact>,
    /// `capillary.bridge` (an inert one, γ = 0 everywhere, is left out).
    pub bridge: Option<CapillaryBridge>,
    /// Gravity, m/s².
    pub gravity: Vec3,
}

/// The terms these kernels run (the GPU registration of the soil; see [`crate::GPU_TERMS`]).
pub const TERMS: &[&str] = &[DemContact::ID, CapillaryBridge::ID];

impl SoilStepConfig {
    /// The soil step of a scene: whenever grains move (a soil material, a soil term, or the
    /// coupling, `coupled`), else `None`.
    pub fn from_terms(t: &StepTerms<'_>, coupled: bool) -> Option<Self> {
        let contact = term_of::<DemContact>(t.terms);
        let bridge = term_of::<CapillaryBridge>(t.terms);
        let moves = t.soil_material || contact.is_some() || bridge.is_some() || coupled;
        moves.then_some(SoilStepConfig {
            contact,
            bridge,
            gravity: t.gravity,
        })
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct ContactUniform {
    material: [f32; 4],
    friction: [f32; 4],
    flags: [u32; 4],
    slots: [u32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct BridgeUniform {
    curve: [f32; 4],
    geometry: [f32; 4],
    flags: [u32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub(crate) struct IntegrateUniform {
    gravity_dt: [f32; 4],
    count: [u32; 4],
}

/// The soil of a state on the device and the kernels that step it.
#[derive(Debug)]
pub struct GpuSoil {
    config: SoilStepConfig,
    grid_kernels: GridKernels,
    contact_forces: Pipeline,
    advance_history: Pipeline,
    bridge: Pipeline,
    integrate: Pipeline,
    maxima: Pipeline,
    add_held_forces: Pipeline,
    empty: crate::density::EmptyGrid,
    resident: Option<Resident>,
    history: Option<History>,
}

#[derive(Debug)]
struct Resident {
    frame: Vec3,
    plan: NeighborGrid,
    grains: usize,
    r_max: Real,
    /// xyz: position in the frame, w: radius.
    position: wgpu::Buffer,
    /// xyz: velocity, w: mass.
    velocity: wgpu::Buffer,
    /// xyz: angular velocity, w: the id's bits.
    spin: wgpu::Buffer,
    force: wgpu::Buffer,
    torque: wgpu::Buffer,
    walls: Option<GpuGrid>,
    /// Zeros, the saturation a bridge reads when `Γ` does not depend on it.
    zero_saturation: wgpu::Buffer,
    /// The maxima reduction's uniform and result (`u32` × 4), made once per upload.
    maxima: (wgpu::Buffer, wgpu::Buffer),
    /// The soil grid of the last [`GpuSoil::forces`].
    grid: Option<GpuGrid>,
    /// What soil sub-steps keep from the step's start ([`GpuSoil::keep_own_forces`]).
    kept: Option<Kept>,
}

/// The step's start kept for soil sub-steps: the grains' own (contact, bridge) forces and
/// torques, the totals with the water's terms, and the grains' state (restored when a
/// sub-step fails, so a failed step moves nothing). vec4 each, one per grain.
#[derive(Debug)]
struct Kept {
    own_force: wgpu::Buffer,
    own_torque: wgpu::Buffer,
    total_force: wgpu::Buffer,
    total_torque: wgpu::Buffer,
    position: wgpu::Buffer,
    velocity: wgpu::Buffer,
    spin: wgpu::Buffer,
}

#[derive(Debug)]
struct History {
    ids: Vec<u32>,
    key: wgpu::Buffer,
    spring: wgpu::Buffer,
    next_key: wgpu::Buffer,
    next_spring: wgpu::Buffer,
    overflow: wgpu::Buffer,
}

fn no_state() -> GpuError {
    GpuError::Wgpu {
        what: "soil step",
        reason: "no state uploaded".into(),
    }
}

impl GpuSoil {
    /// Compiles the kernels.
    pub fn new(gpu: &Gpu, config: SoilStepConfig) -> Result<Self, GpuError> {
        let contact = wgsl::dem_contact();
        let integrate = wgsl::soil_integrate();
        Ok(GpuSoil {
            config,
            grid_kernels: GridKernels::new(gpu)?,
            contact_forces: gpu.pipeline("dem contact forces", &contact, "contact_forces")?,
            advance_history: gpu.pipeline("dem contact history", &contact, "advance_history")?,
            bridge: gpu.pipeline("capillary bridge", &wgsl::capillary_bridge(), "bridge_forces")?,
            integrate: gpu.pipeline("soil integrate", &integrate, "integrate_soil")?,
            maxima: gpu.pipeline("soil maxima", &integrate, "soil_maxima")?,
            add_held_forces: gpu.pipeline("soil sub-steps: held forces", &integrate, "add_held_forces")?,
            empty: crate::density::EmptyGrid::new(gpu)?,
            resident: None,
            history: None,
        })
    }

    /// The soil grid's cell: the largest reach of the active terms (the CPU solver's
    /// `soil_range`).
    fn soil_range(&self, state: &State) -> Real {
        use loam_base::Term;
        let a = self.config.contact.as_ref().map_or(0.0, |c| c.soil_range(state));
        let b = self.config.bridge.as_ref().map_or(0.0, |c| c.soil_range(state));
        a.max(b)
    }

    /// Uploads the soil of `state` with positions relative to `frame` (the water's, so that
    /// coupling kernels see one frame; `None`: the soil grid's own origin), and the walls (as
    /// contact and bridge partners). Returns the frame. The contact history is kept when the
    /// grains are the same as at the last upload (same ids), else it starts empty.
    pub fn upload(&mut self, gpu: &Gpu, state: &State, frame: Option<Vec3>) -> Result<Vec3, GpuError> {
        let soil = &state.soil;
        if soil.len() >= 1 << 24 {
            return Err(GpuError::TooMany {
                what: "soil step: grains",
                count: soil.len() as u64,
                limit: 1 << 24,
            });
        }
        let r_max = soil.radius.iter().copied().fold(0.0, Real::max);
        // Without a soil–soil term no soil grid is built (a cell of a diameter keeps the plan valid).
        let range = match self.soil_range(state) {
            r if r > 0.0 => r,
            _ => (2.0 * r_max).max(1e-6),
        };
        let plan = padded_plan(range, &soil.position);
        let frame = frame.unwrap_or_else(|| plan.origin());
        let position = gpu.upload("soil positions", &pack_positions(&soil.position, &soil.radius, frame))?;
        let velocity = gpu.upload(
            "soil velocities",
            &pack_positions(&soil.velocity, &soil.mass, Vec3::zeros()),
        )?;
        // w: the id's bits, copied as they are (an f64 round trip could change a NaN pattern).
        let spin: Vec<[f32; 4]> = soil
            .angular_velocity
            .iter()
            .zip(&soil.id)
            .map(|(w, id)| [w.x as f32, w.y as f32, w.z as f32, f32::from_bits(*id)])
            .collect();
        let spin = gpu.upload("soil angular velocities", &spin)?;
        let force = gpu.storage("soil forces", 16 * soil.len() as u64)?;
        let torque = gpu.storage("soil torques", 16 * soil.len() as u64)?;
        let with_walls = !state.boundary.is_empty()
            && (self.config.contact.is_some() || self.config.bridge.as_ref().is_some_and(|b| b.with_boundaries()));
        let walls = if with_walls {
            let b = &state.boundary;
            let mut wall_plan = NeighborGrid::new(range);
            wall_plan.plan(&b.position);
            let buffer = gpu.upload("soil: wall positions", &pack_positions(&b.position, &b.volume, frame))?;
            Some(GpuGrid::build(
                gpu,
                &self.grid_kernels,
                &buffer,
                b.len(),
                &wall_plan,
                frame,
            )?)
        } else {
            None
        };
        if self.config.contact.is_some() && self.history.as_ref().is_none_or(|history| history.ids != soil.id) {
            let slots = soil.len() as u64 * CONTACT_SLOTS as u64;
            let keys = vec![EMPTY; slots as usize];
            self.history = Some(History {
                ids: soil.id.clone(),
                key: gpu.upload("contact history keys", &keys)?,
                spring: gpu.storage("contact history springs", 32 * slots)?,
                next_key: gpu.upload("contact history keys", &keys)?,
                next_spring: gpu.storage("contact history springs", 32 * slots)?,
                overflow: gpu.upload("contact history overflow", &[0u32; 4])?,
            });
        }
        self.resident = Some(Resident {
            frame,
            plan,
            grains: soil.len(),
            r_max,
            position,
            velocity,
            spin,
            force,
            torque,
            walls,
            zero_saturation: gpu.storage("zero saturation", 4 * soil.len() as u64)?,
            maxima: {
                let g = self.config.gravity;
                (
                    gpu.uniform(
                        "soil maxima",
                        &IntegrateUniform {
                            gravity_dt: [g.x as f32, g.y as f32, g.z as f32, 0.0],
                            count: [soil.len() as u32, 0, 0, 0],
                        },
                    ),
                    gpu.storage("soil maxima", 16)?,
                )
            },
            grid: None,
            kept: None,
        });
        Ok(frame)
    }

    fn contact_uniform(&self, r: &Resident, dt: Real) -> Option<ContactUniform> {
        let c = self.config.contact.as_ref()?;
        let s = c.soil();
        Some(ContactUniform {
            material: [
                s.youngs_modulus as f32,
                s.pair_modulus as f32,
                s.damping_ratio as f32,
                s.tangential_ratio as f32,
            ],
            friction: [
                s.tan_friction as f32,
                s.rolling_friction as f32,
                r.r_max as f32,
                dt as f32,
            ],
            flags: [
                u32::from(s.contact_law == ContactLaw::Hertz),
                u32::from(s.rotation),
                r.grains as u32,
                u32::from(r.walls.is_some()),
            ],
            slots: [CONTACT_SLOTS, 0, 0, 0],
        })
    }

    fn contact_bind(
        &self,
        gpu: &Gpu,
        pipeline: &Pipeline,
        r: &Resident,
        grid: &GpuGrid,
        dt: Real,
    ) -> Result<Option<wgpu::BindGroup>, GpuError> {
        let (Some(u), Some(history)) = (self.contact_uniform(r, dt), self.history.as_ref()) else {
            return Ok(None);
        };
        let uniform = gpu.uniform("dem contact", &u);
        let mut bindings = vec![
            ("params", &uniform),
            ("position", &r.position),
            ("velocity", &r.velocity),
            ("spin", &r.spin),
            ("history_key", &history.key),
            ("history_spring", &history.spring),
            ("force", &r.force),
            ("torque", &r.torque),
            ("next_key", &history.next_key),
            ("next_spring", &history.next_spring),
            ("overflow", &history.overflow),
        ];
        bindings.extend(grid.named::<4>(SOIL_GRID));
        bindings.extend(self.empty.or_grid::<4>(r.walls.as_ref(), WALL_GRID));
        Ok(Some(gpu.bind(pipeline, &bindings)?))
    }

    /// Bins the grains and computes the contact and bridge forces and torques of the current
    /// state into the device's accumulators (zeroed first). `saturation` (`array<f32>`, one per
    /// grain) is read when the bridge depends on it.
    pub fn forces(&mut self, gpu: &Gpu, saturation: Option<&wgpu::Buffer>) -> Result<(), GpuError> {
        let mut r = self.resident.take().ok_or_else(no_state)?;
        let result = self.forces_on(gpu, &mut r, saturation);
        self.resident = Some(r);
        result
    }

    fn forces_on(&self, gpu: &Gpu, r: &mut Resident, saturation: Option<&wgpu::Buffer>) -> Result<(), GpuError> {
        let n = r.grains;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        encoder.clear_buffer(&r.force, 0, None);
        encoder.clear_buffer(&r.torque, 0, None);
        let bridge_acts = self.config.bridge.as_ref().is_some_and(|b| !b.is_inert());
        if self.config.contact.is_none() && !bridge_acts {
            // No soil–soil term: the grains are binned only by the coupling (at its own cell).
            gpu.queue().submit([encoder.finish()]);
            return Ok(());
        }
        let grid = GpuGrid::rebuild(gpu, &self.grid_kernels, &r.position, n, &r.plan, r.frame, r.grid.take())?;
        if let Some(bind) = self.contact_bind(gpu, &self.contact_forces, r, &grid, 0.0)? {
            gpu.dispatch(
                &mut encoder,
                Kernel::new(dem_core::DemContact::ID, "dem contact forces"),
                &self.contact_forces,
                &bind,
                n as u64,
                WORKGROUP_SIZE,
            )?;
        }
        if let Some(b) = self.config.bridge.as_ref().filter(|b| !b.is_inert()) {
            let curve = b.curve();
            let theta = b.contact_angle();
            let frac = b.volume_fraction();
            let dependent = b.is_saturation_dependent();
            if dependent && saturation.is_none() {
                return Err(GpuError::Wgpu {
                    what: "capillary bridge",
                    reason: "Γ depends on the saturation but no saturation was given".into(),
                });
            }
            let uniform = gpu.uniform(
                "capillary bridge",
                &BridgeUniform {
                    curve: [
                        curve.initial as f32,
                        curve.optimum_saturation as f32,
                        curve.optimum as f32,
                        curve.saturated as f32,
                    ],
                    geometry: [
                        theta as f32,
                        frac as f32,
                        // d_rup / R: V_lb / R³ = 8 · fraction for every pair
                        capillary::rupture::rupture_distance(1.0, 8.0 * frac, theta) as f32,
                        b.range(r.r_max) as f32,
                    ],
                    flags: [
                        n as u32,
                        u32::from(b.with_boundaries() && r.walls.is_some()),
                        u32::from(dependent),
                        0,
                    ],
                },
            );
            let sat = saturation.unwrap_or(&r.zero_saturation);
            let mut bindings = vec![
                ("params", &uniform),
                ("position", &r.position),
                ("saturation", sat),
                ("force", &r.force),
            ];
            bindings.extend(grid.named::<4>(SOIL_GRID));
            bindings.extend(self.empty.or_grid::<3>(r.walls.as_ref(), WALL_GRID));
            let bind = gpu.bind(&self.bridge, &bindings)?;
            gpu.dispatch(
                &mut encoder,
                Kernel::new(capillary::CapillaryBridge::ID, "capillary bridge"),
                &self.bridge,
                &bind,
                n as u64,
                WORKGROUP_SIZE,
            )?;
        }
        gpu.queue().submit([encoder.finish()]);
        r.grid = Some(grid);
        Ok(())
    }

    /// Advances the contact history with the step `dt` (s) from the state the last
    /// [`GpuSoil::forces`] saw (twin of `DemContact::advance_history`).
    pub fn advance_history(&mut self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        if self.config.contact.is_none() {
            return Ok(());
        }
        let Some(grid) = r.grid.as_ref() else {
            return Err(GpuError::Wgpu {
                what: "dem contact history",
                reason: "no forces computed on this state".into(),
            });
        };
        let Some(bind) = self.contact_bind(gpu, &self.advance_history, r, grid, dt)? else {
            return Ok(());
        };
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        gpu.dispatch(
            &mut encoder,
            Kernel::new(dem_core::DemContact::ID, "dem contact history"),
            &self.advance_history,
            &bind,
            r.grains as u64,
            WORKGROUP_SIZE,
        )?;
        gpu.queue().submit([encoder.finish()]);
        let h = self.history.as_mut().expect("a contact term has a history");
        std::mem::swap(&mut h.key, &mut h.next_key);
        std::mem::swap(&mut h.spring, &mut h.next_spring);
        Ok(())
    }

    /// The contact history on the device (for a checkpoint); `None` without a contact term or
    /// before the first upload.
    pub fn read_history(&self, gpu: &Gpu) -> Result<Option<DeviceHistory>, GpuError> {
        let Some(h) = self.history.as_ref() else {
            return Ok(None);
        };
        let n = h.ids.len() * CONTACT_SLOTS as usize;
        let keys: Vec<u32> = gpu.read_back("contact history keys", &h.key, n)?;
        let springs: Vec<[f32; 8]> = gpu.read_back("contact history springs", &h.spring, n)?;
        let slots = keys
            .iter()
            .zip(&springs)
            .enumerate()
            .filter(|(_, (key, _))| **key != EMPTY)
            .map(|(i, (key, s))| (i as u32, *key, [s[0], s[1], s[2], s[4], s[5], s[6]]))
            .collect();
        Ok(Some(DeviceHistory {
            ids: h.ids.clone(),
            slots,
        }))
    }

    /// Puts a history read by [`GpuSoil::read_history`] back on the device (a resumed run):
    /// the next upload of the same grains keeps it. A slot outside the grains is an error.
    pub fn restore_history(&mut self, gpu: &Gpu, history: &DeviceHistory) -> Result<(), GpuError> {
        if self.config.contact.is_none() {
            return Ok(());
        }
        let n = history.ids.len() * CONTACT_SLOTS as usize;
        let mut keys = vec![EMPTY; n];
        let mut springs = vec![[0.0f32; 8]; n];
        for &(i, key, s) in &history.slots {
            let Some(slot) = keys.get_mut(i as usize) else {
                return Err(GpuError::Wgpu {
                    what: "contact history",
                    reason: format!("slot {i} is beyond the {n} slots of {} grains", history.ids.len()),
                });
            };
            *slot = key;
            springs[i as usize] = [s[0], s[1], s[2], 0.0, s[3], s[4], s[5], 0.0];
        }
        let empty = vec![EMPTY; n];
        self.history = Some(History {
            ids: history.ids.clone(),
            key: gpu.upload("contact history keys", &keys)?,
            spring: gpu.upload("contact history springs", &springs)?,
            next_key: gpu.upload("contact history keys", &empty)?,
            next_spring: gpu.storage("contact history springs", 32 * n as u64)?,
            overflow: gpu.upload("contact history overflow", &[0u32; 4])?,
        });
        Ok(())
    }

    /// An error when some grain had more contacts than [`CONTACT_SLOTS`] since the history was
    /// made (their history was dropped: those contacts lost their springs).
    pub fn check_history(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let Some(h) = self.history.as_ref() else {
            return Ok(());
        };
        let most: Vec<u32> = gpu.read_back("contact history overflow", &h.overflow, 1)?;
        if most[0] > CONTACT_SLOTS {
            return Err(GpuError::TooMany {
                what: "dem contact: contacts of one grain (history slots on the GPU)",
                count: most[0] as u64,
                limit: CONTACT_SLOTS as u64,
            });
        }
        Ok(())
    }

    /// Soil sub-steps: keeps the grains' own forces and torques (after [`GpuSoil::forces`],
    /// before the water's terms add theirs).
    pub fn keep_own_forces(&mut self, gpu: &Gpu) -> Result<(), GpuError> {
        let r = self.resident.as_mut().ok_or_else(no_state)?;
        let bytes = 16 * r.grains as u64;
        if r.kept.is_none() {
            let b = |what| gpu.storage(what, bytes);
            r.kept = Some(Kept {
                own_force: b("soil sub-steps: own forces")?,
                own_torque: b("soil sub-steps: own torques")?,
                total_force: b("soil sub-steps: total forces")?,
                total_torque: b("soil sub-steps: total torques")?,
                position: b("soil sub-steps: start positions")?,
                velocity: b("soil sub-steps: start velocities")?,
                spin: b("soil sub-steps: start angular velocities")?,
            });
        }
        let k = r.kept.as_ref().expect("made above");
        gpu.copy_buffers(&[(&r.force, &k.own_force), (&r.torque, &k.own_torque)], bytes);
        Ok(())
    }

    /// Soil sub-steps: keeps the total forces and torques (every term's) and the grains' state
    /// of the step's start (after [`GpuSoil::keep_own_forces`] and the water's terms).
    pub fn keep_step_start(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let (r, k) = self.kept()?;
        gpu.copy_buffers(
            &[
                (&r.force, &k.total_force),
                (&r.torque, &k.total_torque),
                (&r.position, &k.position),
                (&r.velocity, &k.velocity),
                (&r.spin, &k.spin),
            ],
            16 * r.grains as u64,
        );
        Ok(())
    }

    /// Soil sub-steps: adds the water's terms' forces of the step's start, held, to the
    /// accumulators (after a sub-step's [`GpuSoil::forces`]).
    pub fn add_held_forces(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let (r, k) = self.kept()?;
        let uniform = gpu.uniform(
            "soil sub-steps: held forces",
            &IntegrateUniform {
                gravity_dt: [0.0; 4],
                count: [r.grains as u32, 0, 0, 0],
            },
        );
        gpu.run_kernel(
            Kernel::new(group::SOIL_SUBSTEPS, "soil sub-steps: held forces"),
            &self.add_held_forces,
            &[
                ("params", &uniform),
                ("accumulated_force", &r.force),
                ("accumulated_torque", &r.torque),
                ("own_force", &k.own_force),
                ("own_torque", &k.own_torque),
                ("total_force", &k.total_force),
                ("total_torque", &k.total_torque),
            ],
            r.grains as u64,
            WORKGROUP_SIZE,
        )
    }

    /// Soil sub-steps: puts the grains back in their state of the step's start (a sub-step
    /// failed; the step moves nothing).
    pub fn restore_step_start(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let (r, k) = self.kept()?;
        gpu.copy_buffers(
            &[
                (&k.position, &r.position),
                (&k.velocity, &r.velocity),
                (&k.spin, &r.spin),
            ],
            16 * r.grains as u64,
        );
        Ok(())
    }

    fn kept(&self) -> Result<(&Resident, &Kept), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let k = r.kept.as_ref().ok_or(GpuError::Wgpu {
            what: "soil sub-steps",
            reason: "the step's own forces were not kept".into(),
        })?;
        Ok((r, k))
    }

    /// Symplectic Euler with rotation over the step `dt` (s), with the forces on the device.
    pub fn integrate(&self, gpu: &Gpu, dt: Real) -> Result<(), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let g = self.config.gravity;
        let uniform = gpu.uniform(
            "soil integrate",
            &IntegrateUniform {
                gravity_dt: [g.x as f32, g.y as f32, g.z as f32, dt as f32],
                count: [r.grains as u32, 0, 0, 0],
            },
        );
        gpu.run_kernel(
            Kernel::new(group::INTEGRATE, "soil integrate"),
            &self.integrate,
            &[
                ("params", &uniform),
                ("position", &r.position),
                ("velocity", &r.velocity),
                ("spin", &r.spin),
                ("force", &r.force),
                ("torque", &r.torque),
            ],
            r.grains as u64,
            WORKGROUP_SIZE,
        )
    }

    /// The largest speed (m/s), acceleration `|F/m + g|` (m/s²) and spin-up rate `|τ/I|`
    /// (rad/s²) of the grains with the forces now on the device (one read-back); a non-finite
    /// value comes back as infinity.
    pub fn maxima(&self, gpu: &Gpu) -> Result<[Real; 3], GpuError> {
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        let maxima = self.record_maxima(gpu, &mut encoder)?;
        gpu.queue().submit([encoder.finish()]);
        let bits: Vec<u32> = gpu.read_back("soil maxima", &maxima, 4)?;
        Ok(Self::maxima_from(&bits).0)
    }

    /// Records the soil's maxima into `encoder`; returns the buffer it fills (`u32` × 4: the
    /// ordered bits of |v|², |F/m + g|², |τ/I|², and the most contacts of a grain beyond the
    /// slots since the history was made, 0 when none).
    pub(crate) fn record_maxima(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<wgpu::Buffer, GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let (uniform, maxima) = &r.maxima;
        encoder.clear_buffer(maxima, 0, None);
        let bind = gpu.bind(
            &self.maxima,
            &[
                ("params", uniform),
                ("position", &r.position),
                ("velocity", &r.velocity),
                ("force", &r.force),
                ("torque", &r.torque),
                ("maxima", maxima),
            ],
        )?;
        gpu.dispatch(
            encoder,
            Kernel::new(group::MAXIMA, "soil maxima"),
            &self.maxima,
            &bind,
            r.grains as u64,
            WORKGROUP_SIZE,
        )?;
        if let Some(h) = &self.history {
            encoder.copy_buffer_to_buffer(&h.overflow, 0, maxima, 12, 4);
        }
        Ok(maxima.clone())
    }

    /// `(speed, acceleration, spin-up rate)` and the most contacts of a grain from what
    /// [`GpuSoil::record_maxima`] wrote.
    pub(crate) fn maxima_from(bits: &[u32]) -> ([Real; 3], u32) {
        (
            [0, 1, 2].map(|k| {
                if bits[k] >= 0x7f80_0000 {
                    Real::INFINITY
                } else {
                    Real::from(f32::from_bits(bits[k])).sqrt()
                }
            }),
            bits[3],
        )
    }

    /// Writes the device's positions, velocities and angular velocities into `state`.
    pub fn download(&self, gpu: &Gpu, state: &mut State) -> Result<(), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let read = |what, b| gpu.read_back::<[f32; 4]>(what, b, r.grains);
        let (x, v, w) = (
            read("soil positions", &r.position)?,
            read("soil velocities", &r.velocity)?,
            read("soil angular velocities", &r.spin)?,
        );
        let to_vec = |p: &[f32; 4]| Vec3::new(p[0].into(), p[1].into(), p[2].into());
        let s = &mut state.soil;
        for i in 0..r.grains.min(s.len()) {
            s.position[i] = r.frame + to_vec(&x[i]);
            s.velocity[i] = to_vec(&v[i]);
            s.angular_velocity[i] = to_vec(&w[i]);
        }
        Ok(())
    }

    /// The forces (N) and torques (N m) on the device, read back.
    pub fn read_forces(&self, gpu: &Gpu) -> Result<(Vec<Vec3>, Vec<Vec3>), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let to_vecs = |v: Vec<[f32; 4]>| {
            v.iter()
                .map(|p| Vec3::new(p[0].into(), p[1].into(), p[2].into()))
                .collect()
        };
        Ok((
            to_vecs(gpu.read_back("soil forces", &r.force, r.grains)?),
            to_vecs(gpu.read_back("soil torques", &r.torque, r.grains)?),
        ))
    }

    /// Sets every soil force and torque on the device to zero (to look at one coupling term
    /// alone).
    pub fn clear_forces(&self, gpu: &Gpu) -> Result<(), GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        let mut encoder = gpu.device().create_command_encoder(&Default::default());
        encoder.clear_buffer(&r.force, 0, None);
        encoder.clear_buffer(&r.torque, 0, None);
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// The device buffers of the uploaded grains, for the coupling kernels.
    pub(crate) fn view(&self) -> Result<SoilView<'_>, GpuError> {
        let r = self.resident.as_ref().ok_or_else(no_state)?;
        Ok(SoilView {
            grains: r.grains,
            frame: r.frame,
            position: &r.position,
            velocity: &r.velocity,
            force: &r.force,
        })
    }
}

/// The device buffers of the uploaded grains.
pub(crate) struct SoilView<'a> {
    pub(crate) grains: usize,
    pub(crate) frame: Vec3,
    /// xyz: position in the frame, w: radius.
    pub(crate) position: &'a wgpu::Buffer,
    /// xyz: velocity, w: mass.
    pub(crate) velocity: &'a wgpu::Buffer,
    pub(crate) force: &'a wgpu::Buffer,
}
