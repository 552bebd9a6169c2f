//! Stages 4a–5 when the grains take sub-steps in the water's step (`[solver]
//! max_soil_substeps`): the water steps once by `Δt_w`, the grains `k` times by
//! `Δt_s = Δt_w / k`.
//!
//! 4a. the history of the water's terms over `Δt_w`;
//! 4b. the implicit parts: a relaxation ([`loam_base::Relaxation`], the seepage drag) is built
//!     from the step's start; any other implicit part is applied once over `Δt_w`, its force on
//!     the grains held;
//! 4s. `k` soil sub-steps: the soil-only terms ([`Term::soil_only`]: contacts, liquid bridges)
//!     at the grains' current positions (the first from stage 3's state), their history over
//!     `Δt_s`; the forces of the other terms on the grains (buoyancy, adhesion) held from
//!     stage 3; the drag relaxed exactly over `Δt_s`; symplectic Euler over `Δt_s`;
//! 4c. the water's reaction to the drag (the sum over the sub-steps), then the pressure
//!     projection with `Δt_w`;
//! 5.  symplectic Euler of the water over `Δt_w`, and the grains' new state written (nothing is
//!     written before every check passed).

use super::*;
use loam_base::Relaxation;

impl CpuBackend {
    /// Stages 4a–5 with `core.soil_substeps` soil sub-steps in the water step `dt` (s).
    pub(super) fn finish_with_soil_substeps(
        &mut self,
        core: &mut StepCore,
        state: &mut State,
        dt: Real,
    ) -> Result<Finish, SolverError> {
        let sub_dt = dt / Real::from(core.soil_substeps);
        // Stage 4a — the water's terms' history over the water step (the soil's: per sub-step).
        let t = Instant::now();
        {
            let ctx = self.context(parts!(core), state);
            for term in core.terms.iter_mut().filter(|t| !t.soil_only()) {
                term.advance_history(&ctx, dt);
            }
        }
        core.stats.add_stage("contact_history", t.elapsed());

        // Stage 4b — what the grains feel from the other terms, held; the relaxations.
        let t = Instant::now();
        let held = self.held_soil_forces(core, state, dt);
        core.stats.add_stage("implicit_forces", t.elapsed());
        let (own, held, mut relaxations) = held?;

        // Stage 4s — the soil's sub-steps, on a copy of the grains.
        let t = Instant::now();
        let soil = self.soil_substeps(core, state, own, &held, &mut relaxations, sub_dt);
        core.stats.add_stage("soil_substeps", t.elapsed());
        let soil = soil?;

        // Stage 4c — the water's reaction (eq. 13, summed over the sub-steps), then the
        // pressure projection with the water's step.
        for r in &relaxations {
            r.water_reaction(dt, &mut self.forces.water);
        }
        if let Some(i) = self.forces.water.par_iter().position_first(|f| !finite(f)) {
            let f = self.forces.water[i];
            return Err(non_finite(
                state,
                Group::Water,
                i,
                "force",
                format!("{:?}", f.as_slice()),
                "seepage.drag",
            ));
        }
        let outcome = self.project(core, state, dt)?;

        // Stage 5 — symplectic Euler of the water over Δt_w; the grains' state of the last sub-step.
        let t = Instant::now();
        let g = core.settings.gravity();
        check_integration(state, &state.water, &self.forces.water, Group::Water, g, dt)?;
        integrate(&mut state.water, &self.forces.water, g, dt);
        state.soil = soil;
        core.stats.add_stage("integrate", t.elapsed());
        Ok(Finish::Taken(outcome))
    }

    /// Stage 4b with sub-steps: the soil-only terms' forces at the step's start (the first
    /// sub-step's), the forces of every other term on the grains (stage 3's total less the
    /// soil-only part, plus any implicit part without a relaxation, whose force on the water is
    /// added now), and the relaxations of the other implicit parts.
    #[allow(clippy::type_complexity)]
    fn held_soil_forces(
        &mut self,
        core: &StepCore,
        state: &State,
        dt: Real,
    ) -> Result<(Forces, Forces, Vec<Box<dyn Relaxation>>), SolverError> {
        let ctx = self.context(parts!(core), state);
        let mut own = Forces::default();
        own.reset(state);
        for term in core.terms.iter().filter(|t| t.soil_only()) {
            term.accumulate(&ctx, &mut own)
                .map_err(|cause| SolverError::Term { id: term.id(), cause })?;
        }
        let minus =
            |total: &[Vec3], part: &[Vec3]| -> Vec<Vec3> { total.par_iter().zip(part).map(|(a, b)| a - b).collect() };
        let mut held = Forces {
            water: Vec::new(),
            soil: minus(&self.forces.soil, &own.soil),
            soil_torque: minus(&self.forces.soil_torque, &own.soil_torque),
        };
        let mut relaxations = Vec::new();
        let mut on_water: Option<Vec<Vec3>> = None;
        for term in core.terms.iter().filter(|t| !t.soil_only()) {
            let id = term.id();
            if let Some(relaxation) = term.relaxation(&ctx) {
                relaxations.push(relaxation.map_err(|cause| SolverError::Term { id, cause })?);
                continue;
            }
            let mut implicit = Forces::default();
            implicit.reset(state);
            if let Some(done) = term.accumulate_implicit(&ctx, dt, &mut implicit) {
                done.map_err(|cause| SolverError::Term { id, cause })?;
                match on_water.as_mut() {
                    Some(w) => add_to(w, &implicit.water),
                    None => on_water = Some(implicit.water),
                }
                add_to(&mut held.soil, &implicit.soil);
                add_to(&mut held.soil_torque, &implicit.soil_torque);
            }
        }
        if let Some(w) = on_water {
            add_to(&mut self.forces.water, &w);
        }
        Ok((own, held, relaxations))
    }

    /// Stage 4s: the grains' sub-steps on a copy of them (the state keeps its grains until
    /// every check passed); returns the grains after the last.
    fn soil_substeps(
        &mut self,
        core: &mut StepCore,
        state: &mut State,
        own: Forces,
        held: &Forces,
        relaxations: &mut [Box<dyn Relaxation>],
        sub_dt: Real,
    ) -> Result<ParticleSet, SolverError> {
        // The grains' own state, with the walls (lent, not copied) and no water.
        let mut sub = State {
            time: state.time,
            step: state.step,
            water: ParticleSet::default(),
            soil: state.soil.clone(),
            boundary: std::mem::take(&mut state.boundary),
        };
        let result = self.run_soil_substeps(core, &mut sub, own, held, relaxations, sub_dt);
        state.boundary = std::mem::take(&mut sub.boundary);
        result.map(|()| sub.soil)
    }

    fn run_soil_substeps(
        &mut self,
        core: &mut StepCore,
        sub: &mut State,
        mut own: Forces,
        held: &Forces,
        relaxations: &mut [Box<dyn Relaxation>],
        sub_dt: Real,
    ) -> Result<(), SolverError> {
        let g = core.settings.gravity();
        for j in 0..core.soil_substeps {
            if j > 0 {
                self.soil_grid.rebuild(&sub.soil.position);
                self.soil_only_forces(core, sub, &mut own)?;
            }
            {
                let ctx = self.context(parts!(core), sub);
                for term in core.terms.iter_mut().filter(|t| t.soil_only()) {
                    term.advance_history(&ctx, sub_dt);
                }
                for term in core.terms.iter().filter(|t| t.soil_only()) {
                    if let Some(done) = term.accumulate_implicit(&ctx, sub_dt, &mut own) {
                        done.map_err(|cause| SolverError::Term { id: term.id(), cause })?;
                    }
                }
            }
            add_to(&mut own.soil, &held.soil);
            add_to(&mut own.soil_torque, &held.soil_torque);
            for r in relaxations.iter_mut() {
                r.sub_step(&sub.soil.velocity, sub_dt, &mut own.soil);
            }
            check_integration(sub, &sub.soil, &own.soil, Group::Soil, g, sub_dt)?;
            check_rotation(sub, &own.soil_torque, sub_dt)?;
            integrate(&mut sub.soil, &own.soil, g, sub_dt);
            integrate_rotation(&mut sub.soil, &own.soil_torque, sub_dt);
        }
        Ok(())
    }

    /// The soil-only terms' forces at the grains' current positions (a sub-step's stage 3),
    /// checked (a non-finite force names its term).
    fn soil_only_forces(&self, core: &mut StepCore, sub: &State, own: &mut Forces) -> Result<(), SolverError> {
        own.reset(sub);
        let ctx = self.context(parts!(core), sub);
        for term in core.terms.iter().filter(|t| t.soil_only()) {
            let t = Instant::now();
            let done = term.accumulate(&ctx, own);
            core.stats.add_term(term.id(), t.elapsed());
            done.map_err(|cause| SolverError::Term { id: term.id(), cause })?;
        }
        check_forces(&core.terms, own, &ctx, |t, c, f| {
            if t.soil_only() { t.accumulate(c, f) } else { Ok(()) }
        })
    }
}

/// `a[i] += b[i]` for every `i`.
fn add_to(a: &mut [Vec3], b: &[Vec3]) {
    a.par_iter_mut().zip(b).for_each(|(x, y)| *x += y);
}
