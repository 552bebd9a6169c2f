//! The GPU backend (cargo feature `gpu`): the whole step runs on the GPU through the `gpu`
//! crate — neighbour search, density and pressure, the WCSPH and Akinci forces, DEM contact
//! with its history, the capillary bridge, the coupling fields, buoyancy, adhesion, the
//! relaxed seepage drag and the integration of both groups. The host keeps the run
//! statistics, chooses each step from the maxima the GPU reduces with the CPU's own bound
//! formulas (the soil's bounds depend on radii and masses only and are taken from the CPU
//! terms at each upload), and holds the state between calls.
//!
//! Each [`Solver::advance_to`] uploads the state (so emitters and restored checkpoints are
//! seen), steps on the device and downloads positions, velocities, angular velocities,
//! density, pressure, the coupling fields and the saturation memory at the end. The contact
//! history stays on the device between calls. The GPU computes in f32 (positions relative to a
//! frame point near the water or the soil).

use crate::config::{SolverConfig, TermConfig};
use crate::error::SolverError;
use crate::solver::{Solver, StepReport, choose_step};
use loam_base::term::TimeStepBound;
use loam_base::{Forces, Group, Real, State, StepContext, Vec3};
use std::time::Instant;

/// The device and the kernels of a solver on the GPU backend.
pub(crate) struct GpuBackend {
    gpu: gpu::Gpu,
    step: gpu::GpuStep,
    wcsph: Option<sph_core::Wcsph>,
    walls: Option<sph_core::AkinciBoundary>,
    /// The soil terms' bounds for the uploaded grains (they depend on radii and masses only).
    soil_bounds: Vec<TimeStepBound>,
}

/// Terms the GPU backend runs: all of loam's (a custom term pushed with `Solver::push_term`
/// is refused).
const ON_GPU: &[&str] = TermConfig::IDS;

/// Terms whose time-step bounds do not depend on the state's motion.
const STATIC_BOUNDS: [&str; 2] = [dem_core::DemContact::ID, capillary::CapillaryBridge::ID];

fn gpu_error(e: gpu::GpuError) -> SolverError {
    SolverError::Gpu(e.to_string())
}

impl Solver {
    /// Moves the step onto the GPU. Refused, with the reason, when no adapter exists, the scene
    /// uses a term or option that is not on the GPU, or a custom term was pushed. Returns the
    /// adapter's description.
    pub fn use_gpu(&mut self, config: &SolverConfig) -> Result<String, SolverError> {
        let active = self.term_ids();
        let off_gpu: Vec<&str> = active.iter().copied().filter(|id| !ON_GPU.contains(id)).collect();
        if !off_gpu.is_empty() {
            return Err(SolverError::Gpu(format!(
                "the GPU backend does not run {} (run this scene on the CPU backend)",
                off_gpu.join(", ")
            )));
        }
        if self.needs().coupling && self.coupling_params.pore_pressure == seepage::PorePressure::Intrinsic {
            return Err(SolverError::Gpu(
                "the intrinsic pore model (`[coupling] pore_pressure = \"intrinsic\"`) is not on the GPU \
                 backend; run this scene on the CPU backend"
                    .into(),
            ));
        }
        let water = self.water;
        let gravity = self.settings.gravity();
        // The solver's own validated terms (per-body C_d bound, Γ(S) wired to the water).
        fn typed<T: Clone + 'static>(terms: &[Box<dyn loam_base::Term>]) -> Option<T> {
            terms.iter().find_map(|t| t.as_any().downcast_ref::<T>().cloned())
        }
        let terms = &self.terms;
        let wcsph: Option<sph_core::Wcsph> = typed(terms);
        let walls: Option<sph_core::AkinciBoundary> = typed(terms);
        let contact: Option<dem_core::DemContact> = typed(terms);
        let bridge: Option<capillary::CapillaryBridge> = typed(terms);
        let drag: Option<seepage::Drag> = typed(terms);
        let buoyancy = typed::<seepage::Buoyancy>(terms).is_some();
        let adhesion: Option<adhesion::Adhesion> = typed(terms);
        let known = [
            wcsph.is_some(),
            walls.is_some(),
            contact.is_some(),
            bridge.is_some(),
            drag.is_some(),
            buoyancy,
            adhesion.is_some(),
        ];
        if known.iter().filter(|k| **k).count() != active.len() {
            return Err(SolverError::Gpu(
                "a term was added with `Solver::push_term`: the GPU backend runs only the terms it knows".into(),
            ));
        }
        if wcsph.is_none() && walls.is_some() {
            return Err(SolverError::Gpu(
                "the GPU backend runs `sph.akinci_boundary` only with `sph.wcsph`".into(),
            ));
        }
        let gpu = gpu::Gpu::open().map_err(gpu_error)?;
        let water_kernels = match (&wcsph, water) {
            (Some(w), Some(material)) => Some(
                gpu::GpuWater::new(
                    &gpu,
                    gpu::WaterStepConfig {
                        water: material,
                        viscosity: w.viscosity(),
                        wall_friction: walls.as_ref().map_or(0.0, |w| w.friction()),
                        gravity,
                    },
                )
                .map_err(gpu_error)?,
            ),
            _ => None,
        };
        let coupled = drag.is_some()
            || buoyancy
            || adhesion.is_some()
            || bridge.as_ref().is_some_and(|b| b.is_saturation_dependent());
        let coupling = match (coupled, water, &water_kernels) {
            (true, Some(material), Some(_)) => Some(
                gpu::GpuCoupling::new(
                    &gpu,
                    gpu::CouplingStepConfig {
                        water: material,
                        params: self.coupling_params.clone(),
                        drag,
                        buoyancy,
                        adhesion,
                        gravity,
                    },
                )
                .map_err(gpu_error)?,
            ),
            (true, _, _) => {
                return Err(SolverError::Gpu(
                    "the GPU backend runs the water–soil coupling only with `sph.wcsph`".into(),
                ));
            }
            _ => None,
        };
        // Grains move under gravity even where no soil term acts on them.
        let soil_kernels = if config.soil.is_some() || contact.is_some() || bridge.is_some() || coupling.is_some() {
            Some(
                gpu::GpuSoil::new(
                    &gpu,
                    gpu::SoilStepConfig {
                        contact,
                        bridge,
                        gravity,
                    },
                )
                .map_err(gpu_error)?,
            )
        } else {
            None
        };
        let description = gpu.adapter_description();
        let water_walls = walls.is_some();
        self.gpu = Some(Box::new(GpuBackend {
            gpu,
            step: gpu::GpuStep {
                water: water_kernels,
                soil: soil_kernels,
                coupling,
                water_walls,
            },
            wcsph,
            walls,
            soil_bounds: Vec::new(),
        }));
        Ok(description)
    }

    /// True when the step runs on the GPU.
    pub fn on_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// Steps on the GPU until `t_end` (or once, with `t_end = None`).
    pub(crate) fn gpu_advance(&mut self, state: &mut State, t_end: Option<Real>) -> Result<StepReport, SolverError> {
        let mut backend = self.gpu.take().expect("gpu_advance on the GPU backend");
        let result = self.gpu_steps(&mut backend, state, t_end);
        self.gpu = Some(backend);
        result
    }

    fn gpu_upload(&mut self, b: &mut GpuBackend, state: &State) -> Result<(), SolverError> {
        if !state.water.is_empty() && b.step.water.is_none() {
            return Err(SolverError::Gpu(format!(
                "the state has {} water particles but the scene has no `sph.wcsph`: the GPU backend \
                 steps water only with it (run this scene on the CPU backend)",
                state.water.len()
            )));
        }
        if !state.soil.is_empty() && b.step.soil.is_none() {
            return Err(SolverError::Gpu(format!(
                "the state has {} grains but the scene has no soil material",
                state.soil.len()
            )));
        }
        b.step
            .upload(&b.gpu, state, &self.saturation_memory)
            .map_err(gpu_error)?;
        b.soil_bounds.clear();
        let ctx = StepContext::new(state, self.settings.gravity());
        let mut forces = Forces::default();
        forces.reset(state);
        for term in self.terms.iter().filter(|t| STATIC_BOUNDS.contains(&t.id())) {
            term.time_step_bounds(&ctx, &forces, &mut b.soil_bounds);
        }
        Ok(())
    }

    /// Stages 1–3 on the device; returns the water's maxima (speed, acceleration) after
    /// checking that water and soil are finite.
    fn gpu_forces(&self, b: &mut GpuBackend, state: &mut State) -> Result<(Real, Real), SolverError> {
        let maxima = b.step.forces(&b.gpu).map_err(gpu_error)?;
        if maxima.water.is_some_and(|m| !m.finite) {
            return Err(self.gpu_non_finite_water(b, state));
        }
        if !maxima.finite() {
            return Err(self.gpu_non_finite_soil(b, state));
        }
        if maxima.most_contacts > gpu::CONTACT_SLOTS {
            return Err(gpu_error(gpu::GpuError::TooMany {
                what: "dem contact: contacts of one grain (history slots on the GPU)",
                count: maxima.most_contacts.into(),
                limit: gpu::CONTACT_SLOTS.into(),
            }));
        }
        Ok(maxima.water.map_or((0.0, 0.0), |m| (m.max_speed, m.max_acceleration)))
    }

    fn gpu_steps(
        &mut self,
        b: &mut GpuBackend,
        state: &mut State,
        t_end: Option<Real>,
    ) -> Result<StepReport, SolverError> {
        let t = Instant::now();
        self.gpu_upload(b, state)?;
        self.stats.add_stage("gpu_transfer", t.elapsed());
        let mut report = StepReport {
            dt: 0.0,
            active_bound: "max_dt",
            stability_limit: Real::INFINITY,
        };
        let result = loop {
            let remaining = match t_end {
                Some(end) if end - state.time <= 1e-12 * end.abs().max(1.0) => break Ok(report),
                Some(end) => Some(end - state.time),
                None => None,
            };
            // One step in GPU_PROFILE_EVERY is timed on the device (timestamp queries).
            let profiled = state.step.is_multiple_of(crate::stats::GPU_PROFILE_EVERY) && b.gpu.start_profile();
            // Stages 1–3 on the device.
            let t = Instant::now();
            let (max_speed, max_acceleration) = match self.gpu_forces(b, state) {
                Ok(m) => m,
                Err(e) => {
                    let _ = b.gpu.take_profile();
                    break Err(e);
                }
            };
            self.stats.add_stage("gpu_step", t.elapsed());
            // Stage 4 — the step from the CPU's bound formulas.
            let t = Instant::now();
            self.bounds.clear();
            if let Some(w) = &b.wcsph {
                w.bounds_for(max_speed, max_acceleration, &mut self.bounds);
            }
            if let Some(w) = &b.walls {
                w.bounds(&mut self.bounds);
            }
            self.bounds.extend_from_slice(&b.soil_bounds);
            let (dt, active, stability_limit) =
                match choose_step(&self.settings, &self.bounds, &mut self.stats, state, remaining) {
                    Ok(x) => x,
                    Err(e) => break Err(e),
                };
            self.stats.add_stage("time_step", t.elapsed());
            // Stage 4a–5 on the device: the contact history with the chosen step, the relaxed
            // drag (eq. 12–13, ERRATA 16), symplectic Euler for both groups.
            let t = Instant::now();
            if let Err(e) = self.gpu_finish_step(b, dt) {
                let _ = b.gpu.take_profile();
                break Err(e);
            }
            self.stats.add_stage("integrate", t.elapsed());
            if profiled {
                match b.gpu.take_profile() {
                    Ok(kernels) => {
                        let grouped: Vec<(&str, f64)> =
                            kernels.iter().map(|(l, t)| (gpu::kernel_group(l), *t)).collect();
                        self.stats.add_gpu_profile(&grouped);
                    }
                    Err(e) => break Err(gpu_error(e)),
                }
            }
            state.time += dt;
            state.step += 1;
            self.stats.record_dt(dt, active);
            report = StepReport {
                dt,
                active_bound: active,
                stability_limit,
            };
            if t_end.is_none() {
                break Ok(report);
            }
        };
        // The device holds the last good state (a failed step integrates nothing).
        let t = Instant::now();
        self.gpu_download(b, state)?;
        self.stats.add_stage("gpu_transfer", t.elapsed());
        result
    }

    fn gpu_finish_step(&self, b: &mut GpuBackend, dt: Real) -> Result<(), SolverError> {
        b.step.finish(&b.gpu, dt).map_err(gpu_error)
    }

    fn gpu_download(&mut self, b: &GpuBackend, state: &mut State) -> Result<(), SolverError> {
        let g = &b.gpu;
        if let Some(w) = b.step.water.as_ref() {
            w.download(g, state).map_err(gpu_error)?;
            let (density, pressure) = w.fluid_fields(g).map_err(gpu_error)?;
            self.fields.density = density;
            self.fields.pressure = pressure;
        }
        if let Some(s) = b.step.soil.as_ref() {
            s.download(g, state).map_err(gpu_error)?;
            s.check_history(g).map_err(gpu_error)?;
        }
        if let Some(c) = b.step.coupling.as_ref() {
            let mut fields = c.read_fields(g).map_err(gpu_error)?;
            if let Some(w) = b.step.water.as_ref() {
                // The water's fields in the host's order (the device reorders its water).
                for v in [
                    &mut fields.water_solid_fraction,
                    &mut fields.water_porosity,
                    &mut fields.water_displaced_fraction,
                ] {
                    *v = w.to_host_order(g, std::mem::take(v)).map_err(gpu_error)?;
                }
            }
            self.coupling = fields;
            self.saturation_memory = c.saturation_memory(g).map_err(gpu_error)?;
        }
        Ok(())
    }

    /// Names the first water particle whose velocity or acceleration is not finite.
    fn gpu_non_finite_water(&self, b: &GpuBackend, state: &mut State) -> SolverError {
        let w = b.step.water.as_ref().expect("water on the device");
        let mut probe = state.clone();
        let forces = match w.download(&b.gpu, &mut probe).and_then(|_| w.forces(&b.gpu)) {
            Ok(f) => f,
            Err(e) => return gpu_error(e),
        };
        let g = self.settings.gravity();
        let p = &probe.water;
        let bad = (0..p.len()).find_map(|i| {
            let a = forces[i] / p.mass[i] + g;
            if !finite(&p.velocity[i]) {
                Some((i, "velocity", p.velocity[i]))
            } else if !finite(&a) {
                Some((i, "force", forces[i]))
            } else {
                None
            }
        });
        self.non_finite_error(state, Group::Water, &probe.water.id, bad)
    }

    /// Names the first grain whose velocity, force or torque is not finite.
    fn gpu_non_finite_soil(&self, b: &GpuBackend, state: &mut State) -> SolverError {
        let s = b.step.soil.as_ref().expect("soil on the device");
        let mut probe = state.clone();
        let (forces, torques) = match s.download(&b.gpu, &mut probe).and_then(|_| s.read_forces(&b.gpu)) {
            Ok(f) => f,
            Err(e) => return gpu_error(e),
        };
        let p = &probe.soil;
        let bad = (0..p.len()).find_map(|i| {
            if !finite(&p.velocity[i]) {
                Some((i, "velocity", p.velocity[i]))
            } else if !finite(&forces[i]) {
                Some((i, "force", forces[i]))
            } else if !finite(&torques[i]) {
                Some((i, "torque", torques[i]))
            } else {
                None
            }
        });
        self.non_finite_error(state, Group::Soil, &probe.soil.id, bad)
    }

    fn non_finite_error(
        &self,
        state: &State,
        group: Group,
        ids: &[u32],
        bad: Option<(usize, &'static str, Vec3)>,
    ) -> SolverError {
        match bad {
            Some((i, quantity, value)) => SolverError::NonFinite {
                step: state.step,
                time: state.time,
                group,
                particle_id: ids.get(i).copied().unwrap_or(i as u32),
                quantity,
                value: format!("{:?}", value.as_slice()),
                term: "gpu step (the active terms on the device)",
            },
            None => SolverError::Gpu(format!(
                "the GPU reduced a non-finite {group} maximum that the host cannot find"
            )),
        }
    }
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|c| c.is_finite())
}
