//! Shared set-up of loam's benchmarks: the WCSPH dam break at a given size, advanced past its
//! first steps so that the benchmark measures a moving flow, not a lattice at rest.

use loam_base::State;
use solver::{BoundViolation, Solver};

/// Benchmark sizes (water particles): about 30k, 120k and 500k, or 5k and 20k with `BENCH_QUICK=1`.
pub fn sizes() -> Vec<usize> {
    if std::env::var_os("BENCH_QUICK").is_some() {
        vec![5_000, 20_000]
    } else {
        vec![30_000, 120_000, 500_000]
    }
}

/// Particle radius of the comparison with SPlisHSPlasH, m.
pub const PARTICLE_RADIUS: f64 = 0.025;
/// Fixed step of the comparison with SPlisHSPlasH, s.
pub const FIXED_DT: f64 = 5e-4;

/// A dam break with about `particles` water particles of radius [`PARTICLE_RADIUS`], a fixed
/// step [`FIXED_DT`] (violations of the adaptive bound are counted, not refused), advanced
/// `warm_steps` steps.
pub fn dam_break(particles: usize, warm_steps: usize) -> (Solver, State) {
    let (mut config, mut state) = validation::setups::benchmark_dam_break(particles, PARTICLE_RADIUS).build();
    config.settings.fixed_dt = Some(FIXED_DT);
    config.settings.bound_violation = BoundViolation::Record;
    let mut solver = Solver::new(&config, &mut state).expect("benchmark set-up is valid");
    for _ in 0..warm_steps {
        solver.step(&mut state).expect("benchmark steps are stable");
    }
    (solver, state)
}

/// Peak resident memory of this process (VmHWM), bytes, where /proc is available.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// DEM benchmark sizes (grains): about 20k, 80k and 300k, or 5k and 20k with `BENCH_QUICK=1`.
pub fn dem_sizes() -> Vec<usize> {
    if std::env::var_os("BENCH_QUICK").is_some() {
        vec![5_000, 20_000]
    } else {
        vec![20_000, 80_000, 300_000]
    }
}

/// Grain radius of the DEM benchmark, m.
pub const GRAIN_RADIUS: f64 = 0.005;

/// A settling block of about `grains` soil grains (radius [`GRAIN_RADIUS`], the paper's soil)
/// in a closed box, with `dem.contact` and, if `capillary`, `capillary.bridge` (γ_0 = 0.15 N/m),
/// advanced `warm_steps` steps so that the contacts are formed.
pub fn soil_box(grains: usize, capillary: bool, warm_steps: usize) -> (Solver, State) {
    let (mut config, mut state) = validation::setups::benchmark_soil_box(grains, GRAIN_RADIUS);
    if !capillary {
        config.terms.retain(|t| t.id() != "capillary.bridge");
    }
    let mut solver = Solver::new(&config, &mut state).expect("benchmark set-up is valid");
    for _ in 0..warm_steps {
        solver.step(&mut state).expect("benchmark steps are stable");
    }
    (solver, state)
}

/// What shows a granular benchmark is what it claims to be, at its end: grain–grain contacts
/// per grain (pairs that overlap, `|x_i − x_j| < r_i + r_j`, counted once per pair and twice
/// per grain: a settled random pack has about 6), the translational kinetic energy per grain
/// (J) and the top speed (m/s).
pub fn packing_sanity(soil: &loam_base::ParticleSet) -> serde_json::Value {
    let n = soil.len();
    let largest = soil.radius.iter().copied().fold(0.0, f64::max);
    let mut grid = loam_base::NeighborGrid::new((2.0 * largest).max(f64::MIN_POSITIVE));
    grid.rebuild(&soil.position);
    let overlaps: usize = (0..n)
        .map(|i| {
            let mut count = 0;
            grid.for_each_neighbor(&soil.position[i], 2.0 * largest, |j, _, r2| {
                let touch = soil.radius[i] + soil.radius[j as usize];
                count += usize::from(j as usize > i && r2 < touch * touch);
            });
            count
        })
        .sum();
    let kinetic: f64 = (0..n)
        .map(|i| 0.5 * soil.mass[i] * soil.velocity[i].norm_squared())
        .sum();
    serde_json::json!({
        "contacts_per_grain": 2.0 * overlaps as f64 / n.max(1) as f64,
        "kinetic_energy_per_grain_j": kinetic / n.max(1) as f64,
        "top_speed_m_s": soil.velocity.iter().map(|v| v.norm()).fold(0.0, f64::max),
    })
}

/// Milliseconds per step of each timer over `steps` timed steps (`before`: the timers when
/// timing started, so warm-up steps are left out).
pub fn ms_per_step(
    now: &std::collections::BTreeMap<String, f64>,
    before: &std::collections::BTreeMap<String, f64>,
    steps: u64,
) -> serde_json::Map<String, serde_json::Value> {
    now.iter()
        .map(|(k, v)| {
            let ms = (v - before.get(k).copied().unwrap_or(0.0)) / steps as f64 * 1e3;
            (k.clone(), serde_json::json!(ms))
        })
        .collect()
}

/// Coupled-step benchmark sizes (moving particles: water + grains): about 100k, 500k and 1.4M
/// (the paper's Example 4), or 10k and 40k with `BENCH_QUICK=1`.
pub fn coupled_sizes() -> Vec<usize> {
    if std::env::var_os("BENCH_QUICK").is_some() {
        vec![10_000, 40_000]
    } else {
        vec![100_000, 500_000, 1_400_000]
    }
}

/// The coupled tank (`validation::setups::benchmark_coupled`, grains of radius 1 mm) with about
/// `particles` moving particles, advanced `warm_steps` steps.
pub fn coupled_tank(particles: usize, warm_steps: usize) -> (Solver, State) {
    let (config, mut state) = validation::setups::benchmark_coupled(particles, 0.001);
    let mut solver = Solver::new(&config, &mut state).expect("benchmark set-up is valid");
    for _ in 0..warm_steps {
        solver.step(&mut state).expect("benchmark steps are stable");
    }
    (solver, state)
}

/// Column width `a` (m) and height (m) of the time-to-solution dam break.
pub const TTS_COLUMN: (f64, f64) = (0.4, 0.6);

/// Where SPlisHSPlasH 2.19 puts the first water layer of the time-to-solution dam break, in
/// spacings from its wall particles: its boundary particles lie on the tank's faces and its
/// fluid block, asked to start 2 r off the walls, starts at 4 r = 2 spacings (its particle
/// positions read back after start-up: at r = 4.87 mm the water spans 0.0195…0.3896 ×
/// 0.0195…0.3799 × 0.0195…0.5941 m, 39 × 38 × 60 = 88 920 particles; loam's inset block is
/// that lattice, particle for particle). loam's own walls sit 0.6 spacings behind the faces
/// ([`solver::geometry::WALL_OFFSET`]); the inset run puts them on the faces as SPlisHSPlasH
/// does, so that the slots between the block and the walls are SPlisHSPlasH's, 2 spacings wide.
pub const TTS_INSET_FIRST_LAYER: f64 = 2.0;

/// The time-to-solution tank's inner box, m: `[0, x] × [0, y] × [0, z]`.
pub const TTS_TANK: (f64, f64, f64) = (1.6, 0.4, 1.3);

/// What says whether a dam break's front is the water's or a few particles': the bulk front
/// (the 99.9th percentile of x plus a radius, m), the particles more than two spacings ahead
/// of it, the particles outside the tank (a coordinate more than a radius outside
/// [`TTS_TANK`]) and the top speed (m/s). `benches/time_to_solution.py` computes the same for
/// SPlisHSPlasH.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontSanity {
    /// The 99.9th percentile of x plus a radius, m.
    pub bulk_front: f64,
    /// Particles more than two spacings beyond `bulk_front`.
    pub ahead_of_bulk_front: usize,
    /// Particles outside the tank.
    pub outside_tank: usize,
    /// The largest speed, m/s.
    pub top_speed: f64,
}

impl FrontSanity {
    /// The figures of water at `position` (m) with `velocity` (m/s) and `particle_radius` (m).
    pub fn of(position: &[loam_base::Vec3], velocity: &[loam_base::Vec3], particle_radius: f64) -> Self {
        let mut xs: Vec<f64> = position.iter().map(|p| p.x).collect();
        xs.sort_by(f64::total_cmp);
        let bulk_front = match xs.len() {
            0 => 0.0,
            n => xs[((n - 1) as f64 * 0.999).floor() as usize] + particle_radius,
        };
        let ahead_of_bulk_front = xs.iter().filter(|&&x| x > bulk_front + 4.0 * particle_radius).count();
        let (lx, ly, lz) = TTS_TANK;
        let r = particle_radius;
        let outside =
            |p: &loam_base::Vec3| p.x < -r || p.y < -r || p.z < -r || p.x > lx + r || p.y > ly + r || p.z > lz + r;
        FrontSanity {
            bulk_front,
            ahead_of_bulk_front,
            outside_tank: position.iter().filter(|p| outside(p)).count(),
            top_speed: velocity.iter().map(|v| v.norm()).fold(0.0, f64::max),
        }
    }
}

/// The time-to-solution dam break of issue 13 (a 0.4 × 0.4 × 0.6 m column against the wall of
/// an open 1.6 × 0.4 × 1.3 m tank, Akinci walls) at `particle_radius` (m) with `water_solver`,
/// advanced to `t_end` (s). With `inset` the particles are SPlisHSPlasH's own (read back from its
/// start-up, see [`TTS_INSET_FIRST_LAYER`]): the wall particles on the tank's faces and the water
/// from two spacings off the back wall, the floor and both side walls. A failure is printed and
/// ends the process (benchmark binaries).
pub fn tts_dam_break(
    particle_radius: f64,
    inset: bool,
    water_solver: validation::setups::WaterSolver,
    t_end: f64,
) -> (Solver, State) {
    let (width, height) = TTS_COLUMN;
    let spacing = 2.0 * particle_radius;
    // The lattice's first layer sits half a spacing above `water_lo`.
    let gap = if inset {
        (TTS_INSET_FIRST_LAYER - 0.5) * spacing
    } else {
        0.0
    };
    let mut walls = solver::geometry::WallSampling::open_tank(spacing);
    if inset {
        walls.offset = 0.0;
    }
    let (config, mut state) = validation::setups::WaterInTank {
        tank: loam_base::Vec3::new(TTS_TANK.0, TTS_TANK.1, TTS_TANK.2),
        water_lo: loam_base::Vec3::repeat(gap),
        water_hi: loam_base::Vec3::new(width, width - gap, height),
        spacing,
        speed_of_sound: 48.5, // 20 √(g H): the bundled scene's (WCSPH only)
        viscosity: 0.02,
        wall_friction: 0.0,
        walls,
        solver: water_solver,
    }
    .build();
    let exit = |e: &dyn std::fmt::Display| -> ! {
        eprintln!("error: {e:#}");
        std::process::exit(1)
    };
    let mut solver = Solver::new(&config, &mut state).unwrap_or_else(|e| exit(&e));
    if let Err(e) = solver.advance_to(&mut state, t_end) {
        exit(&e);
    }
    (solver, state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use loam_base::Vec3;

    /// Hand-placed water: 1 999 particles at x ≤ 0.5 m, one 0.1 m ahead and one below the
    /// floor; the figures counted by hand.
    #[test]
    fn front_sanity_counts_what_was_placed() {
        let r = 0.005;
        let mut position: Vec<Vec3> = (0..1999)
            .map(|k| Vec3::new(0.5 * k as f64 / 1998.0, 0.2, 0.1))
            .collect();
        position.push(Vec3::new(0.6, 0.2, 0.1));
        position.push(Vec3::new(0.3, 0.2, -0.1));
        let mut velocity = vec![Vec3::zeros(); position.len()];
        velocity[5] = Vec3::new(0.0, 3.0, 4.0);
        let s = FrontSanity::of(&position, &velocity, r);
        // The 99.9th percentile of 2 001 values is the one at sorted index ⌊2000 × 0.999⌋ = 1998:
        // with the one at 0.3 m among them, the lattice's 1 998th, 0.5 × 1997/1998 m.
        assert!((s.bulk_front - (0.5 * 1997.0 / 1998.0 + r)).abs() < 1e-12, "{s:?}");
        assert_eq!(s.ahead_of_bulk_front, 1);
        assert_eq!(s.outside_tank, 1);
        assert_eq!(s.top_speed, 5.0);
    }

    /// Three grains in a row, the middle one touching both, a fourth apart: 2 pairs, so
    /// 4 / 4 = 1 contact a grain; the kinetic energy of the one moving grain.
    #[test]
    fn packing_sanity_counts_overlapping_pairs() {
        let r = 0.01;
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.9 * r, 0.0, 0.0),
            Vec3::new(3.8 * r, 0.0, 0.0),
            Vec3::new(10.0 * r, 0.0, 0.0),
        ];
        let mut soil = loam_base::ParticleSet::at_rest(positions, 2.0, r);
        soil.velocity[3] = Vec3::new(0.0, 0.0, 2.0);
        let s = packing_sanity(&soil);
        assert_eq!(s["contacts_per_grain"], 1.0);
        assert_eq!(s["kinetic_energy_per_grain_j"], 0.5 * 2.0 * 4.0 / 4.0);
        assert_eq!(s["top_speed_m_s"], 2.0);
    }
}
