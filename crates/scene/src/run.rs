//! Stepping a scene: the solver plus the emitters that add water over time.

use crate::build::{BuiltScene, EmitterPlan};
use loam_base::{Real, State, Vec3};
use rayon::prelude::*;
use solver::{Solver, SolverError};

/// A scene in progress: solver, state and emitter clocks.
pub struct SceneRunner {
    /// The solver.
    pub solver: Solver,
    /// The state.
    pub state: State,
    emitters: Vec<EmitterPlan>,
    /// Time of the next layer of each emitter, s.
    pub next_emission: Vec<Real>,
    /// Next free water particle id.
    pub next_id: u32,
    spacing: Real,
    mass: Real,
}

impl std::fmt::Debug for SceneRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneRunner")
            .field("time", &self.state.time)
            .field("water", &self.state.water.len())
            .finish_non_exhaustive()
    }
}

/// How close (in spacings) a water particle may be to an emitter's slot before the slot is
/// left out: closer than ¾ spacing a pair's kernel weight is already twice a neighbour's at
/// rest, and nearer still the pressure solve blows the two apart in one step.
pub const EMIT_CLEARANCE_SPACINGS: Real = 0.75;

impl SceneRunner {
    /// Builds the solver for a built scene.
    pub fn new(scene: BuiltScene) -> Result<Self, SolverError> {
        let mut state = scene.state;
        let mut solver = Solver::new(&scene.config, &mut state)?;
        let (lo, hi) = scene.domain;
        solver.set_domain(lo, hi);
        solver.set_walls(scene.walls.clone());
        let mass = solver.water().map_or(0.0, |w| w.particle_mass());
        let next_id = state.water.id.iter().copied().max().map_or(0, |m| m + 1);
        Ok(SceneRunner {
            next_emission: scene.emitters.iter().map(|e| e.start).collect(),
            emitters: scene.emitters,
            solver,
            state,
            next_id,
            spacing: 2.0 * scene.particle_radius,
            mass,
        })
    }

    /// Restores the emitter clocks and id counter (from a checkpoint).
    pub fn restore(&mut self, state: State, next_emission: Vec<Real>, next_id: u32) {
        self.state = state;
        self.next_emission = next_emission;
        self.next_id = next_id;
        self.solver.refresh_fluid_fields(&self.state);
    }

    /// Adds every emitter layer that is due at the current time. Each layer sits where it
    /// would be had it left the nozzle on time, so layers stay one spacing apart. A slot with a
    /// water particle already closer than [`EMIT_CLEARANCE_SPACINGS`] (water that came back
    /// into the nozzle) is left out and counted (`emission_blocked`): a particle put on top of
    /// another would be blown apart by the pressure solve.
    fn emit(&mut self) {
        let t = self.state.time;
        let clearance = EMIT_CLEARANCE_SPACINGS * self.spacing;
        for (k, e) in self.emitters.iter().enumerate() {
            while self.next_emission[k] <= t + 1e-12 && self.next_emission[k] <= e.end {
                let travelled = e.speed * (t - self.next_emission[k]);
                let centre = e.center + e.direction * travelled;
                let reach = e.disc.iter().map(|o| o.norm()).fold(0.0, Real::max) + clearance;
                let near: Vec<Vec3> = self
                    .state
                    .water
                    .position
                    .par_iter()
                    .filter(|x| (*x - centre).norm_squared() < reach * reach)
                    .copied()
                    .collect();
                let v = e.direction * e.speed;
                let mut blocked = 0;
                for off in &e.disc {
                    let x = centre + off;
                    if near.iter().any(|y| (y - x).norm_squared() < clearance * clearance) {
                        blocked += 1;
                        continue;
                    }
                    let w = &mut self.state.water;
                    w.position.push(x);
                    w.velocity.push(v);
                    w.angular_velocity.push(Vec3::zeros());
                    w.mass.push(self.mass);
                    w.radius.push(0.5 * self.spacing);
                    w.id.push(self.next_id);
                    self.next_id += 1;
                }
                self.solver.stats_mut().emission_blocked += blocked;
                self.next_emission[k] += self.spacing / e.speed;
            }
        }
    }

    /// Advances to `t_end`, emitting on the way.
    pub fn advance_to(&mut self, t_end: Real) -> Result<(), SolverError> {
        loop {
            self.emit();
            let next_emit = self
                .emitters
                .iter()
                .zip(&self.next_emission)
                .filter(|(e, t)| **t <= e.end)
                .map(|(_, t)| *t)
                .fold(Real::INFINITY, Real::min);
            let stop = t_end.min(next_emit);
            self.solver.advance_to(&mut self.state, stop)?;
            if stop >= t_end {
                return Ok(());
            }
        }
    }
}
