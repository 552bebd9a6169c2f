//! A run over several processes (*ranks*, issue 16, in progress): each rank steps its own
//! particles with the ghosts it received, and hands its particles on after the step.
//!
//! * [`Collective`]: what the ranks do together — an all-to-all exchange of numbers and the
//!   minimum over ranks. `loam` implements it over MPI (feature `mpi`); [`ThreadRanks`] over
//!   threads of one process (tests, and a check that needs no MPI). The solver itself never
//!   names a transport.
//! * [`RankRun`]: one rank's run. Each step it builds its part ([`Decomposition::part`]: its
//!   own particles and [`GHOST_RANGES`] interaction ranges of ghosts), steps it with a
//!   [`Solver`] joined to the other ranks ([`Solver::join_ranks`]: the step bounds over own
//!   particles only, the step the minimum over ranks), and then, in one exchange, sends each
//!   of its particles to its owner after the step (migration, every step) and, as a ghost, to
//!   every other rank within the halo — with the contact springs it heads and its grain's
//!   wetness memory.
//!
//! Not yet over ranks (refused with [`SolverError::Ranks`]): a pressure projection
//! (`sph.dfsph`: its solves need a reduction per convergence check and exchanges between
//! iterations), the GPU backend. Every rank holds every boundary particle, and particles
//! migrate every step.

mod solve;
mod transport;

pub(crate) use solve::{RankLink, RankSolve};
use transport::Clocked;
pub use transport::{Collective, Communication, ThreadRanks};

use crate::decomposition::{Decomposition, GHOST_RANGES, ParticleRecord, RECORD_NUMBERS};
use crate::{Solver, SolverConfig, SolverError, StepReport, join_term_histories};
use loam_base::term::{CouplingFields, FluidFields};
use loam_base::{Group, ParticleSet, Real, State, Vec3};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The name of the step bound when another rank's particles set the step.
pub const OTHER_RANK_BOUND: &str = "another_rank";

/// A pressure projection's memory of the water particles a rank received, by id
/// ([`Solver::water_memory`]: `width` numbers a particle).
#[derive(Debug, Default)]
struct WaterMemory {
    width: usize,
    at: HashMap<u32, usize>,
    numbers: Vec<Real>,
}

impl WaterMemory {
    /// Adds the memory `numbers` of the water among `records` (in their order); `None` when
    /// they do not match.
    fn add(&mut self, records: &[Real], numbers: &[Real]) -> Option<()> {
        let water = records.chunks_exact(RECORD_NUMBERS).filter(|r| r[0] == 0.0);
        if self.width == 0 {
            return numbers.is_empty().then_some(());
        }
        if numbers.len() != water.clone().count() * self.width {
            return None;
        }
        for (r, m) in water.zip(numbers.chunks_exact(self.width)) {
            self.at.insert(r[1] as u32, self.numbers.len());
            self.numbers.extend_from_slice(m);
        }
        Some(())
    }

    /// The memory of `water`, in its order (empty when there is none).
    fn of(&self, water: &ParticleSet) -> Vec<Real> {
        if self.width == 0 {
            return Vec::new();
        }
        let mut out = Vec::with_capacity(water.len() * self.width);
        for id in &water.id {
            match self.at.get(id) {
                Some(&k) => out.extend_from_slice(&self.numbers[k..k + self.width]),
                None => out.extend(std::iter::repeat_n(0.0, self.width)),
            }
        }
        out
    }
}

/// Whether a particle at `x` that `owner` owns is a ghost of rank `q` of `decomposition`: it
/// lies within `ghost_range` (m) of `q`'s region. The handoff and the solves' exchanges decide
/// by it alike.
fn is_ghost_on(decomposition: &Decomposition, ghost_range: Real, x: &Vec3, q: usize, owner: usize) -> bool {
    q != owner && decomposition.region(q).distance_squared(x) <= ghost_range * ghost_range
}

/// What a rank sends after a step, by destination ([`RankRun::route`]).
struct Routes {
    /// Whether the grains carry a wetness memory.
    has_memory: bool,
    /// Numbers per water particle of the pressure projection's memory.
    width: usize,
    own_records: Vec<Vec<Real>>,
    ghost_records: Vec<Vec<Real>>,
    own_water_memory: Vec<Vec<Real>>,
    ghost_water_memory: Vec<Vec<Real>>,
    /// Each grain sent: its owner now and its position.
    grains: HashMap<u32, (usize, Vec3)>,
    /// This rank's piece of the frame ([`FRAME_NUMBERS`] a particle).
    frame: Vec<Real>,
}

/// Numbers before a handoff message's parts: whether the grains carry a wetness memory, and
/// the numbers per water particle of the pressure projection's memory.
const HANDOFF_HEADER: usize = 2;

/// The first number of a [`RankRun::snapshot`]'s header.
const SNAPSHOT_TAG: Real = -16.0;

/// Parts of a handoff message: own and ghost records, their springs, their water memory.
const HANDOFF_PARTS: usize = 6;

/// One rank's run ([`RankRun::start`], [`RankRun::step`]).
pub struct RankRun {
    collective: Arc<Clocked>,
    decomposition: Arc<Decomposition>,
    config: SolverConfig,
    /// How far from its region a rank sees ghosts, m: [`GHOST_RANGES`] interaction ranges.
    ghost_range: Real,
    /// The number of terms (the layout of a term history).
    terms: usize,
    /// This rank's own particles, each group in ascending id, and every boundary particle.
    owned: State,
    /// The wetness memory of each own grain, once the solver keeps one.
    memory: Option<Vec<Real>>,
    /// The ghost records for the next step.
    ghosts: Vec<Real>,
    /// The pressure projection's memory of the own and ghost water for the next step.
    water_memory: WaterMemory,
    /// Pieces of term history for the next step (the springs the own grains and the ghost
    /// grains head), to join.
    springs: Vec<Vec<Real>>,
    /// The rank's solver, built for the whole scene (its grids' cells, the boundary's volumes,
    /// the soil sub-steps as one process's) and given the rank's part before each step
    /// ([`Solver::replace_particles`]).
    solver: Solver,
    /// This rank's particles after the last step as [`FRAME_NUMBERS`] numbers each: their
    /// records and the fields a frame shows ([`RankRun::gather`]).
    frame: Vec<Real>,
    /// When to look at the ranks' balance.
    rebalance: Option<Rebalance>,
    rebalances: u64,
    last_imbalance: Real,
    /// Water particle-steps and grain-steps of this rank's parts so far (ghosts included: the
    /// rank computes them).
    particle_steps: [Real; 2],
}

/// When a run over ranks is cut anew ([`RankRun::set_rebalance`]): every `every` steps, when the
/// largest rank cost over the mean (water particles and grains at `weights`) passes
/// `threshold`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rebalance {
    /// Steps between two looks.
    pub every: u64,
    /// The imbalance past which the particles are bisected again.
    pub threshold: Real,
    /// The cost of a water particle and of a grain; `None`: measured over the run so far
    /// (the terms' time over the particle-steps, summed over the ranks).
    pub weights: Option<crate::decomposition::CostWeights>,
}

/// Numbers per particle of a gathered frame: its [`ParticleRecord`], then for water its
/// density (kg/m³), pressure (Pa) and porosity, for a grain its saturation, porosity and 0.
pub const FRAME_NUMBERS: usize = RECORD_NUMBERS + 3;

/// Every rank's particles on rank 0 ([`RankRun::gather`]), each group in ascending id, with the
/// fields of the step that led to them.
#[derive(Debug, Clone, Default)]
pub struct Gathered {
    /// The particles, and this rank's boundary.
    pub state: State,
    /// Water density and pressure, per water particle of `state`.
    pub fluid: FluidFields,
    /// Water porosity, grain porosity and saturation, per particle of `state` (the other
    /// coupling fields are empty).
    pub coupling: CouplingFields,
}

impl RankRun {
    /// This rank's run of `whole` (the scene's start, the same on every rank) under
    /// `config`, split by `decomposition`. An error for a scene the run over ranks does not
    /// support yet.
    pub fn start(
        collective: Arc<dyn Collective>,
        config: &SolverConfig,
        whole: &State,
        decomposition: Decomposition,
    ) -> Result<Self, SolverError> {
        if decomposition.ranks() != collective.size() {
            return Err(SolverError::Ranks(format!(
                "a decomposition into {} regions for {} ranks",
                decomposition.ranks(),
                collective.size()
            )));
        }
        let mut probe = whole.clone();
        let mut solver = Solver::new(config, &mut probe)?;
        let ghost_range = GHOST_RANGES * solver.interaction_range(whole);
        let rank = collective.rank();
        // Each group in ascending id (what the handoff looks its own particles up by).
        let (owned, _) = decomposition.owned(rank, whole, &[]);
        let mut owned = Decomposition::part(&owned, &[], &[], &[])
            .map_err(|e| SolverError::Ranks(e.to_string()))?
            .state;
        owned.boundary = probe.boundary;
        let ghosts = decomposition.ghost_records(rank, whole, &[], ghost_range);
        let collective = Arc::new(Clocked {
            inner: collective,
            nanoseconds: AtomicU64::new(0),
            numbers_sent: AtomicU64::new(0),
        });
        let decomposition = Arc::new(decomposition);
        solver.join_ranks(collective.clone(), decomposition.clone(), ghost_range)?;
        Ok(RankRun {
            collective,
            decomposition,
            config: config.clone(),
            ghost_range,
            terms: solver.term_ids().len(),
            owned,
            memory: None,
            ghosts,
            water_memory: WaterMemory::default(),
            springs: Vec::new(),
            solver,
            frame: Vec::new(),
            rebalance: None,
            rebalances: 0,
            last_imbalance: 1.0,
            particle_steps: [0.0; 2],
        })
    }

    /// The rank's solver, to set the watchdog's domain and walls or read the statistics of
    /// its steps.
    pub fn solver_mut(&mut self) -> &mut Solver {
        &mut self.solver
    }

    /// The statistics of this rank's steps (its own bounds, stages and terms).
    pub fn stats(&self) -> &crate::RunStats {
        self.solver.stats()
    }

    /// The rank's solver.
    pub fn solver(&self) -> &Solver {
        &self.solver
    }

    /// The ranks (this run's operations over them are counted in
    /// [`RankRun::communication`]).
    pub fn collective(&self) -> &dyn Collective {
        self.collective.as_ref()
    }

    /// The water this rank holds (its own and its ghosts for the next step) within `reach`
    /// (m) of `centre`, m: every water particle within `reach` of a point in its region when
    /// `reach` is at most the ghost range.
    pub fn water_near(&self, centre: &Vec3, reach: Real) -> Vec<Vec3> {
        let r2 = reach * reach;
        let ghosts = self
            .ghosts
            .chunks_exact(RECORD_NUMBERS)
            .filter(|r| r[0] == 0.0)
            .map(|r| Vec3::new(r[2], r[3], r[4]));
        self.owned
            .water
            .position
            .iter()
            .copied()
            .chain(ghosts)
            .filter(|x| (x - centre).norm_squared() < r2)
            .collect()
    }

    /// Adds water that every rank adds alike between two steps (an emitter's layer; ids above
    /// every other water's): this rank keeps what it owns and, as ghosts, what lies in its
    /// halo. The pressure projection's warm start is forgotten, as one process's is when its
    /// water count changes.
    pub fn add_water(&mut self, new: &ParticleSet) {
        if new.is_empty() {
            return;
        }
        let me = self.collective.rank();
        let mut kept = Vec::new();
        for i in 0..new.len() {
            let x = &new.position[i];
            let owner = self.decomposition.owner(x);
            if owner == me {
                kept.push(i as u32);
            } else if self.is_ghost_on(x, me, owner) {
                ParticleRecord::of(Group::Water, new, i, 0.0).write(&mut self.ghosts);
            }
        }
        let own = &mut self.owned.water;
        let add = new.select(&kept);
        own.position.extend(add.position);
        own.velocity.extend(add.velocity);
        own.angular_velocity.extend(add.angular_velocity);
        own.mass.extend(add.mass);
        own.radius.extend(add.radius);
        own.id.extend(add.id);
        self.water_memory = WaterMemory::default();
    }

    /// What this rank needs to go on from here, as numbers ([`RankRun::restore`]): its own
    /// particles and ghosts (records), the springs, the wetness and warm-start memory, the
    /// last frame and the solver's step memory. A run over the same number of ranks, started
    /// from the same scene, continues from them as it would have, bit for bit.
    pub fn snapshot(&mut self) -> Vec<Real> {
        let mut own = Vec::new();
        let memory = self.memory.as_deref();
        for (group, set) in [(Group::Water, &self.owned.water), (Group::Soil, &self.owned.soil)] {
            for i in 0..set.len() {
                let m = if group == Group::Soil {
                    memory.and_then(|m| m.get(i)).copied().unwrap_or(0.0)
                } else {
                    0.0
                };
                ParticleRecord::of(group, set, i, m).write(&mut own);
            }
        }
        let mut water_memory = vec![self.water_memory.width as Real];
        for (id, &k) in &self.water_memory.at {
            water_memory.push(Real::from(*id));
            water_memory.extend_from_slice(&self.water_memory.numbers[k..k + self.water_memory.width]);
        }
        let header = vec![
            SNAPSHOT_TAG,
            self.collective.rank() as Real,
            self.collective.size() as Real,
            self.owned.time,
            self.owned.step as Real,
            Real::from(u8::from(self.memory.is_some())),
        ];
        let mut pieces = vec![
            header,
            own,
            self.ghosts.clone(),
            water_memory,
            self.frame.clone(),
            self.solver.step_memory(),
            self.decomposition.to_numbers(),
            vec![self.rebalances as Real, self.last_imbalance],
        ];
        pieces.extend(self.springs.iter().cloned());
        let mut out = vec![pieces.len() as Real];
        for p in pieces {
            out.push(p.len() as Real);
            out.extend(p);
        }
        out
    }

    /// Goes on from a [`RankRun::snapshot`] of this rank of a run of the same scene over as
    /// many ranks; an error, and nothing changed, for a snapshot of another rank, another
    /// number of ranks, or numbers that are not a snapshot.
    pub fn restore(&mut self, snapshot: &[Real]) -> Result<(), SolverError> {
        let bad = |why: &str| SolverError::Ranks(format!("the rank's checkpoint {why}"));
        let mut pieces = Vec::new();
        let (&count, mut rest) = snapshot.split_first().ok_or_else(|| bad("is empty"))?;
        for _ in 0..count as usize {
            let (&n, tail) = rest.split_first().ok_or_else(|| bad("is cut short"))?;
            let (piece, tail) = tail.split_at_checked(n as usize).ok_or_else(|| bad("is cut short"))?;
            pieces.push(piece);
            rest = tail;
        }
        let [
            header,
            own,
            ghosts,
            water_memory,
            frame,
            step_memory,
            cuts,
            balance,
            springs @ ..,
        ] = pieces.as_slice()
        else {
            return Err(bad("is not one"));
        };

        let &[tag, rank, size, time, step, has_memory] = *header else {
            return Err(bad("is not one"));
        };
        if tag != SNAPSHOT_TAG {
            return Err(bad("is not one"));
        }
        let (me, ranks) = (self.collective.rank(), self.collective.size());
        if size as usize != ranks || rank as usize != me {
            return Err(bad(&format!(
                "is rank {rank} of a run over {size} ranks, not rank {me} of {ranks}: resume with as many ranks as the run had"
            )));
        }
        let decomposition = Decomposition::from_numbers(cuts)
            .filter(|d| d.ranks() == ranks)
            .ok_or_else(|| bad("has a broken decomposition"))?;
        let &[rebalances, last_imbalance] = *balance else {
            return Err(bad("is not one"));
        };
        let mut memory = WaterMemory {
            width: water_memory.first().map_or(0, |w| *w as usize),
            ..WaterMemory::default()
        };
        for entry in water_memory.get(1..).unwrap_or(&[]).chunks(memory.width + 1) {
            if entry.len() != memory.width + 1 {
                return Err(bad("has a broken warm start"));
            }
            memory.at.insert(entry[0] as u32, memory.numbers.len());
            memory.numbers.extend_from_slice(&entry[1..]);
        }
        let part = Decomposition::part(&State::default(), &[], own, &[]).map_err(|e| bad(&e.to_string()))?;
        let soil_memory: Vec<Real> = {
            let by_id: HashMap<u32, Real> = own
                .chunks_exact(RECORD_NUMBERS)
                .filter(|r| r[0] == 1.0)
                .map(|r| (r[1] as u32, r[13]))
                .collect();
            part.state.soil.id.iter().map(|id| by_id[id]).collect()
        };
        self.solver.restore_step_memory(step_memory)?;
        let decomposition = Arc::new(decomposition);
        self.solver
            .join_ranks(self.collective.clone(), decomposition.clone(), self.ghost_range)?;
        self.decomposition = decomposition;
        (self.rebalances, self.last_imbalance) = (rebalances as u64, last_imbalance);
        let boundary = std::mem::take(&mut self.owned.boundary);
        self.owned = State {
            time,
            step: step as u64,
            water: part.state.water,
            soil: part.state.soil,
            boundary,
        };
        self.memory = (has_memory == 1.0).then_some(soil_memory);
        self.ghosts = ghosts.to_vec();
        self.water_memory = memory;
        self.frame = frame.to_vec();
        self.springs = springs.iter().map(|p| p.to_vec()).collect();
        Ok(())
    }

    /// This rank's own particles (each group in ascending id).
    pub fn owned(&self) -> &State {
        &self.owned
    }

    /// How many ghost particles the next step's part holds.
    pub fn ghost_count(&self) -> usize {
        self.ghosts.len() / RECORD_NUMBERS
    }

    /// What this rank's run has spent on communication so far.
    pub fn communication(&self) -> Communication {
        Communication {
            seconds: self.collective.nanoseconds.load(Ordering::Relaxed) as f64 * 1e-9,
            bytes_sent: self.collective.numbers_sent.load(Ordering::Relaxed) * 8,
        }
    }

    /// The decomposition.
    pub fn decomposition(&self) -> &Decomposition {
        &self.decomposition
    }

    /// One step of the run: this rank's part stepped, then its particles handed on. On an
    /// error the other ranks are told ([`Collective::abort`]).
    pub fn step(&mut self) -> Result<StepReport, SolverError> {
        self.step_or_abort(None)
    }

    /// Steps until the run reaches `t_end` (s), the last step shortened to land on it as
    /// [`Solver::advance_to`] does; the reports of the steps taken.
    pub fn advance_to(&mut self, t_end: Real) -> Result<Vec<StepReport>, SolverError> {
        let mut reports = Vec::new();
        while crate::solver::before(self.owned.time, t_end) {
            reports.push(self.step_or_abort(Some(t_end))?);
        }
        Ok(reports)
    }

    fn step_or_abort(&mut self, t_end: Option<Real>) -> Result<StepReport, SolverError> {
        let result = self.try_step(t_end);
        if let Err(e) = &result
            && !matches!(e, SolverError::Ranks(m) if m.starts_with("another rank stopped"))
        {
            self.collective.abort(&e.to_string());
        }
        result
    }

    fn try_step(&mut self, t_end: Option<Real>) -> Result<StepReport, SolverError> {
        let memory = self.memory.as_deref().unwrap_or(&[]);
        let boundary = std::mem::take(&mut self.owned.boundary);
        let part = Decomposition::part(&self.owned, memory, &self.ghosts, &self.config.soil_bodies)
            .map_err(|e| SolverError::Ranks(e.to_string()));
        self.owned.boundary = boundary;
        let part = part?;
        let pieces: Vec<&[Real]> = self.springs.iter().map(Vec::as_slice).collect();
        let history = join_term_histories(&pieces, self.terms)?;
        let mut state = part.state;
        state.boundary = std::mem::take(&mut self.owned.boundary);
        let memory = if self.memory.is_some() {
            part.soil_memory
        } else {
            Vec::new()
        };
        let stepped = self
            .solver
            .replace_particles(
                &state,
                &part.soil_bodies,
                &history,
                memory,
                &self.water_memory.of(&state.water),
            )
            .and_then(|()| match t_end {
                Some(t) => self.solver.step_toward(&mut state, t),
                None => self.solver.step(&mut state),
            });
        self.owned.boundary = std::mem::take(&mut state.boundary);
        let report = stepped?;
        self.particle_steps[0] += state.water.len() as Real;
        self.particle_steps[1] += state.soil.len() as Real;
        self.hand_on(&state)?;
        Ok(report)
    }

    /// After a step: each of this rank's particles (of `state`, the part after the step) to
    /// its owner, and as a ghost to each other rank within the halo, with the springs it heads
    /// and its memory; then what the others sent becomes this rank's particles, ghosts and
    /// springs for the next step.
    fn hand_on(&mut self, state: &State) -> Result<(), SolverError> {
        if let Some(r) = self.rebalance
            && r.every > 0
            && state.step.is_multiple_of(r.every)
        {
            self.rebalance_if_uneven(state, r)?;
        }
        let routes = self.route(state);
        let outgoing = self.messages(&routes)?;
        let received = self.collective.exchange(outgoing)?;
        self.frame = routes.frame;
        self.take_handoff(&received, state.time, state.step)
    }

    /// Where each particle this rank owned in the step (of `state`, after it) goes: to its
    /// owner now and, as a ghost, to each other rank whose halo holds it, with its grain's
    /// wetness memory and its warm start; and this rank's piece of the frame.
    fn route(&mut self, state: &State) -> Routes {
        let (width, water_memory) = self.solver.water_memory();
        let water_memory_of = |i: usize| water_memory.get(i * width..(i + 1) * width).unwrap_or(&[]);
        let solver = &self.solver;
        let size = self.collective.size();
        let memory = solver.saturation_memory();
        let mine = |set: &ParticleSet, owned: &ParticleSet| -> Vec<usize> {
            (0..set.len())
                .filter(|&i| owned.id.binary_search(&set.id[i]).is_ok())
                .collect()
        };
        let own_water = mine(&state.water, &self.owned.water);
        let own_soil = mine(&state.soil, &self.owned.soil);
        let d = &self.decomposition;
        let mut r = Routes {
            has_memory: !memory.is_empty(),
            width,
            own_records: vec![Vec::new(); size],
            ghost_records: vec![Vec::new(); size],
            own_water_memory: vec![Vec::new(); size],
            ghost_water_memory: vec![Vec::new(); size],
            grains: HashMap::new(),
            frame: Vec::with_capacity((own_water.len() + own_soil.len()) * FRAME_NUMBERS),
        };
        for (group, set, indices) in [
            (Group::Water, &state.water, &own_water),
            (Group::Soil, &state.soil, &own_soil),
        ] {
            for &i in indices {
                let x = &set.position[i];
                let owner = d.owner(x);
                let m = if group == Group::Soil {
                    r.grains.insert(set.id[i], (owner, *x));
                    memory.get(i).copied().unwrap_or(0.0)
                } else {
                    0.0
                };
                let record = ParticleRecord::of(group, set, i, m);
                let water_memory = if group == Group::Water { water_memory_of(i) } else { &[] };
                record.write(&mut r.own_records[owner]);
                r.own_water_memory[owner].extend_from_slice(water_memory);
                record.write(&mut r.frame);
                r.frame.extend(frame_fields(solver, group, i));
                for q in (0..size).filter(|&q| self.is_ghost_on(x, q, owner)) {
                    record.write(&mut r.ghost_records[q]);
                    r.ghost_water_memory[q].extend_from_slice(water_memory);
                }
            }
        }
        r
    }

    /// Whether a particle at `x` that `owner` owns is a ghost of rank `q`.
    fn is_ghost_on(&self, x: &Vec3, q: usize, owner: usize) -> bool {
        is_ghost_on(&self.decomposition, self.ghost_range, x, q, owner)
    }

    /// The handoff message to each rank: [`HANDOFF_HEADER`], then the [`HANDOFF_PARTS`] of
    /// `routes` for it, with the contact springs the grains it gets head.
    fn messages(&self, routes: &Routes) -> Result<Vec<Vec<Real>>, SolverError> {
        let size = self.collective.size();
        let mut outgoing = Vec::with_capacity(size);
        for q in 0..size {
            let owned_by_q = |id: u32| routes.grains.get(&id).is_some_and(|g| g.0 == q);
            let ghost_of_q = |id: u32| routes.grains.get(&id).is_some_and(|g| self.is_ghost_on(&g.1, q, g.0));
            let own_springs = self.solver.term_history_of(&owned_by_q)?;
            let ghost_springs = self.solver.term_history_of(&ghost_of_q)?;
            let mut message = vec![Real::from(u8::from(routes.has_memory)), routes.width as Real];
            let pieces = [
                &routes.own_records[q],
                &routes.ghost_records[q],
                &own_springs,
                &ghost_springs,
                &routes.own_water_memory[q],
                &routes.ghost_water_memory[q],
            ];
            for piece in pieces {
                message.push(piece.len() as Real);
                message.extend_from_slice(piece);
            }
            outgoing.push(message);
        }
        Ok(outgoing)
    }

    /// With the particles of `state` this rank owned in the step just taken: the imbalance of
    /// the ranks' costs and, past the threshold, a new bisection of every rank's particles
    /// (gathered on every rank, in rank order, so that every rank cuts the same). The handoff
    /// that follows sends each particle to its new owner.
    fn rebalance_if_uneven(&mut self, state: &State, r: Rebalance) -> Result<(), SolverError> {
        let size = self.collective.size();
        let own = |set: &ParticleSet, owned: &ParticleSet| -> Vec<Vec3> {
            (0..set.len())
                .filter(|&i| owned.id.binary_search(&set.id[i]).is_ok())
                .map(|i| set.position[i])
                .collect()
        };
        let (water, soil) = (own(&state.water, &self.owned.water), own(&state.soil, &self.owned.soil));
        let weights = match r.weights {
            Some(w) => w,
            None => self.measured_weights()?,
        };
        let load = water.len() as Real * weights.water + soil.len() as Real * weights.soil;
        let loads: Vec<Real> = self.collective.exchange(vec![vec![load]; size])?.concat();
        self.last_imbalance = crate::decomposition::imbalance(&loads);
        if self.last_imbalance <= r.threshold {
            return Ok(());
        }
        let mut mine = Vec::with_capacity(4 * (water.len() + soil.len()));
        for (set, w) in [(&water, weights.water), (&soil, weights.soil)] {
            for x in set {
                mine.extend([x.x, x.y, x.z, w]);
            }
        }
        let all = self.collective.exchange(vec![mine; size])?.concat();
        let points: Vec<Vec3> = all.chunks_exact(4).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
        let weights: Vec<Real> = all.chunks_exact(4).map(|c| c[3]).collect();
        let decomposition =
            Arc::new(Decomposition::bisect(&points, &weights, size).map_err(|e| SolverError::Ranks(e.to_string()))?);
        self.solver
            .join_ranks(self.collective.clone(), decomposition.clone(), self.ghost_range)?;
        self.decomposition = decomposition;
        self.rebalances += 1;
        Ok(())
    }

    /// The cost of a water particle and of a grain per step, measured over every rank's steps
    /// so far (the terms' seconds over the particle-steps of the parts; the same on every rank).
    fn measured_weights(&self) -> Result<crate::decomposition::CostWeights, SolverError> {
        let (water_seconds, soil_seconds) = self.solver.term_seconds_by_group();
        let mine = vec![
            water_seconds,
            self.particle_steps[0],
            soil_seconds,
            self.particle_steps[1],
        ];
        let all = self.collective.exchange(vec![mine; self.collective.size()])?;
        let sum = |k: usize| all.iter().map(|m| m.get(k).copied().unwrap_or(0.0)).sum::<Real>();
        Ok(crate::decomposition::CostWeights::measured(
            sum(0),
            sum(1),
            sum(2),
            sum(3),
        ))
    }

    /// Rebalances every `rebalance.every` steps when the ranks' costs are more uneven than its
    /// threshold (`None`: never; the default).
    pub fn set_rebalance(&mut self, rebalance: Option<Rebalance>) {
        self.rebalance = rebalance;
    }

    /// How often the run was rebalanced, and the imbalance (largest cost over the mean) when
    /// it last looked.
    pub fn rebalances(&self) -> (u64, Real) {
        (self.rebalances, self.last_imbalance)
    }

    /// This rank's particles, ghosts and springs from the messages of [`RankRun::hand_on`].
    fn take_handoff(&mut self, received: &[Vec<Real>], time: Real, step: u64) -> Result<(), SolverError> {
        let corrupt = || SolverError::Ranks("a handoff message is not what a rank sends".into());
        let mut own = Vec::new();
        let (mut ghosts, mut own_springs, mut ghost_springs) = (Vec::new(), Vec::new(), Vec::new());
        let mut has_memory = false;
        let mut water_memory = WaterMemory::default();
        for message in received {
            let (header, mut rest) = message.split_at_checked(HANDOFF_HEADER).ok_or_else(corrupt)?;
            has_memory |= header[0] == 1.0;
            water_memory.width = header[1] as usize;
            let mut parts = Vec::with_capacity(HANDOFF_PARTS);
            for _ in 0..HANDOFF_PARTS {
                let (&n, tail) = rest.split_first().ok_or_else(corrupt)?;
                let n = n as usize;
                let (piece, tail) = tail.split_at_checked(n).ok_or_else(corrupt)?;
                parts.push(piece);
                rest = tail;
            }
            water_memory.add(parts[0], parts[4]).ok_or_else(corrupt)?;
            water_memory.add(parts[1], parts[5]).ok_or_else(corrupt)?;
            own.extend_from_slice(parts[0]);
            ghosts.extend_from_slice(parts[1]);
            if !parts[2].is_empty() {
                own_springs.push(parts[2].to_vec());
            }
            if !parts[3].is_empty() {
                ghost_springs.push(parts[3].to_vec());
            }
        }
        let part =
            Decomposition::part(&State::default(), &[], &own, &[]).map_err(|e| SolverError::Ranks(e.to_string()))?;
        let remembered: HashMap<u32, Real> = own
            .chunks_exact(RECORD_NUMBERS)
            .filter_map(|r| ParticleRecord::read(r).ok())
            .filter(|r| r.group == Group::Soil)
            .map(|r| (r.id, r.memory))
            .collect();
        let memory: Vec<Real> = part.state.soil.id.iter().map(|id| remembered[id]).collect();
        let boundary = std::mem::take(&mut self.owned.boundary);
        self.owned = State {
            time,
            step,
            water: part.state.water,
            soil: part.state.soil,
            boundary,
        };
        self.memory = has_memory.then_some(memory);
        self.water_memory = water_memory;
        self.ghosts = ghosts;
        self.springs = own_springs.into_iter().chain(ghost_springs).collect();
        Ok(())
    }

    /// Every rank's own particles on rank 0, each group in ascending id, with the fields of
    /// the last step and this rank's boundary (`None` on the other ranks): what rank 0 writes
    /// as the run's frame. Before the first step the fields are empty.
    pub fn gather(&self) -> Result<Option<Gathered>, SolverError> {
        let size = self.collective.size();
        let mut outgoing = vec![Vec::new(); size];
        outgoing[0] = self.frame_numbers();
        let received = self.collective.exchange(outgoing)?.concat();
        if self.collective.rank() != 0 {
            return Ok(None);
        }
        self.decode(&received).map(Some)
    }

    /// This rank's own particles after the last step, with their fields (this rank's piece of a
    /// frame), as [`RankRun::gather`] gives all of them.
    pub fn local_frame(&self) -> Result<Gathered, SolverError> {
        self.decode(&self.frame_numbers())
    }

    /// This rank's particles as [`FRAME_NUMBERS`] numbers each (NaN fields before a step).
    fn frame_numbers(&self) -> Vec<Real> {
        let mut mine = self.frame.clone();
        if mine.is_empty() {
            for (group, set) in [(Group::Water, &self.owned.water), (Group::Soil, &self.owned.soil)] {
                for i in 0..set.len() {
                    ParticleRecord::of(group, set, i, 0.0).write(&mut mine);
                    mine.extend([Real::NAN; 3]);
                }
            }
        }
        mine
    }

    /// A frame from [`FRAME_NUMBERS`] numbers a particle, each group in ascending id.
    fn decode(&self, received: &[Real]) -> Result<Gathered, SolverError> {
        if !received.len().is_multiple_of(FRAME_NUMBERS) {
            return Err(SolverError::Ranks("a gathered frame is not whole particles".into()));
        }
        let records: Vec<Real> = received
            .chunks_exact(FRAME_NUMBERS)
            .flat_map(|c| c[..RECORD_NUMBERS].iter().copied())
            .collect();
        let part = Decomposition::part(&State::default(), &[], &records, &[])
            .map_err(|e| SolverError::Ranks(e.to_string()))?;
        let fields: HashMap<(bool, u32), &[Real]> = received
            .chunks_exact(FRAME_NUMBERS)
            .map(|c| ((c[0] == 0.0, c[1] as u32), &c[RECORD_NUMBERS..]))
            .collect();
        let state = State {
            time: self.owned.time,
            step: self.owned.step,
            water: part.state.water,
            soil: part.state.soil,
            boundary: self.owned.boundary.clone(),
        };
        let water: Vec<&[Real]> = state.water.id.iter().map(|id| fields[&(true, *id)]).collect();
        let soil: Vec<&[Real]> = state.soil.id.iter().map(|id| fields[&(false, *id)]).collect();
        let known = |column: Vec<Real>| {
            if column.iter().all(|v| v.is_nan()) {
                Vec::new()
            } else {
                column
            }
        };
        let fluid = FluidFields {
            density: known(water.iter().map(|f| f[0]).collect()),
            pressure: known(water.iter().map(|f| f[1]).collect()),
        };
        let coupling = CouplingFields {
            water_porosity: known(water.iter().map(|f| f[2]).collect()),
            soil_saturation: known(soil.iter().map(|f| f[0]).collect()),
            soil_porosity: known(soil.iter().map(|f| f[1]).collect()),
            ..CouplingFields::default()
        };
        Ok(Gathered { state, fluid, coupling })
    }
}

/// The fields a frame shows of particle `i` of `group` after a step of `solver` (NaN where the
/// scene has none; see [`FRAME_NUMBERS`]).
fn frame_fields(solver: &Solver, group: Group, i: usize) -> [Real; 3] {
    let at = |v: &[Real]| v.get(i).copied().unwrap_or(Real::NAN);
    let (fluid, coupling) = (solver.fluid_fields(), solver.coupling_fields());
    if group == Group::Water {
        [at(&fluid.density), at(&fluid.pressure), at(&coupling.water_porosity)]
    } else {
        [at(&coupling.soil_saturation), at(&coupling.soil_porosity), 0.0]
    }
}
