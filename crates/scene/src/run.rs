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

    /// Adds every emitter layer that is due at the current time ([`next_layer`]). A slot with
    /// a water particle already closer than [`EMIT_CLEARANCE_SPACINGS`] (water that came back
    /// into the nozzle) is left out and counted (`emission_blocked`): a particle put on top of
    /// another would be blown apart by the pressure solve.
    fn emit(&mut self) {
        let t = self.state.time;
        while let Some(layer) = next_layer(&self.emitters, &mut self.next_emission, t, self.spacing) {
            let near: Vec<Vec3> = self
                .state
                .water
                .position
                .par_iter()
                .filter(|x| (*x - layer.centre).norm_squared() < layer.reach * layer.reach)
                .copied()
                .collect();
            let blocked = layer.blocked_by(&near);
            let water = &mut self.state.water;
            let placed = layer.place(&blocked, self.mass, &mut self.next_id, water);
            self.solver.stats_mut().emission_blocked += (blocked.len() - placed) as u64;
        }
    }

    /// Advances to `t_end`, emitting on the way.
    pub fn advance_to(&mut self, t_end: Real) -> Result<(), SolverError> {
        loop {
            self.emit();
            let stop = t_end.min(next_emission_time(&self.emitters, &self.next_emission));
            self.solver.advance_to(&mut self.state, stop)?;
            if stop >= t_end {
                return Ok(());
            }
        }
    }
}

/// The time of the next layer of any emitter, s (∞ when none is left).
pub fn next_emission_time(emitters: &[EmitterPlan], next_emission: &[Real]) -> Real {
    emitters
        .iter()
        .zip(next_emission)
        .filter(|(e, t)| **t <= e.end)
        .map(|(_, t)| *t)
        .fold(Real::INFINITY, Real::min)
}

/// One layer of an emitter: its slots, where each sits had it left the nozzle on time (so that
/// layers stay one spacing apart), and their velocity.
#[derive(Debug, Clone)]
pub struct Layer {
    /// The layer's centre, m.
    pub centre: Vec3,
    /// How far from the centre water can block a slot, m.
    pub reach: Real,
    /// The slots' positions, m.
    pub slots: Vec<Vec3>,
    /// The emitted velocity, m/s.
    pub velocity: Vec3,
    /// The emitted particles' radius, m.
    pub radius: Real,
    clearance: Real,
}

/// The next layer due at time `t` (s), emitter by emitter in order, advancing that emitter's
/// clock in `next_emission`; `None` when none is due. `spacing`: the water's, m.
pub fn next_layer(emitters: &[EmitterPlan], next_emission: &mut [Real], t: Real, spacing: Real) -> Option<Layer> {
    let clearance = EMIT_CLEARANCE_SPACINGS * spacing;
    let (k, e) = emitters
        .iter()
        .enumerate()
        .find(|(k, e)| next_emission[*k] <= t + 1e-12 && next_emission[*k] <= e.end)?;
    let travelled = e.speed * (t - next_emission[k]);
    let centre = e.center + e.direction * travelled;
    next_emission[k] += spacing / e.speed;
    Some(Layer {
        centre,
        reach: e.disc.iter().map(|o| o.norm()).fold(0.0, Real::max) + clearance,
        slots: e.disc.iter().map(|off| centre + off).collect(),
        velocity: e.direction * e.speed,
        radius: 0.5 * spacing,
        clearance,
    })
}

impl Layer {
    /// Which slots water at `near` (m) blocks: a particle closer than the clearance.
    pub fn blocked_by(&self, near: &[Vec3]) -> Vec<bool> {
        let c2 = self.clearance * self.clearance;
        self.slots
            .iter()
            .map(|x| near.iter().any(|y| (y - x).norm_squared() < c2))
            .collect()
    }

    /// Appends the slots not `blocked` to `water` as particles of mass `mass` (kg), with ids
    /// from `next_id` on (which it advances); returns how many it placed.
    pub fn place(&self, blocked: &[bool], mass: Real, next_id: &mut u32, water: &mut loam_base::ParticleSet) -> usize {
        let mut placed = 0;
        for (x, _) in self.slots.iter().zip(blocked).filter(|(_, b)| !**b) {
            water.position.push(*x);
            water.velocity.push(self.velocity);
            water.angular_velocity.push(Vec3::zeros());
            water.mass.push(mass);
            water.radius.push(self.radius);
            water.id.push(*next_id);
            *next_id += 1;
            placed += 1;
        }
        placed
    }
}

/// The imbalance (largest rank cost over the mean) past which a run over ranks is cut anew.
pub const REBALANCE_THRESHOLD: Real = 1.1;

/// The cost of a water particle and of a grain per step a run over ranks balances: equal,
/// as measured on this project's machine (benches/README, "strong and weak scaling": 0.94 M
/// water particle-steps/s with WCSPH, 1.1 M grain-steps/s with the funnel's DEM and capillary
/// bridges, one thread each).
pub const REBALANCE_WEIGHTS: solver::decomposition::CostWeights =
    solver::decomposition::CostWeights { water: 1.0, soil: 1.0 };

/// A scene in progress over several ranks (issue 16): this rank's [`RankRun`] plus the
/// emitters, which every rank runs alike. A layer's slot is decided by the rank that owns it
/// (against its own water and its ghosts), the decisions are shared (one exchange a layer), and
/// every rank numbers the placed particles as one process does and keeps those it owns or
/// holds as ghosts.
///
/// [`RankRun`]: solver::distributed::RankRun
pub struct RankedRunner {
    /// This rank's run.
    pub run: solver::distributed::RankRun,
    emitters: Vec<EmitterPlan>,
    /// Time of the next layer of each emitter, s.
    pub next_emission: Vec<Real>,
    /// Next free water particle id.
    pub next_id: u32,
    /// Slots left out because water was there (over every rank).
    pub emission_blocked: u64,
    spacing: Real,
    mass: Real,
}

impl RankedRunner {
    /// This rank's share of `scene` (the same on every rank) over `collective`, split by
    /// particle count; the watchdog's domain and walls set.
    pub fn new(
        scene: &BuiltScene,
        collective: std::sync::Arc<dyn solver::distributed::Collective>,
    ) -> Result<Self, SolverError> {
        let decomposition = solver::decomposition::Decomposition::by_count(&scene.state, collective.size())
            .map_err(|e| SolverError::Ranks(e.to_string()))?;
        let mut run = solver::distributed::RankRun::start(collective, &scene.config, &scene.state, decomposition)?;
        let (lo, hi) = scene.domain;
        run.solver_mut().set_domain(lo, hi);
        run.solver_mut().set_walls(scene.walls.clone());
        let mass = run.solver().water().map_or(0.0, |w| w.particle_mass());
        // Cut anew at the reorder steps when the ranks' costs are 10 % uneven. The costs are
        // counts at fixed weights, not times: a run over ranks is then the same from run to
        // run and after a resume, bit for bit (measured times are not).
        let every = u64::from(scene.config.settings.reorder_interval);
        run.set_rebalance((every > 0).then_some(solver::distributed::Rebalance {
            every,
            threshold: REBALANCE_THRESHOLD,
            weights: Some(REBALANCE_WEIGHTS),
        }));
        Ok(RankedRunner {
            run,
            next_emission: scene.emitters.iter().map(|e| e.start).collect(),
            emitters: scene.emitters.clone(),
            next_id: scene.state.water.id.iter().copied().max().map_or(0, |m| m + 1),
            emission_blocked: 0,
            spacing: 2.0 * scene.particle_radius,
            mass,
        })
    }

    /// The run's time, s.
    pub fn time(&self) -> Real {
        self.run.owned().time
    }

    /// Every layer due now, as [`SceneRunner`]'s emission places them.
    fn emit(&mut self) -> Result<(), SolverError> {
        let t = self.time();
        let me = self.run.collective().rank();
        let size = self.run.collective().size();
        while let Some(layer) = next_layer(&self.emitters, &mut self.next_emission, t, self.spacing) {
            let near = self.run.water_near(&layer.centre, layer.reach);
            let mine: Vec<bool> = layer
                .slots
                .iter()
                .map(|x| self.run.decomposition().owner(x) == me)
                .collect();
            let decided: Vec<Real> = layer
                .blocked_by(&near)
                .iter()
                .zip(&mine)
                .map(|(b, m)| Real::from(u8::from(*b && *m)))
                .collect();
            let all = self.run.collective().exchange(vec![decided; size])?;
            let blocked: Vec<bool> = (0..layer.slots.len())
                .map(|k| all.iter().any(|d| d.get(k).is_some_and(|v| *v > 0.0)))
                .collect();
            let mut new = loam_base::ParticleSet::default();
            let placed = layer.place(&blocked, self.mass, &mut self.next_id, &mut new);
            self.emission_blocked += (blocked.len() - placed) as u64;
            self.run.add_water(&new);
        }
        Ok(())
    }

    /// What this rank needs to go on from here ([`RankRun::snapshot`](solver::distributed::RankRun::snapshot)
    /// and the emitters' clocks), as numbers for a checkpoint.
    pub fn snapshot(&mut self) -> Vec<Real> {
        let mut out = vec![self.next_emission.len() as Real];
        out.extend(&self.next_emission);
        out.extend([Real::from(self.next_id), self.emission_blocked as Real]);
        out.extend(self.run.snapshot());
        out
    }

    /// Goes on from a [`RankedRunner::snapshot`] of this rank of the same scene over as many
    /// ranks; an error, and the emitters unchanged, otherwise.
    pub fn restore(&mut self, snapshot: &[Real]) -> Result<(), SolverError> {
        let bad = || SolverError::Ranks("the rank's checkpoint does not fit this scene's emitters".into());
        let (&n, rest) = snapshot.split_first().ok_or_else(bad)?;
        if n as usize != self.emitters.len() || rest.len() < self.emitters.len() + 2 {
            return Err(bad());
        }
        let (clocks, rest) = rest.split_at(self.emitters.len());
        self.run.restore(&rest[2..])?;
        self.next_emission = clocks.to_vec();
        self.next_id = rest[0] as u32;
        self.emission_blocked = rest[1] as u64;
        Ok(())
    }

    /// Advances to `t_end` (s), emitting on the way; the steps taken.
    pub fn advance_to(&mut self, t_end: Real) -> Result<usize, SolverError> {
        let mut steps = 0;
        loop {
            self.emit()?;
            let stop = t_end.min(next_emission_time(&self.emitters, &self.next_emission));
            steps += self.run.advance_to(stop)?.len();
            if stop >= t_end {
                return Ok(steps);
            }
        }
    }
}
