//! The contact term `"dem.contact"`: normal force (linear or Hertz) with restitution damping,
//! and a tangential spring with history capped by Coulomb friction ([Cundall 1979]),
//! between grains and between grains and boundary particles (which act as grains of the same
//! radius and infinite mass, paper §4.4).
//!
//! For a pair with `n̂ = x̂_ij`, overlap `δ = r_i + r_j − |x_ij|`, `v = v_i − v_j`:
//! * `F_n = max(0, F_elastic(δ) − c_n (v·n̂))` along `n̂`: the dashpot never pulls. A pulling
//!   dashpot is artificial cohesion: with the paper's soft grains (E = 1e5 Pa, r = 1 mm) its
//!   pull at the end of a contact exceeds a grain's weight, and dry sand jams in a funnel.
//!   Cutting the pull changes the restitution (e = 0.2 would come out 0.32), so `c_n` uses the
//!   damping ratio calibrated for the no-tension contact
//!   ([`contact::damping_ratio_without_tension`]) and the measured `e` equals the set one;
//! * `v_t = v − (v·n̂) n̂` (ERRATA 9); the spring `ξ` (m) is kept per contact, projected on the
//!   current tangent plane, advanced by `v_t Δt` once the step is chosen, and shortened so that
//!   `k_t |ξ| ≤ |F_n| tan φ`; `F_t = cap(−k_t ξ − c_t v_t)` with `k_t = 2(1−ν)/(2−ν) k_n` and
//!   `c_t = c_n √(k_t/k_n)` (the same damping ratio as the normal direction, so a stuck grain's
//!   tangential vibration dies out instead of ringing forever).
//!
//! With `rotation` the relative velocity is taken at the contact point,
//! `v = v_i − v_j − (r_i ω_i + r_j ω_j) × n̂`, and the tangential force `F_t` on `i` exerts the
//! torque `τ_i = −r_i n̂ × F_t` (solid spheres; the solver integrates `ω`). With
//! `rolling_friction` μ_r > 0 a rolling spring ([Ai 2011], type C without dashpot) adds
//! `M_r = −k_r θ_r`, `k_r = 2.25 k_n μ_r² R*²`, `|M_r| ≤ μ_r R* F_n`, `θ_r` accumulated from
//! `ω_i − ω_j` in the tangent plane; the pair's rolling torques are equal and opposite.
//!
//! Each grain sums its own contacts (gather form); a pair's two forces are equal and opposite
//! to the bit, since every quantity flips sign exactly with `i ↔ j`.

use crate::contact;
use crate::params::ContactLaw;
use crate::params::{ContactParams, Soil};
use crate::time_step::rayleigh_time_step;
use loam_base::{
    Forces, NeighborGrid, ParamError, ParticleSet, Real, State, StepContext, Term, TermError, TermId, TimeStepBound,
    Vec3, term::Needs,
};
use rayon::prelude::*;

/// Marks a boundary particle in a contact key.
const WALL: u32 = 1 << 31;

/// The contact term.
#[derive(Debug, Clone)]
pub struct DemContact {
    soil: Soil,
    rayleigh_fraction: Real,
    /// Contact history keyed `(lower id, other id)` (grain pairs) or `(grain id, WALL | b)`,
    /// oriented as seen from the first key entry, in rows by grain.
    springs: Springs,
    /// The rows of the next history while the current one is read (kept between steps).
    spare_rows: Vec<SpringRows>,
    /// The contacts of the last force pass, for the history update of the same state.
    pending: Pending,
}

/// What the spring update ([`DemContact::advance_spring`]) needs of one contact: the contact's
/// normal, rates, stiffnesses and limits, and the history it was evaluated with.
#[derive(Debug, Clone, Copy)]
struct SpringInput {
    normal: Vec3,
    tangential_velocity: Vec3,
    rolling_velocity: Vec3,
    tangential_stiffness: Real,
    normal_force: Real,
    rolling_stiffness: Real,
    rolling_limit: Real,
    history: History,
}

impl SpringInput {
    fn of(c: &Contact, history: Option<History>) -> Self {
        SpringInput {
            normal: c.normal,
            tangential_velocity: c.tangential_velocity,
            rolling_velocity: c.rolling_velocity,
            tangential_stiffness: c.tangential_stiffness,
            normal_force: c.normal_force,
            rolling_stiffness: c.rolling_stiffness,
            rolling_limit: c.rolling_limit,
            history: history.unwrap_or_default(),
        }
    }
}

/// The force pass's contacts headed by each grain (the rows of [`Springs`], before the step
/// `Δt` is known), with the soil state they were evaluated on: the history update uses them
/// when it is given the same state (compared value for value), so that the contacts are
/// evaluated once a step, and evaluates them itself otherwise.
#[derive(Debug, Default)]
struct PendingSprings {
    position: Vec<Vec3>,
    velocity: Vec<Vec3>,
    angular_velocity: Vec<Vec3>,
    id: Vec<u32>,
    rows: Vec<PendingRows>,
}

impl PendingSprings {
    /// Whether these contacts were evaluated on `soil`.
    fn were_evaluated_on(&self, soil: &ParticleSet) -> bool {
        self.rows.len() == soil.len().div_ceil(CHUNK)
            && self.id == soil.id
            && self.position == soil.position
            && self.velocity == soil.velocity
            && self.angular_velocity == soil.angular_velocity
    }
}

/// The pending contacts of [`CHUNK`] consecutive grains, compressed.
#[derive(Debug, Default)]
struct PendingRows {
    start: Vec<u32>,
    entries: Vec<(u32, SpringInput)>,
}

/// [`PendingSprings`] behind a lock, written by the force pass (`&self`); a clone starts
/// without any.
#[derive(Debug, Default)]
struct Pending(std::sync::Mutex<PendingSprings>);

impl Clone for Pending {
    fn clone(&self) -> Self {
        Pending::default()
    }
}

impl Pending {
    /// The pending contacts, leaving none (their buffers come back with [`Pending::put`]).
    fn take(&self) -> PendingSprings {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(|e| e.into_inner()))
    }

    fn put(&self, pending: PendingSprings) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = pending;
    }
}

/// Grains per chunk of [`Springs`] rows: each chunk is filled by one task.
const CHUNK: usize = 256;

/// The contact history in rows, one per grain (by index at the last update): a grain's row
/// holds the springs whose key it heads (`(its id, partner)`), each with the partner's key
/// entry, in the order the contacts were visited. A grain has a handful of contacts, so a row
/// is searched linearly; rows are written in parallel, a chunk of grains per task, with no
/// hash map and no serial merge.
#[derive(Debug, Clone, Default)]
struct Springs {
    /// The grain id of each row.
    owner: Vec<u32>,
    /// Whether `owner` ascends (grains appended with growing ids, never reordered), so that a
    /// grain whose index has moved is found by bisection.
    owner_ascends: bool,
    chunks: Vec<SpringRows>,
    /// Springs in all rows.
    len: usize,
}

/// The rows of [`CHUNK`] consecutive grains, compressed.
#[derive(Debug, Clone, Default)]
struct SpringRows {
    start: Vec<u32>,
    entries: Vec<(u32, History)>,
}

impl Springs {
    /// The row of the grain with id `id`, at index `index` unless the grains have moved since
    /// the rows were written; empty for a grain without one.
    fn row(&self, index: usize, id: u32) -> &[(u32, History)] {
        let row = if self.owner.get(index) == Some(&id) {
            index
        } else if self.owner_ascends {
            match self.owner.binary_search(&id) {
                Ok(k) => k,
                Err(_) => return &[],
            }
        } else {
            match self.owner.iter().position(|&o| o == id) {
                Some(k) => k,
                None => return &[],
            }
        };
        let (c, k) = (&self.chunks[row / CHUNK], row % CHUNK);
        &c.entries[c.start[k] as usize..c.start[k + 1] as usize]
    }

    /// The rows as numbers (for a checkpoint): per row, by grain index, its owner id, its
    /// count of springs and for each the partner key entry, `ξ` (m) and `θ_r` (rad); the ids
    /// are integers below 2³², exact in f64.
    fn to_numbers(&self) -> Vec<Real> {
        self.to_numbers_of(&|_| true)
    }

    /// [`Springs::to_numbers`] of the rows whose owner id `keep` accepts.
    fn to_numbers_of(&self, keep: &dyn Fn(u32) -> bool) -> Vec<Real> {
        let mut out = Vec::with_capacity(2 * self.owner.len() + 7 * self.len);
        for row in (0..self.owner.len()).filter(|&row| keep(self.owner[row])) {
            self.write_row(row, &mut out);
        }
        out
    }

    /// Appends row `row` as [`Springs::to_numbers`] writes it.
    fn write_row(&self, row: usize, out: &mut Vec<Real>) {
        let (c, k) = (&self.chunks[row / CHUNK], row % CHUNK);
        let entries = &c.entries[c.start[k] as usize..c.start[k + 1] as usize];
        out.extend([Real::from(self.owner[row]), entries.len() as Real]);
        for (partner, h) in entries {
            out.push(Real::from(*partner));
            out.extend(h.slide.iter().chain(h.roll.iter()));
        }
    }

    /// The rows of [`Springs::to_numbers`]; `None` when the numbers are not such rows.
    fn from_numbers(numbers: &[Real]) -> Option<Springs> {
        let id = |x: Real| (x.fract() == 0.0 && (0.0..=Real::from(u32::MAX)).contains(&x)).then_some(x as u32);
        let mut springs = Springs::default();
        let mut at = 0;
        while at < numbers.len() {
            let (owner, count) = (id(*numbers.get(at)?)?, id(*numbers.get(at + 1)?)? as usize);
            at += 2;
            let row = springs.owner.len();
            if row % CHUNK == 0 {
                springs.chunks.push(SpringRows {
                    start: vec![0],
                    entries: Vec::new(),
                });
            }
            let rows = springs.chunks.last_mut()?;
            for entry in numbers.get(at..at + 7 * count)?.chunks_exact(7) {
                let history = History {
                    slide: Vec3::new(entry[1], entry[2], entry[3]),
                    roll: Vec3::new(entry[4], entry[5], entry[6]),
                };
                rows.entries.push((id(entry[0])?, history));
            }
            at += 7 * count;
            rows.start.push(rows.entries.len() as u32);
            springs.owner.push(owner);
            springs.len += count;
        }
        springs.owner_ascends = springs.owner.windows(2).all(|w| w[0] < w[1]);
        Some(springs)
    }

    /// The rows of [`Springs::to_numbers`] put one after another from several sets of grains
    /// ([`Term::history_of`]), in ascending owner id (so that a grain's row is found by
    /// bisection); `None` when the numbers are not such rows or a grain has two rows.
    fn from_parts(numbers: &[Real]) -> Option<Springs> {
        let springs = Springs::from_numbers(numbers)?;
        if springs.owner_ascends {
            return Some(springs);
        }
        let mut order: Vec<usize> = (0..springs.owner.len()).collect();
        order.sort_by_key(|&row| springs.owner[row]);
        if order.windows(2).any(|w| springs.owner[w[0]] == springs.owner[w[1]]) {
            return None;
        }
        let mut sorted = Vec::with_capacity(numbers.len());
        for row in order {
            springs.write_row(row, &mut sorted);
        }
        Springs::from_numbers(&sorted)
    }

    /// The history of the key `(id, partner)`, the grain with `id` at index `index`.
    fn get(&self, index: usize, id: u32, partner: u32) -> Option<History> {
        self.row(index, id).iter().find(|e| e.0 == partner).map(|e| e.1)
    }
}

/// What a contact remembers between steps, as seen from the first grain of its key.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct History {
    /// Tangential spring `ξ`, m.
    slide: Vec3,
    /// Rolling spring `θ_r`, rad (rolling resistance).
    roll: Vec3,
}

impl std::ops::Mul<Real> for History {
    type Output = History;
    fn mul(self, k: Real) -> History {
        History {
            slide: self.slide * k,
            roll: self.roll * k,
        }
    }
}

/// One evaluated contact.
struct Contact {
    force: Vec3,
    tangential_force: Vec3,
    normal_force: Real,
    normal: Vec3,
    tangential_velocity: Vec3,
    tangential_stiffness: Real,
    /// Rolling resistance torque on the first grain, N m.
    rolling_torque: Vec3,
    /// Relative rolling velocity `ω_i − ω_j` in the tangent plane, rad/s.
    rolling_velocity: Vec3,
    /// `k_r = 2.25 k_n μ_r² R*²`, N m/rad.
    rolling_stiffness: Real,
    /// Largest rolling torque `μ_r R* F_n`, N m.
    rolling_limit: Real,
}

impl ContactParams {
    /// Checks the parameters and binds them to the soil material.
    pub fn validate(&self, soil: &Soil) -> Result<DemContact, ParamError> {
        Ok(DemContact {
            soil: *soil,
            rayleigh_fraction: ParamError::in_range(
                "rayleigh_fraction",
                self.rayleigh_fraction,
                1e-4,
                1.0,
                "in (0, 1]",
            )?,
            springs: Springs::default(),
            spare_rows: Vec::new(),
            pending: Pending::default(),
        })
    }
}

impl DemContact {
    /// Stable id in scene files.
    pub const ID: TermId = "dem.contact";

    /// The soil material the term was validated with (the GPU twin reads its constants).
    pub fn soil(&self) -> &Soil {
        &self.soil
    }

    /// Number of contacts with a tangential spring.
    pub fn springs(&self) -> usize {
        self.springs.len
    }

    /// The contact between grain `i` and a partner (`mass_j = ∞` for a wall), with the history
    /// `hist` as seen from `i`; `w_rel = ω_i − ω_j`. `None` without overlap or for coincident
    /// centres.
    #[allow(clippy::too_many_arguments)]
    fn contact(
        &self,
        d: &Vec3,
        r2: Real,
        v_rel: &Vec3,
        w_rel: &Vec3,
        ri: Real,
        rj: Real,
        mi: Real,
        mj: Real,
        hist: Option<&History>,
    ) -> Option<Contact> {
        let dist = r2.sqrt();
        let overlap = ri + rj - dist;
        if overlap <= 0.0 || dist <= 0.0 {
            return None;
        }
        let n = d / dist;
        let r_eff = contact::effective_radius(ri, rj);
        let m_eff = contact::effective_mass(mi, mj);
        let s = &self.soil;
        let (elastic, k_n, c_n) = match s.contact_law {
            ContactLaw::Linear => {
                let k = contact::linear_stiffness(s.youngs_modulus, ri, rj);
                (
                    contact::linear_normal_force(overlap, k),
                    k,
                    contact::linear_damping(s.damping_ratio, m_eff, k),
                )
            }
            ContactLaw::Hertz => {
                let k = contact::hertz_stiffness(overlap, r_eff, s.pair_modulus);
                (
                    contact::hertz_normal_force(overlap, r_eff, s.pair_modulus),
                    k,
                    contact::hertz_damping(s.damping_ratio, m_eff, k),
                )
            }
        };
        let v_n = v_rel.dot(&n);
        let normal_force = (elastic - c_n * v_n).max(0.0);
        let v_t = contact::tangential_velocity(v_rel, &n);
        let k_t = s.tangential_ratio * k_n;
        let c_t = c_n * s.tangential_ratio.sqrt();
        let history = hist.copied().unwrap_or_default();
        let spring = history.slide - n * history.slide.dot(&n);
        let tangential = contact::coulomb_cap(&(-spring * k_t - v_t * c_t), normal_force, s.tan_friction);
        // Rolling resistance ([Ai 2011], elastic–plastic spring): M_r = −k_r θ_r, capped at
        // μ_r R* F_n, with θ_r the accumulated relative rolling in the tangent plane.
        let (rolling_torque, rolling_velocity, k_r, limit) = if s.rolling_friction > 0.0 && s.rotation {
            let k_r = contact::rolling_stiffness(k_n, s.rolling_friction, r_eff);
            let limit = contact::rolling_torque_limit(s.rolling_friction, r_eff, normal_force);
            let roll = history.roll - n * history.roll.dot(&n);
            (
                contact::coulomb_cap(&(-roll * k_r), limit, 1.0),
                w_rel - n * w_rel.dot(&n),
                k_r,
                limit,
            )
        } else {
            (Vec3::zeros(), Vec3::zeros(), 0.0, 0.0)
        };
        Some(Contact {
            force: n * normal_force + tangential,
            tangential_force: tangential,
            normal_force,
            normal: n,
            tangential_velocity: v_t,
            tangential_stiffness: k_t,
            rolling_torque,
            rolling_velocity,
            rolling_stiffness: k_r,
            rolling_limit: limit,
        })
    }

    /// The history after a step `dt`: each spring projected on the tangent plane, advanced by
    /// its relative velocity × dt and shortened to its slip limit.
    fn advance_spring(&self, c: &SpringInput, dt: Real) -> History {
        let history = c.history;
        let advance = |x: Vec3, rate: Vec3, k: Real, limit: Real| {
            let next = x - c.normal * x.dot(&c.normal) + rate * dt;
            let f = k * next.norm();
            if f > limit && f > 0.0 { next * (limit / f) } else { next }
        };
        History {
            slide: advance(
                history.slide,
                c.tangential_velocity,
                c.tangential_stiffness,
                c.normal_force * self.soil.tan_friction,
            ),
            roll: if c.rolling_stiffness > 0.0 {
                advance(history.roll, c.rolling_velocity, c.rolling_stiffness, c.rolling_limit)
            } else {
                Vec3::zeros()
            },
        }
    }

    /// Visits every contact of grain `i` — with other grains, then with boundary particles —
    /// as `(history key, history as seen from i, contact)`. With `each_pair_once`, a grain pair
    /// is visited only from its lower id (whose orientation the stored history has).
    #[allow(clippy::too_many_arguments)]
    fn for_each_contact(
        &self,
        soil: &ParticleSet,
        grid: &NeighborGrid,
        walls: Option<&NeighborGrid>,
        r_max: Real,
        i: usize,
        each_pair_once: bool,
        mut visit: impl FnMut((u32, u32), Option<History>, &Contact),
    ) {
        let rot = self.soil.rotation;
        let (xi, vi, ri, mi, id) = (
            soil.position[i],
            soil.velocity[i],
            soil.radius[i],
            soil.mass[i],
            soil.id[i],
        );
        let omega_i = soil.angular_velocity[i];
        grid.for_each_neighbor(&xi, ri + r_max, |j, d, r2| {
            let j = j as usize;
            if j == i || (each_pair_once && soil.id[j] < id) {
                return;
            }
            let (key, sign) = pair_key(id, soil.id[j]);
            // The key's head is this grain or the other.
            let head = if sign > 0.0 { i } else { j };
            let hist = self.springs.get(head, key.0, key.1).map(|x| x * sign);
            let rj = soil.radius[j];
            let v = contact_velocity(
                rot,
                vi - soil.velocity[j],
                &d,
                r2,
                omega_i * ri + soil.angular_velocity[j] * rj,
            );
            let w_rel = omega_i - soil.angular_velocity[j];
            if let Some(c) = self.contact(&d, r2, &v, &w_rel, ri, rj, mi, soil.mass[j], hist.as_ref()) {
                visit(key, hist, &c);
            }
        });
        if let Some(walls) = walls {
            walls.for_each_neighbor(&xi, 2.0 * ri, |b, d, r2| {
                let key = (id, WALL | b);
                let hist = self.springs.get(i, id, key.1);
                let v = contact_velocity(rot, vi, &d, r2, omega_i * ri);
                if let Some(c) = self.contact(&d, r2, &v, &omega_i, ri, ri, mi, Real::INFINITY, hist.as_ref()) {
                    visit(key, hist, &c);
                }
            });
        }
    }
}

/// Relative velocity at the contact point, `v_i − v_j − (r_i ω_i + r_j ω_j) × n̂` with
/// `n̂ = d/|d|` (without rotation: `v_i − v_j`). `spin` is `r_i ω_i + r_j ω_j` (m/s).
#[inline]
fn contact_velocity(rotation: bool, dv: Vec3, d: &Vec3, r2: Real, spin: Vec3) -> Vec3 {
    if rotation && r2 > 0.0 {
        contact::contact_point_velocity(&dv, &spin, &(d / r2.sqrt()))
    } else {
        dv
    }
}

fn pair_key(a: u32, b: u32) -> ((u32, u32), Real) {
    if a < b { ((a, b), 1.0) } else { ((b, a), -1.0) }
}

impl Term for DemContact {
    fn id(&self) -> TermId {
        Self::ID
    }

    fn needs(&self) -> Needs {
        Needs {
            soil_neighbors: true,
            boundary_neighbors: true,
            ..Needs::NONE
        }
    }

    fn soil_range(&self, state: &State) -> Real {
        2.0 * state.soil.radius.iter().copied().fold(0.0, Real::max)
    }

    fn accumulate(&self, ctx: &StepContext<'_>, forces: &mut Forces) -> Result<(), TermError> {
        let soil = &ctx.state.soil;
        if soil.is_empty() {
            return Ok(());
        }
        let grid = ctx.soil_grid()?;
        let walls = if ctx.state.boundary.is_empty() {
            None
        } else {
            Some(ctx.boundary_grid()?)
        };
        let r_max = soil.radius.iter().copied().fold(0.0, Real::max);
        // The forces, a chunk of grains per task; each chunk also keeps the contacts its
        // grains head, for the history update (the spring rows of the same state).
        // The buffers of the last pass are refilled (a step's contacts are megabytes).
        let mut pending = self.pending.take();
        pending
            .rows
            .resize_with(soil.len().div_ceil(CHUNK), PendingRows::default);
        pending.rows.truncate(soil.len().div_ceil(CHUNK));
        forces
            .soil
            .par_chunks_mut(CHUNK)
            .zip(forces.soil_torque.par_chunks_mut(CHUNK))
            .zip(pending.rows.par_iter_mut())
            .enumerate()
            .for_each(|(c, ((fs, taus), rows))| {
                rows.start.clear();
                rows.entries.clear();
                rows.start.push(0);
                for (k, (f, tau)) in fs.iter_mut().zip(taus.iter_mut()).enumerate() {
                    let i = c * CHUNK + k;
                    let (ri, id) = (soil.radius[i], soil.id[i]);
                    let (mut acc, mut torque) = (Vec3::zeros(), Vec3::zeros());
                    self.for_each_contact(soil, grid, walls, r_max, i, false, |key, hist, contact| {
                        acc += contact.force;
                        torque += contact.rolling_torque - contact.normal.cross(&contact.tangential_force) * ri;
                        if key.0 == id {
                            rows.entries.push((key.1, SpringInput::of(contact, hist)));
                        }
                    });
                    rows.start.push(rows.entries.len() as u32);
                    *f += acc;
                    if self.soil.rotation {
                        *tau += torque;
                    }
                }
            });
        pending.position.clone_from(&soil.position);
        pending.velocity.clone_from(&soil.velocity);
        pending.angular_velocity.clone_from(&soil.angular_velocity);
        pending.id.clone_from(&soil.id);
        self.pending.put(pending);
        Ok(())
    }

    fn advance_history(&mut self, ctx: &StepContext<'_>, dt: Real) {
        let soil = &ctx.state.soil;
        let (Ok(grid), true) = (ctx.soil_grid(), !soil.is_empty()) else {
            self.springs = Springs::default();
            return;
        };
        let walls = ctx.boundary_grid().ok().filter(|_| !ctx.state.boundary.is_empty());
        let r_max = soil.radius.iter().copied().fold(0.0, Real::max);
        let n = soil.len();
        // The next rows are written beside the current ones, which the contacts still read.
        let mut next = std::mem::take(&mut self.spare_rows);
        next.resize_with(n.div_ceil(CHUNK), SpringRows::default);
        next.truncate(n.div_ceil(CHUNK));
        let mut pending = self.pending.take();
        let this = &*self;
        if pending.were_evaluated_on(soil) {
            // The force pass's contacts of this state: each spring advanced, none evaluated
            // again (the same contacts, in the same order, as the branch below visits).
            next.par_iter_mut().zip(&pending.rows).for_each(|(rows, evaluated)| {
                rows.start.clone_from(&evaluated.start);
                rows.entries.clear();
                rows.entries.extend(
                    evaluated
                        .entries
                        .iter()
                        .map(|(partner, c)| (*partner, this.advance_spring(c, dt))),
                );
            });
        } else {
            next.par_iter_mut().enumerate().for_each(|(c, rows)| {
                rows.start.clear();
                rows.entries.clear();
                rows.start.push(0);
                for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    this.for_each_contact(soil, grid, walls, r_max, i, true, |key, hist, contact| {
                        let spring = this.advance_spring(&SpringInput::of(contact, hist), dt);
                        rows.entries.push((key.1, spring));
                    });
                    rows.start.push(rows.entries.len() as u32);
                }
            });
        }
        // The pending contacts are used: their buffers go back, marked as of no state.
        pending.id.clear();
        self.pending.put(pending);
        let len = next.iter().map(|rows| rows.entries.len()).sum();
        self.springs.owner.clear();
        self.springs.owner.extend_from_slice(&soil.id);
        self.springs.owner_ascends = soil.id.windows(2).all(|w| w[0] < w[1]);
        self.springs.len = len;
        self.spare_rows = std::mem::replace(&mut self.springs.chunks, next);
    }

    /// The tangential and rolling springs of every contact ([`Springs::to_numbers`]).
    fn history(&self) -> Vec<Real> {
        self.springs.to_numbers()
    }

    fn restore_history(&mut self, history: &[Real]) -> bool {
        match Springs::from_parts(history) {
            Some(springs) => {
                self.springs = springs;
                self.pending = Pending::default();
                true
            }
            None => false,
        }
    }

    fn history_of(&self, keep: &dyn Fn(u32) -> bool) -> Option<Vec<Real>> {
        Some(self.springs.to_numbers_of(keep))
    }

    fn bounds_are_static(&self) -> bool {
        true
    }

    fn soil_only(&self) -> bool {
        true
    }

    fn time_step_bounds(&self, ctx: &StepContext<'_>, _forces: &Forces, out: &mut Vec<TimeStepBound>) {
        let soil = &ctx.state.soil;
        let Some(r_min) = soil.radius.iter().copied().reduce(Real::min) else {
            return;
        };
        let s = &self.soil;
        out.push(TimeStepBound {
            name: "dem.rayleigh",
            max_dt: self.rayleigh_fraction * rayleigh_time_step(r_min, s.density, s.youngs_modulus, s.poisson_ratio),
        });
        if s.contact_law == ContactLaw::Linear {
            // A linear contact lasts t_c = π √(m*/K_N) (undamped); resolve it with 20 steps.
            let m = s.grain_mass(r_min);
            let k = contact::linear_stiffness(s.youngs_modulus, r_min, r_min);
            let t_c = std::f64::consts::PI * (contact::effective_mass(m, m) / k).sqrt();
            out.push(TimeStepBound {
                name: "dem.contact_time",
                max_dt: t_c / 20.0,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::SoilMaterial;

    /// A squeezed lattice of grains (spacing 1.9 r) moving and spinning at varied velocities.
    fn pack() -> State {
        let r = 0.001;
        let mut positions = Vec::new();
        for k in 0..6 {
            for j in 0..6 {
                for i in 0..6 {
                    positions.push(Vec3::new(i as Real, j as Real, k as Real) * (1.9 * r));
                }
            }
        }
        let mut soil = ParticleSet::at_rest(positions, 1e-5, r);
        for (n, (v, w)) in soil
            .velocity
            .iter_mut()
            .zip(soil.angular_velocity.iter_mut())
            .enumerate()
        {
            let s = n as Real;
            *v = Vec3::new((s * 0.37).sin(), (s * 0.91).cos(), (s * 0.13).sin()) * 0.05;
            *w = Vec3::new((s * 0.29).cos(), (s * 0.61).sin(), (s * 0.43).cos()) * 20.0;
        }
        State {
            soil,
            ..State::default()
        }
    }

    /// A soil with rolling resistance, the [`pack`] and its grid.
    fn rolling_pack() -> (Soil, State, NeighborGrid) {
        let material = SoilMaterial {
            rolling_friction: 0.2,
            ..Default::default()
        };
        let state = pack();
        let mut grid = NeighborGrid::new(2.0 * 0.001);
        grid.rebuild(&state.soil.position);
        (material.validate().unwrap(), state, grid)
    }

    /// The history update from the force pass's contacts equals, to the bit, the update that
    /// evaluates the contacts itself; and a state changed after the force pass is not taken
    /// for it.
    #[test]
    fn springs_from_the_force_pass_are_those_evaluated_again() {
        let (soil, state, grid) = rolling_pack();
        let ctx = StepContext::new(&state, Vec3::zeros()).with_soil_grid(&grid);
        let forces_of = |term: &DemContact| {
            let mut f = Forces::default();
            f.reset(&state);
            term.accumulate(&ctx, &mut f).unwrap();
            f
        };
        let (mut reused, mut evaluated) = (
            ContactParams::default().validate(&soil).unwrap(),
            ContactParams::default().validate(&soil).unwrap(),
        );
        for _ in 0..5 {
            let (a, b) = (forces_of(&reused), forces_of(&evaluated));
            assert_eq!(a.soil, b.soil);
            assert_eq!(a.soil_torque, b.soil_torque);
            reused.advance_history(&ctx, 1e-5);
            // The other term's pending contacts are dropped: it evaluates them again.
            evaluated.pending.take();
            evaluated.advance_history(&ctx, 1e-5);
            assert!(reused.springs() > state.soil.len(), "the pack is in contact");
            assert_eq!(reused.springs(), evaluated.springs());
            for (x, y) in reused.springs.chunks.iter().zip(&evaluated.springs.chunks) {
                assert_eq!(x.start, y.start);
                assert_eq!(x.entries, y.entries);
            }
        }
        // A force pass on another state: its contacts are not used for this one.
        let mut moved = state.clone();
        moved.soil.velocity[7].x += 1e-3;
        let moved_ctx = StepContext::new(&moved, Vec3::zeros()).with_soil_grid(&grid);
        let mut f = Forces::default();
        f.reset(&moved);
        reused.accumulate(&moved_ctx, &mut f).unwrap();
        assert!(!reused.pending.0.lock().unwrap().were_evaluated_on(&state.soil));
        reused.advance_history(&ctx, 1e-5);
        evaluated.pending.take();
        evaluated.advance_history(&ctx, 1e-5);
        for (x, y) in reused.springs.chunks.iter().zip(&evaluated.springs.chunks) {
            assert_eq!(x.entries, y.entries);
        }
    }

    /// The contact term of `soil` after `steps` force passes and history updates on `ctx`.
    fn stepped_term(soil: &Soil, ctx: &StepContext<'_>, steps: usize) -> DemContact {
        let mut term = ContactParams::default().validate(soil).unwrap();
        for _ in 0..steps {
            term.accumulate(ctx, &mut soil_force_buffer(ctx.state)).unwrap();
            term.advance_history(ctx, 1e-5);
        }
        term
    }

    /// Zero forces for the groups of `state`.
    fn soil_force_buffer(state: &State) -> Forces {
        let mut f = Forces::default();
        f.reset(state);
        f
    }

    /// The forces and torques `term` gives the grains of `ctx`.
    fn soil_forces(term: &DemContact, ctx: &StepContext<'_>) -> (Vec<Vec3>, Vec<Vec3>) {
        let mut f = soil_force_buffer(ctx.state);
        term.accumulate(ctx, &mut f).unwrap();
        (f.soil, f.soil_torque)
    }

    /// The springs written as numbers and read back are the same springs, and the term
    /// restored from them computes the same forces, to the bit; malformed numbers are refused.
    #[test]
    fn the_history_restores_bit_for_bit() {
        let (soil, state, grid) = rolling_pack();
        let ctx = StepContext::new(&state, Vec3::zeros()).with_soil_grid(&grid);
        let term = stepped_term(&soil, &ctx, 3);
        let history = term.history();
        assert!(term.springs() > state.soil.len(), "the pack is in contact");
        let mut restored = ContactParams::default().validate(&soil).unwrap();
        assert!(restored.restore_history(&history));
        assert_eq!(restored.springs(), term.springs());
        assert_eq!(restored.history(), history);
        assert_eq!(soil_forces(&restored, &ctx), soil_forces(&term, &ctx));
        assert!(!restored.restore_history(&history[..history.len() - 1]), "truncated");
        let mut bad = history.clone();
        bad[0] = 0.5;
        assert!(!restored.restore_history(&bad), "a fractional id");
        assert_eq!(restored.history(), history, "a refused history changes nothing");
    }

    /// The history split by grains (odd and even ids, put back in the other order) restores
    /// the same springs and forces, to the bit; a grain given twice is refused.
    #[test]
    fn the_history_split_by_grains_restores_as_one() {
        let (soil, state, grid) = rolling_pack();
        let ctx = StepContext::new(&state, Vec3::zeros()).with_soil_grid(&grid);
        let term = stepped_term(&soil, &ctx, 3);
        let (odd, even) = (
            term.history_of(&|id| id % 2 == 1).unwrap(),
            term.history_of(&|id| id % 2 == 0).unwrap(),
        );
        assert!(!odd.is_empty() && !even.is_empty());
        let mut restored = ContactParams::default().validate(&soil).unwrap();
        assert!(restored.restore_history(&[odd.clone(), even.clone()].concat()));
        assert_eq!(restored.history(), term.history());
        assert_eq!(soil_forces(&restored, &ctx), soil_forces(&term, &ctx));
        assert!(!restored.restore_history(&[odd.clone(), odd].concat()), "a grain twice");
    }
}
