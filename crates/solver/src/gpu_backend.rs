//! The GPU backend (cargo feature `gpu`): the step's stages on the device through the `gpu`
//! crate — neighbour search, density and pressure, the WCSPH and Akinci forces (or `sph.dfsph`:
//! its divergence-free solve at stage 2b, laminar viscosity, constant-density solve at 4c, the
//! outcomes recorded and checked as on the CPU), DEM contact
//! with its history, the capillary bridge, the coupling fields, buoyancy, adhesion, the
//! relaxed seepage drag and the integration of both groups, with the grains' sub-steps in the
//! water's step when their bounds are below it (stage 4s, the twin of `cpu_substeps`). The step core (`crate::solver`)
//! keeps the statistics and the clock and chooses each step from the bounds this backend
//! reports: the water's from the maxima the GPU reduces, with the CPU terms' own bound
//! formulas; the soil's (static, [`loam_base::Term::bounds_are_static`]) from the CPU terms at
//! each upload.
//!
//! Each advance call uploads the state (so emitters and restored checkpoints are seen), steps
//! on the device and downloads positions, velocities, angular velocities, density, pressure,
//! the coupling fields and the saturation memory at the end. The contact history stays on the
//! device between calls. The GPU computes in f32 (positions relative to a frame point near the
//! water or the soil).

use crate::config::{GpuSupport, TermConfig};
use crate::error::SolverError;
use crate::solver::{Finish, StepBackend, StepCore, finite};
use loam_base::term::TimeStepBound;
use loam_base::{Forces, Group, Real, State, StepContext, Vec3};
use std::time::Instant;

/// Every active term must be registered with GPU kernels ([`TermConfig::REGISTRY`]); a
/// CPU-only or custom term is refused by name.
fn refuse_terms_without_kernels(core: &StepCore) -> Result<(), SolverError> {
    let refused: Vec<String> = core
        .terms
        .iter()
        .filter_map(|t| match TermConfig::entry_of(t.id()) {
            Some(e) if e.gpu == GpuSupport::Kernels => None,
            Some(e) => Some(format!("`{}` (CPU only)", e.id)),
            None => Some(format!("`{}` (a custom term)", t.id())),
        })
        .collect();
    match refused.is_empty() {
        true => Ok(()),
        false => Err(SolverError::GpuUnsupported(format!(
            "no GPU kernel for {}; run this scene on the CPU backend",
            refused.join(", ")
        ))),
    }
}

/// The device and the kernels of a solver on the GPU backend.
pub(crate) struct GpuBackend {
    gpu: gpu::Gpu,
    step: gpu::GpuStep,
    wcsph: Option<sph_core::Wcsph>,
    dfsph: Option<sph_core::Dfsph>,
    walls: Option<sph_core::AkinciBoundary>,
    /// The static bounds of the uploaded grains (see [`Term::bounds_are_static`]).
    static_bounds: Vec<TimeStepBound>,
    /// The same of the soil-only terms when the grains may take sub-steps (the step core
    /// chooses their count from these).
    static_soil_bounds: Vec<TimeStepBound>,
    /// Whether the current step is timed on the device.
    profiling: bool,
}

impl GpuBackend {
    /// The kernels of the core's terms on the first adapter, and the adapter's description.
    /// Refused, with the reason, when a term or option has no GPU kernel.
    pub(crate) fn new(core: &StepCore) -> Result<(Self, String), SolverError> {
        refuse_terms_without_kernels(core)?;
        // Each host module of the `gpu` crate takes its own terms; the plan refuses, before any
        // adapter is opened, what the kernels do not have.
        let plan = gpu::StepPlan::new(&gpu::StepTerms {
            terms: &core.terms,
            water: core.water,
            soil_material: core.soil_material,
            coupling: &core.coupling_params,
            gravity: core.settings.gravity(),
            reorder_interval: core.settings.reorder_interval,
        })?;
        let gpu = gpu::Gpu::open()?;
        let mut step = plan.build(&gpu)?;
        if core.soil_substeps_enabled {
            step.enable_soil_substeps();
        }
        let description = gpu.adapter_description();
        let backend = GpuBackend {
            gpu,
            step,
            // The water's bounds come from these terms' formulas with the device's maxima.
            wcsph: gpu::term_of(&core.terms),
            dfsph: gpu::term_of(&core.terms),
            walls: gpu::term_of(&core.terms),
            static_bounds: Vec::new(),
            static_soil_bounds: Vec::new(),
            profiling: false,
        };
        Ok((backend, description))
    }

    /// Stages 1–3 on the device; returns the water's maxima (speed, acceleration) after
    /// checking that water and soil are finite.
    fn device_forces(&mut self, core: &StepCore, state: &State) -> Result<(Real, Real), SolverError> {
        let maxima = self.step.forces(&self.gpu)?;
        if maxima.water.is_some_and(|m| !m.finite) {
            return Err(self.non_finite_water(core, state));
        }
        if !maxima.finite() {
            return Err(self.non_finite_soil(state));
        }
        if maxima.most_contacts > gpu::CONTACT_SLOTS {
            return Err(gpu::GpuError::TooMany {
                what: "dem contact: contacts of one grain (history slots on the GPU)",
                count: maxima.most_contacts.into(),
                limit: gpu::CONTACT_SLOTS.into(),
            }
            .into());
        }
        Ok(maxima.water.map_or((0.0, 0.0), |m| (m.max_speed, m.max_acceleration)))
    }

    /// Ends a device profile: its kernel times into the statistics (`Ok` and nothing recorded
    /// when none was started).
    fn end_profile(&mut self, core: &mut StepCore) -> Result<(), SolverError> {
        if std::mem::take(&mut self.profiling) {
            let kernels = self.gpu.take_profile()?;
            let grouped: Vec<(&str, f64)> = kernels.iter().map(|k| (k.group, k.seconds)).collect();
            core.stats.add_gpu_profile(&grouped);
        }
        Ok(())
    }

    fn download(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
        let g = &self.gpu;
        if let Some(w) = self.step.water.as_ref() {
            w.download(g, state)?;
            let (density, pressure) = w.fluid_fields(g)?;
            core.fields.density = density;
            core.fields.pressure = pressure;
            let memory = w.dfsph_memory(g)?;
            let term = core.projection.and_then(|k| core.terms[k].projection());
            if let Some(p) = term.filter(|_| !memory.is_empty())
                && !p.restore_memory(&memory)
            {
                return Err(gpu::GpuError::Order("the GPU's DFSPH memory does not fit its term").into());
            }
        }
        if let Some(s) = self.step.soil.as_ref() {
            s.download(g, state)?;
            s.check_history(g)?;
        }
        if let Some(c) = self.step.coupling.as_ref() {
            let mut fields = c.read_fields(g)?;
            if let Some(w) = self.step.water.as_ref() {
                // The water's fields in the host's order (the device reorders its water).
                for v in [
                    &mut fields.water_solid_fraction,
                    &mut fields.water_porosity,
                    &mut fields.water_displaced_fraction,
                ] {
                    *v = w.to_host_order(g, std::mem::take(v))?;
                }
            }
            core.coupling = fields;
            core.saturation_memory = c.saturation_memory(g)?;
        }
        Ok(())
    }

    /// Counts a DFSPH solve's outcome in the statistics, or stops the run with the term's
    /// error (iteration limit with `on_iteration_limit = "stop"`).
    fn record(
        &self,
        core: &mut StepCore,
        state: &State,
        checked: Result<loam_base::SolveOutcome, loam_base::TermError>,
        density: bool,
    ) -> Result<(), SolverError> {
        let id = sph_core::Dfsph::ID;
        let outcome = checked.map_err(|cause| SolverError::Term { id, cause })?;
        crate::cpu_backend::record_solve(&mut core.stats, density, &outcome, id, state);
        Ok(())
    }

    /// Stage 4s: the grains' `core.soil_substeps` sub-steps in the water step `dt` (s) on the
    /// device; a non-finite grain stops the run by name with the grains put back.
    fn soil_substeps(&mut self, core: &mut StepCore, state: &State, dt: Real) -> Result<(), SolverError> {
        let t = Instant::now();
        let maxima = self.step.finish_soil_substeps(&self.gpu, dt, core.soil_substeps)?;
        core.stats.add_stage("soil_substeps", t.elapsed());
        if maxima.iter().all(|m| m.is_finite()) {
            return Ok(());
        }
        let error = self.non_finite_soil(state);
        if let Some(s) = self.step.soil.as_ref() {
            s.restore_step_start(&self.gpu)?;
        }
        Err(error)
    }

    /// Names the first water particle whose velocity or acceleration is not finite.
    fn non_finite_water(&self, core: &StepCore, state: &State) -> SolverError {
        let w = self.step.water.as_ref().expect("water on the device");
        let mut probe = state.clone();
        let forces = match w.download(&self.gpu, &mut probe).and_then(|_| w.forces(&self.gpu)) {
            Ok(f) => f,
            Err(e) => return e.into(),
        };
        let g = core.settings.gravity();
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
        non_finite_on_device(state, Group::Water, &probe.water.id, bad)
    }

    /// Names the first grain whose velocity, force or torque is not finite.
    fn non_finite_soil(&self, state: &State) -> SolverError {
        let s = self.step.soil.as_ref().expect("soil on the device");
        let mut probe = state.clone();
        let (forces, torques) = match s.download(&self.gpu, &mut probe).and_then(|_| s.read_forces(&self.gpu)) {
            Ok(f) => f,
            Err(e) => return e.into(),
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
        non_finite_on_device(state, Group::Soil, &probe.soil.id, bad)
    }
}

impl StepBackend for GpuBackend {
    fn state_is_on_host(&self) -> bool {
        false
    }

    fn begin(&mut self, core: &mut StepCore, state: &State) -> Result<(), SolverError> {
        let t = Instant::now();
        if !state.water.is_empty() && self.step.water.is_none() {
            return Err(SolverError::GpuUnsupported(format!(
                "the state has {} water particles but the scene has no `sph.wcsph` or `sph.dfsph`: \
                 the GPU backend steps water only with them (run this scene on the CPU backend)",
                state.water.len()
            )));
        }
        if !state.soil.is_empty() && self.step.soil.is_none() {
            return Err(SolverError::GpuUnsupported(format!(
                "the state has {} grains but the scene has no soil material",
                state.soil.len()
            )));
        }
        self.step.upload(&self.gpu, state, &core.saturation_memory)?;
        if let Some(w) = self.step.water.as_mut() {
            w.set_previous_dt(core.previous_dt());
            // The DFSPH warm start, kept in the term in the host's order between calls (and
            // in checkpoints): the uploaded water is in that order.
            if let Some(p) = core.projection.and_then(|k| core.terms[k].projection()) {
                w.restore_dfsph_memory(&self.gpu, &p.memory())?;
            }
        }
        self.static_bounds.clear();
        self.static_soil_bounds.clear();
        let ctx = StepContext::new(state, core.settings.gravity());
        let mut forces = Forces::default();
        forces.reset(state);
        for term in core.terms.iter().filter(|t| t.bounds_are_static()) {
            let out = match core.soil_substeps_enabled && term.soil_only() {
                true => &mut self.static_soil_bounds,
                false => &mut self.static_bounds,
            };
            term.time_step_bounds(&ctx, &forces, out);
        }
        core.stats.add_stage("gpu_transfer", t.elapsed());
        Ok(())
    }

    fn forces(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
        // One step in GPU_PROFILE_EVERY is timed on the device (timestamp queries).
        self.profiling = state.step.is_multiple_of(crate::stats::GPU_PROFILE_EVERY) && self.gpu.start_profile();
        // Stages 0–3 on the device.
        let t = Instant::now();
        let (max_speed, max_acceleration) = self.device_forces(core, state)?;
        core.stats.add_stage("gpu_step", t.elapsed());
        if let (Some(d), Some(outcome)) = (
            &self.dfsph,
            self.step.water.as_ref().and_then(|w| w.divergence_outcome()),
        ) {
            self.record(core, state, d.checked_divergence(outcome), false)?;
        }
        // The bounds, from the CPU terms' formulas (timed with stage 4).
        let t = Instant::now();
        if let Some(w) = &self.wcsph {
            w.bounds_for(max_speed, max_acceleration, &mut core.bounds);
        }
        if let Some(d) = &self.dfsph {
            d.bounds_for(max_speed, max_acceleration, &mut core.bounds);
        }
        if let Some(w) = &self.walls {
            w.bounds(&mut core.bounds);
        }
        core.bounds.extend_from_slice(&self.static_bounds);
        core.soil_bounds.extend_from_slice(&self.static_soil_bounds);
        core.stats.add_stage("time_step", t.elapsed());
        Ok(())
    }

    /// Never hands a step back ([`Finish::Rewound`]): a constant-density solve at its limit
    /// only holds the steps after it (the bound `sph.density_solve`).
    fn finish(&mut self, core: &mut StepCore, state: &mut State, dt: Real) -> Result<Finish, SolverError> {
        // Stages 4a–5 on the device: the contact history with the chosen step, the relaxed
        // drag (eq. 12–13, ERRATA 16), the constant-density solve with `sph.dfsph` ([Bender
        // 2017] Algorithm 3), symplectic Euler for both groups.
        // With soil sub-steps the grains move first (stage 4s, `solver::cpu_substeps`' twin).
        let substeps = core.soil_substeps > 1;
        if substeps {
            self.soil_substeps(core, state, dt)?;
        }
        let t = Instant::now();
        if !substeps {
            self.step.implicit(&self.gpu, dt)?;
        }
        let projected = self.step.project(&self.gpu, dt, core.horizon.max(dt))?;
        if let (Some(d), Some(outcome)) = (&self.dfsph, projected) {
            self.record(core, state, d.checked_density(outcome), true)?;
        }
        match substeps {
            true => self.step.integrate_water(&self.gpu, dt)?,
            false => self.step.integrate(&self.gpu, dt)?,
        }
        core.stats.add_stage("integrate", t.elapsed());
        self.end_profile(core)?;
        Ok(Finish::Taken(projected))
    }

    fn end(&mut self, core: &mut StepCore, state: &mut State) -> Result<(), SolverError> {
        // A failed step leaves its profile open: dropped unrecorded.
        if std::mem::take(&mut self.profiling) {
            let _ = self.gpu.take_profile();
        }
        // The device holds the last good state (a failed step integrates nothing).
        let t = Instant::now();
        self.download(core, state)?;
        core.stats.add_stage("gpu_transfer", t.elapsed());
        Ok(())
    }
}

impl GpuBackend {
    /// The soil's contact history on the device, as numbers for a checkpoint:
    /// `[GPU_HISTORY_TAG, grains, their ids…, slots, (index, key, 6 springs)…]` (every value
    /// an exact u32 or f32); empty without one.
    pub(crate) fn term_history(&self) -> Result<Vec<Real>, SolverError> {
        let Some(h) = self
            .step
            .soil
            .as_ref()
            .map(|s| s.read_history(&self.gpu))
            .transpose()?
            .flatten()
        else {
            return Ok(Vec::new());
        };
        let mut out = Vec::with_capacity(3 + h.ids.len() + 8 * h.slots.len());
        out.push(crate::solver::GPU_HISTORY_TAG);
        out.push(h.ids.len() as Real);
        out.extend(h.ids.iter().map(|&id| Real::from(id)));
        out.push(h.slots.len() as Real);
        for (index, key, springs) in &h.slots {
            out.extend([Real::from(*index), Real::from(*key)]);
            out.extend(springs.iter().map(|&x| Real::from(x)));
        }
        Ok(out)
    }

    /// Restores [`GpuBackend::term_history`]; false when `history` is not one (then nothing
    /// changes).
    pub(crate) fn restore_term_history(&mut self, history: &[Real]) -> Result<bool, SolverError> {
        let Some(parsed) = parse_device_history(history) else {
            return Ok(false);
        };
        if let Some(soil) = self.step.soil.as_mut() {
            soil.restore_history(&self.gpu, &parsed)?;
        }
        Ok(true)
    }
}

/// The device history in the numbers of [`GpuBackend::term_history`], if they are one.
fn parse_device_history(history: &[Real]) -> Option<gpu::DeviceHistory> {
    let as_u32 = |x: Real| (x.fract() == 0.0 && (0.0..=Real::from(u32::MAX)).contains(&x)).then_some(x as u32);
    let (&tag, rest) = history.split_first()?;
    if tag != crate::solver::GPU_HISTORY_TAG {
        return None;
    }
    let (&grains, rest) = rest.split_first()?;
    let grains = as_u32(grains)? as usize;
    let ids = rest
        .get(..grains)?
        .iter()
        .map(|&x| as_u32(x))
        .collect::<Option<Vec<u32>>>()?;
    let (&slots, rest) = rest.get(grains..)?.split_first()?;
    let slots = as_u32(slots)? as usize;
    if rest.len() != 8 * slots {
        return None;
    }
    let slots = rest
        .chunks_exact(8)
        .map(|c| Some((as_u32(c[0])?, as_u32(c[1])?, std::array::from_fn(|k| c[2 + k] as f32))))
        .collect::<Option<Vec<_>>>()?;
    Some(gpu::DeviceHistory { ids, slots })
}

/// The error for a non-finite value found on the device (`None`: the host cannot find it).
fn non_finite_on_device(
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
        None => gpu::GpuError::Order("the GPU reduced a non-finite maximum that the host cannot find").into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use loam_base::Term;

    /// Each registry entry marked [`GpuSupport::Kernels`] has a GPU registration in the `gpu`
    /// crate, and nothing else has: a new term is either GPU-mapped or declared CPU-only.
    #[test]
    fn the_registry_matches_the_gpu_registrations() {
        let mut on_gpu: Vec<&str> = TermConfig::REGISTRY
            .iter()
            .filter(|e| e.gpu == GpuSupport::Kernels)
            .map(|e| e.id)
            .collect();
        let mut registered: Vec<&str> = gpu::GPU_TERMS.concat();
        on_gpu.sort_unstable();
        registered.sort_unstable();
        assert_eq!(on_gpu, registered);
    }

    struct Custom;

    impl Term for Custom {
        fn id(&self) -> &'static str {
            "test.custom"
        }

        fn needs(&self) -> loam_base::term::Needs {
            loam_base::term::Needs::NONE
        }

        fn accumulate(&self, _: &StepContext<'_>, _: &mut Forces) -> Result<(), loam_base::TermError> {
            Ok(())
        }
    }

    /// A term without a GPU registration is refused by name before any adapter is opened.
    #[test]
    fn a_term_without_kernels_is_refused_by_name() {
        let mut state = State::default();
        let mut solver = crate::Solver::builder(&crate::SolverConfig::default())
            .term(Box::new(Custom))
            .build(&mut state)
            .unwrap();
        let e = solver.use_gpu().unwrap_err();
        assert!(matches!(e, SolverError::GpuUnsupported(_)), "{e}");
        assert!(e.to_string().contains("`test.custom` (a custom term)"), "{e}");
        assert!(!solver.on_gpu());
    }
}
