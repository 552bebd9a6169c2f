//! The GPU backend (cargo feature `gpu`): the water step (`sph.wcsph` with
//! `sph.akinci_boundary`) runs on the GPU through the `gpu` crate; the host keeps the run
//! statistics, chooses each step from the maxima the GPU reduces with the CPU's own bound
//! formulas, and holds the state between calls. Soil and the coupling terms are not on the GPU
//! yet: a scene that uses them is refused with the list of terms.
//!
//! Each [`Solver::advance_to`] uploads the state (so emitters and restored checkpoints are
//! seen), steps on the device and downloads positions, velocities, density and pressure at the
//! end. The GPU computes in f32 (positions relative to a frame point near the water).

use crate::config::{SolverConfig, TermConfig};
use crate::error::SolverError;
use crate::solver::{Solver, StepReport, choose_step};
use loam_base::{Group, Real, State, Vec3};
use std::time::Instant;

/// The device and the water kernels of a solver on the GPU backend.
pub(crate) struct GpuBackend {
    gpu: gpu::Gpu,
    water: gpu::GpuWater,
    wcsph: sph_core::Wcsph,
    walls: Option<sph_core::AkinciBoundary>,
}

/// Terms the GPU backend runs.
const ON_GPU: [&str; 2] = [sph_core::Wcsph::ID, sph_core::AkinciBoundary::ID];

fn gpu_error(e: gpu::GpuError) -> SolverError {
    SolverError::Gpu(e.to_string())
}

impl Solver {
    /// Moves the water step onto the GPU. Refused, with the reason, when no adapter exists or
    /// the scene uses a term that is not on the GPU yet. Returns the adapter's description.
    pub fn use_gpu(&mut self, config: &SolverConfig) -> Result<String, SolverError> {
        let off_gpu: Vec<&str> = self.term_ids().into_iter().filter(|id| !ON_GPU.contains(id)).collect();
        if !off_gpu.is_empty() {
            return Err(SolverError::Gpu(format!(
                "the GPU backend runs only {} so far; this scene also uses {} (run it on the CPU backend)",
                ON_GPU.join(" and "),
                off_gpu.join(", ")
            )));
        }
        let water = self
            .water
            .ok_or_else(|| SolverError::Gpu("the GPU backend needs water (`sph.wcsph`)".into()))?;
        let active = self.term_ids();
        let mut wcsph = None;
        let mut walls = None;
        for t in &config.terms {
            match t {
                TermConfig::Wcsph(p) if active.contains(&sph_core::Wcsph::ID) => wcsph = Some(p.validate(&water)?),
                TermConfig::AkinciBoundary(p) if active.contains(&sph_core::AkinciBoundary::ID) => {
                    walls = Some(p.validate(&water)?)
                }
                _ => {}
            }
        }
        let wcsph = wcsph.ok_or_else(|| SolverError::Gpu("the GPU backend needs `sph.wcsph`".into()))?;
        let gpu = gpu::Gpu::open().map_err(gpu_error)?;
        let step_config = gpu::WaterStepConfig {
            water,
            viscosity: wcsph.viscosity(),
            wall_friction: walls.as_ref().map_or(0.0, |w| w.friction()),
            gravity: self.settings.gravity(),
        };
        let kernels = gpu::GpuWater::new(&gpu, step_config).map_err(gpu_error)?;
        let description = gpu.adapter_description();
        self.gpu = Some(Box::new(GpuBackend {
            gpu,
            water: kernels,
            wcsph,
            walls,
        }));
        Ok(description)
    }

    /// True when the water step runs on the GPU.
    pub fn on_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// Steps on the GPU until `t_end` (or once, with `t_end = None`).
    pub(crate) fn gpu_advance(&mut self, state: &mut State, t_end: Option<Real>) -> Result<StepReport, SolverError> {
        if !state.soil.is_empty() {
            return Err(SolverError::Gpu(format!(
                "the state has {} soil grains; soil is not on the GPU backend yet",
                state.soil.len()
            )));
        }
        let mut backend = self.gpu.take().expect("gpu_advance on the GPU backend");
        let result = self.gpu_steps(&mut backend, state, t_end);
        self.gpu = Some(backend);
        result
    }

    fn gpu_steps(
        &mut self,
        b: &mut GpuBackend,
        state: &mut State,
        t_end: Option<Real>,
    ) -> Result<StepReport, SolverError> {
        let t = Instant::now();
        b.water.upload(&b.gpu, state, b.walls.is_some()).map_err(gpu_error)?;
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
            // Stages 1–3 on the device: neighbour search, density and pressure, WCSPH and
            // Akinci forces, and the maxima of |v| and |F/m + g|.
            let t = Instant::now();
            let maxima = match b.water.forces_and_maxima(&b.gpu) {
                Ok(m) => m,
                Err(e) => break Err(gpu_error(e)),
            };
            self.stats.add_stage("gpu_step", t.elapsed());
            if !maxima.finite {
                break Err(self.gpu_non_finite(b, state));
            }
            // Stage 4 — the step from the CPU's bound formulas.
            let t = Instant::now();
            self.bounds.clear();
            b.wcsph
                .bounds_for(maxima.max_speed, maxima.max_acceleration, &mut self.bounds);
            if let Some(w) = &b.walls {
                w.bounds(&mut self.bounds);
            }
            let (dt, active, stability_limit) =
                match choose_step(&self.settings, &self.bounds, &mut self.stats, state, remaining) {
                    Ok(x) => x,
                    Err(e) => break Err(e),
                };
            self.stats.add_stage("time_step", t.elapsed());
            // Stage 5 — symplectic Euler on the device.
            let t = Instant::now();
            if let Err(e) = b.water.integrate(&b.gpu, dt) {
                break Err(gpu_error(e));
            }
            self.stats.add_stage("integrate", t.elapsed());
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
        b.water.download(&b.gpu, state).map_err(gpu_error)?;
        let (density, pressure) = b.water.fluid_fields(&b.gpu).map_err(gpu_error)?;
        self.fields.density = density;
        self.fields.pressure = pressure;
        self.stats.add_stage("gpu_transfer", t.elapsed());
        result
    }

    /// Names the first water particle whose velocity or acceleration is not finite.
    fn gpu_non_finite(&self, b: &GpuBackend, state: &mut State) -> SolverError {
        let mut probe = state.clone();
        let forces = match b
            .water
            .download(&b.gpu, &mut probe)
            .and_then(|_| b.water.forces(&b.gpu))
        {
            Ok(f) => f,
            Err(e) => return gpu_error(e),
        };
        let g = self.settings.gravity();
        let finite = |v: &Vec3| v.iter().all(|c| c.is_finite());
        let w = &probe.water;
        let bad = (0..w.len()).find_map(|i| {
            let a = forces[i] / w.mass[i] + g;
            if !finite(&w.velocity[i]) {
                Some((i, "velocity", w.velocity[i]))
            } else if !finite(&a) {
                Some((i, "force", forces[i]))
            } else {
                None
            }
        });
        match bad {
            Some((i, quantity, value)) => SolverError::NonFinite {
                step: state.step,
                time: state.time,
                group: Group::Water,
                particle_id: w.id.get(i).copied().unwrap_or(i as u32),
                quantity,
                value: format!("{:?}", value.as_slice()),
                term: "gpu: sph.wcsph + sph.akinci_boundary",
            },
            None => SolverError::Gpu("the GPU reduced a non-finite maximum that the host cannot find".into()),
        }
    }
}
