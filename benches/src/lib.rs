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
        tank: loam_base::Vec3::new(1.6, width, 1.3),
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
