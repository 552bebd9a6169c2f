//! The physical watchdog: after each step (CPU backend; on the GPU backend at the end of each
//! interval, when the state is back on the host) it checks, from one pass over the particles,
//! what makes a run physically absurd while its numbers stay finite, and warns once per check
//! or stops the run naming the check, the particle, the step and what to change:
//!
//! * `escaped`: a water particle or grain more than two of its radii outside the scene's domain
//!   (the scene gives it, [`crate::Solver::set_domain`]). Stops (default), or with
//!   `[solver] escaped = "remove"` the particles are removed and counted;
//! * `mach` (weakly compressible water, `sph.wcsph`): the Mach number `|v|max / c` above
//!   [`MACH_WARN`] warns (the density error grows as Ma², and the scene's own rule is
//!   `c ≥ 10 |v|max`), above [`MACH_STOP`] stops;
//! * `compression` (`sph.wcsph`): the mean positive density deviation `⟨max(ρ/ρ0 − 1, 0)⟩`
//!   above [`COMPRESSION_WARN`] warns, above [`COMPRESSION_STOP`] stops (the water is no longer
//!   water: the speed of sound is far too low for the flow);
//! * `fixed_dt` (a warning, with `bound_violation = "record"`): a fixed step above a stability
//!   bound ([`crate::stats::RunStats::bound_violations`] counts them);
//! * `inside_wall`: a water particle's or grain's centre more than [`WALL_DEPTH_RADII`] of its
//!   radii past a wall's layer of boundary particles, into the wall (the scene gives the walls,
//!   [`crate::Solver::set_walls`]). One such particle warns (an impact pushed it through the
//!   sampling); more than [`WALL_STOP_FRACTION`] of a group at once stops the run (the walls
//!   leak).
//!
//! Incompressible water (`sph.dfsph`) is checked by its own solves: the first that stops at
//! its iteration limit above its tolerance warns (`density_solve`, `divergence_solve`; the
//! projection statistics count them, and `on_iteration_limit = "stop"` stops). Units: SI.

use crate::error::SolverError;
use crate::stats::RunStats;
use loam_base::term::FluidFields;
use loam_base::{Group, ParticleSet, Real, State, Vec3};
use rayon::prelude::*;

/// Mach number above which the watchdog warns (`c` under 10× the flow speed).
pub const MACH_WARN: Real = 0.1;
/// Mach number above which it stops the run.
pub const MACH_STOP: Real = 0.3;
/// Mean positive density deviation above which it warns (dimensionless; 3 %).
pub const COMPRESSION_WARN: Real = 0.03;
/// Mean positive density deviation above which it stops the run (10 %).
pub const COMPRESSION_STOP: Real = 0.1;
/// How far outside the domain a particle may go before it has escaped, in its radii.
pub const ESCAPE_MARGIN_RADII: Real = 2.0;
/// How far past a wall's boundary particles a centre may go before it is inside the wall, in
/// its radii (a quarter of the spacing: an Akinci wall keeps the water about one spacing away).
pub const WALL_DEPTH_RADII: Real = 0.5;
/// The fraction of a group's particles inside walls at once above which the run stops.
pub const WALL_STOP_FRACTION: Real = 0.01;

/// A wall the particles must not enter: one of the scene's boundary bodies, as the scene
/// knows its shape ([`crate::Solver::set_walls`]).
pub trait Wall: Send + Sync + std::fmt::Debug {
    /// The wall's name (the scene's body).
    fn name(&self) -> &str;
    /// A box `(min, max)` (m) outside which [`Wall::depth`] is never positive.
    fn bounds(&self) -> (Vec3, Vec3);
    /// How far the point `x` is past the wall's layer of boundary particles, into the wall, m
    /// (negative on the water's side; `None` where `x` is not in the wall at all, e.g. beyond a
    /// container's wall or above its open top).
    fn depth(&self, x: &Vec3) -> Option<Real>;
    /// Over how many steps one full check of this wall is spread (1: every particle every step;
    /// more for walls whose depth is costly, e.g. triangle meshes). A particle inside a solid
    /// stays there for many steps, so a spread check still finds it.
    fn stride(&self) -> usize {
        1
    }
}

/// What happens to particles that leave the scene's domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Escaped {
    /// Stop the run with [`SolverError::Watchdog`] naming the count, the first ids and
    /// positions (default).
    #[default]
    Stop,
    /// Remove them from the run and count them (`RunStats::escaped_removed`).
    Remove,
}

/// One warning of the watchdog (the first of its check in a run).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Warning {
    /// The check (`mach`, `compression`, `fixed_dt`, …).
    pub check: String,
    /// The step it was first seen at.
    pub step: u64,
    /// Its simulated time, s.
    pub time: Real,
    /// What was seen and what to change.
    pub message: String,
}

/// What the watchdog knows of the scene.
#[derive(Debug, Clone, Default)]
pub(crate) struct Watchdog {
    /// The scene's domain `(min, max)`, m.
    pub(crate) domain: Option<(Vec3, Vec3)>,
    /// The speed of sound of weakly compressible water, m/s (`None`: no `sph.wcsph`).
    pub(crate) speed_of_sound: Option<Real>,
    /// The water's rest density, kg/m³.
    pub(crate) rest_density: Real,
    pub(crate) escaped: Escaped,
    /// The scene's walls.
    pub(crate) walls: Vec<std::sync::Arc<dyn Wall>>,
}

/// The particles of a group outside the domain: how many, and the first few (id, position).
struct Outside {
    count: usize,
    first: Vec<(u32, Vec3)>,
}

/// Whether particle `i` of `set` is more than [`ESCAPE_MARGIN_RADII`] of its radii outside
/// the box `lo`–`hi`.
fn has_escaped(set: &ParticleSet, i: usize, lo: &Vec3, hi: &Vec3) -> bool {
    let (x, m) = (set.position[i], ESCAPE_MARGIN_RADII * set.radius[i]);
    (0..3).any(|a| x[a] < lo[a] - m || x[a] > hi[a] + m)
}

fn outside(set: &ParticleSet, lo: &Vec3, hi: &Vec3) -> Outside {
    let is_out = |i: usize| has_escaped(set, i, lo, hi);
    let count = (0..set.len()).into_par_iter().filter(|&i| is_out(i)).count();
    let first = if count == 0 {
        Vec::new()
    } else {
        (0..set.len())
            .filter(|&i| is_out(i))
            .take(3)
            .map(|i| (set.id[i], set.position[i]))
            .collect()
    };
    Outside { count, first }
}

/// The particles of a group found inside one wall: how many, and the deepest (id, position,
/// depth in m).
struct InsideWall {
    count: usize,
    deepest: (u32, Vec3, Real),
}

/// The particles of `set` inside `wall` at `step` (those of this step's share of the wall's
/// [`Wall::stride`]), if any.
fn inside_wall(set: &ParticleSet, wall: &dyn Wall, step: u64) -> Option<InsideWall> {
    let (lo, hi) = wall.bounds();
    let stride = wall.stride().max(1);
    let share = (step % stride as u64) as usize;
    let depth_of = |i: usize| -> Option<Real> {
        let (x, margin) = (set.position[i], 2.0 * set.radius[i]);
        if (0..3).any(|a| x[a] < lo[a] - margin || x[a] > hi[a] + margin) {
            return None;
        }
        wall.depth(&x).filter(|&d| d > WALL_DEPTH_RADII * set.radius[i])
    };
    let (count, deepest) = (share..set.len())
        .into_par_iter()
        .step_by(stride)
        .filter_map(|i| depth_of(i).map(|d| (1usize, (i, d))))
        .reduce(
            || (0, (usize::MAX, Real::MIN)),
            |a, b| (a.0 + b.0, if b.1.1 > a.1.1 { b.1 } else { a.1 }),
        );
    (count > 0).then(|| InsideWall {
        count,
        deepest: (set.id[deepest.0], set.position[deepest.0], deepest.1),
    })
}

impl Watchdog {
    /// The checks on the state after a step; `fields` are the step's water fields (density at
    /// its start). Removes escaped particles when told to, and then returns, by group (water,
    /// soil), the indices kept (`new[i] = old[kept[i]]`), for the terms and memories that
    /// follow the particles.
    pub(crate) fn check(
        &self,
        state: &mut State,
        fields: &FluidFields,
        stats: &mut RunStats,
    ) -> Result<[Option<Vec<u32>>; 2], SolverError> {
        let removed = self.check_escaped(state, stats)?;
        self.check_walls(state, stats)?;
        if let Some(c) = self.speed_of_sound {
            self.check_weak_compressibility(state, fields, c, stats)?;
        }
        Ok(removed)
    }

    fn check_escaped(&self, state: &mut State, stats: &mut RunStats) -> Result<[Option<Vec<u32>>; 2], SolverError> {
        let mut removed = [None, None];
        let Some((lo, hi)) = self.domain else {
            return Ok(removed);
        };
        for (k, group) in [Group::Water, Group::Soil].into_iter().enumerate() {
            let set = match group {
                Group::Water => &mut state.water,
                _ => &mut state.soil,
            };
            let out = outside(set, &lo, &hi);
            if out.count == 0 {
                continue;
            }
            if self.escaped == Escaped::Stop {
                let first: Vec<String> = out
                    .first
                    .iter()
                    .map(|(id, x)| format!("id {id} at ({:.3}, {:.3}, {:.3}) m", x.x, x.y, x.z))
                    .collect();
                return Err(SolverError::Watchdog {
                    check: "escaped",
                    step: state.step,
                    time: state.time,
                    message: format!(
                        "{} {group} particle(s) left the domain ({:?} – {:?} m, beyond {ESCAPE_MARGIN_RADII} radii), first {}; \
                         they are thrown out by too large a step or too soft a wall: lower the step (`max_dt`, `fixed_dt`), \
                         raise the walls' stiffness or the speed of sound, enlarge [simulation.domain] if the flow \
                         belongs there, or set `[solver] escaped = \"remove\"` to drop such particles",
                        out.count,
                        lo.as_slice(),
                        hi.as_slice(),
                        first.join(", ")
                    ),
                });
            }
            let keep: Vec<u32> = (0..set.len() as u32)
                .filter(|&i| !has_escaped(set, i as usize, &lo, &hi))
                .collect();
            set.permute(&keep);
            removed[k] = Some(keep);
            stats.escaped_removed += out.count as u64;
            stats.warn(
                "escaped",
                state.step,
                state.time,
                format!(
                    "{} {group} particle(s) left the domain and were removed (`escaped = \"remove\"`), first id {}",
                    out.count, out.first[0].0
                ),
            );
        }
        Ok(removed)
    }

    /// `inside_wall`: the particles of each group whose centres are inside a wall.
    fn check_walls(&self, state: &State, stats: &mut RunStats) -> Result<(), SolverError> {
        for group in [Group::Water, Group::Soil] {
            let set = match group {
                Group::Water => &state.water,
                _ => &state.soil,
            };
            for wall in &self.walls {
                let Some(found) = inside_wall(set, wall.as_ref(), state.step) else {
                    continue;
                };
                let checked = set.len().div_ceil(wall.stride().max(1));
                let leaks = found.count > 1 && found.count as Real > WALL_STOP_FRACTION * checked as Real;
                if !leaks && stats.has_warned("inside_wall") {
                    continue;
                }
                let (id, x, depth) = found.deepest;
                let about = format!(
                    "{} {group} particle(s) inside wall `{}`, deepest {group} particle {id} at ({:.4}, {:.4}, {:.4}) m, \
                     {:.2} mm past the wall's boundary particles",
                    found.count,
                    wall.name(),
                    x.x,
                    x.y,
                    x.z,
                    1e3 * depth
                );
                let advice = "the flow hits the wall faster than its sampling holds: lower the step (`max_dt`, \
                              `cfl_number`), make the wall thicker than one particle, or use a finer `particle_radius`";
                if leaks {
                    return Err(SolverError::Watchdog {
                        check: "inside_wall",
                        step: state.step,
                        time: state.time,
                        message: format!(
                            "{about}: more than {:.0} % of those checked, the wall leaks; {advice}",
                            100.0 * WALL_STOP_FRACTION
                        ),
                    });
                }
                stats.warn("inside_wall", state.step, state.time, format!("{about}; {advice}"));
            }
        }
        Ok(())
    }

    fn check_weak_compressibility(
        &self,
        state: &State,
        fields: &FluidFields,
        speed_of_sound: Real,
        stats: &mut RunStats,
    ) -> Result<(), SolverError> {
        let water = &state.water;
        if water.is_empty() {
            return Ok(());
        }
        let (fastest, speed2) = water
            .velocity
            .par_iter()
            .enumerate()
            .map(|(i, v)| (i, v.norm_squared()))
            .reduce(|| (0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let mach = speed2.sqrt() / speed_of_sound;
        if mach > MACH_WARN {
            // The messages are composed only when a check fires (not every step).
            let (id, x) = (water.id[fastest], water.position[fastest]);
            let about = format!(
                "water particle {id} at ({:.3}, {:.3}, {:.3}) m moves at {:.2} m/s, Mach {mach:.2} with c = {speed_of_sound} m/s",
                x.x,
                x.y,
                x.z,
                speed2.sqrt()
            );
            let advice = "raise `speed_of_sound` to at least 10× the flow's top speed (10 √(2 g H) for water \
                          falling a height H; `loam check` prints it) or use `sph.dfsph`";
            if mach > MACH_STOP {
                return Err(SolverError::Watchdog {
                    check: "mach",
                    step: state.step,
                    time: state.time,
                    message: format!("{about}, above {MACH_STOP}: the water is far from incompressible; {advice}"),
                });
            }
            stats.warn(
                "mach",
                state.step,
                state.time,
                format!("{about}, above {MACH_WARN} (density errors grow as Ma²); {advice}"),
            );
        }
        if fields.density.len() != water.len() || self.rest_density <= 0.0 {
            return Ok(());
        }
        let rho0 = self.rest_density;
        let excess: Real = fields.density.par_iter().map(|rho| (rho / rho0 - 1.0).max(0.0)).sum();
        let mean = excess / water.len() as Real;
        if mean <= COMPRESSION_WARN {
            return Ok(());
        }
        let what = format!(
            "the water is compressed by {:.1} % on average (c = {speed_of_sound} m/s)",
            100.0 * mean
        );
        let advice = "raise `speed_of_sound` or use `sph.dfsph`";
        if mean > COMPRESSION_STOP {
            return Err(SolverError::Watchdog {
                check: "compression",
                step: state.step,
                time: state.time,
                message: format!("{what}, above {:.0} %: {advice}", 100.0 * COMPRESSION_STOP),
            });
        }
        stats.warn(
            "compression",
            state.step,
            state.time,
            format!("{what}, above {:.0} %: {advice}", 100.0 * COMPRESSION_WARN),
        );
        Ok(())
    }
}
