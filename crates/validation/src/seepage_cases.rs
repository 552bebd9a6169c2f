//! Seepage validation cases (VALIDATION §5, §7.1): Archimedes on a held grain, a
//! saturated bed at rest, and Darcy flow through a frozen packing. Grains are *held* (their
//! positions and velocities restored after every step), so only the water moves.

use crate::cases::shepard;
use crate::cases::with_solver;
use crate::setups::{GRAVITY, WaterSolver};
use crate::{CaseResult, Curve, Level, Mode, details, levels};
use anyhow::{Context, Result};
use loam_base::{BoundarySet, ParticleSet, Real, State, Vec3, sphere_volume};
use seepage::formulas::{STANDARD_GRAVITY, model_conductivity_flux};
use solver::geometry::{self, WallSampling};
use solver::{Solver, SolverConfig, SolverSettings, TermConfig};
use sph_core::{AkinciBoundaryParams, WaterParams, WcsphParams};

/// Grain density of every case, kg/m³ (the paper's soil).
const GRAIN_DENSITY: Real = 2700.0;

/// Spacing of a simple-cubic grain lattice, as a multiple of the grain radius: solid fraction
/// `(4/3 π)/2.1³ = 0.452`, porosity 0.548.
const LATTICE: Real = 2.1;

/// Geometric porosity of the grain lattice of spacing `LATTICE r`.
fn lattice_porosity() -> Real {
    1.0 - sphere_volume(1.0) / LATTICE.powi(3)
}

/// Water of particle radius `r` in `regions` (box, lattice spacing), grains of radius `r` at
/// `grains`, walls, and the configuration with `terms` (after the water solver — `sph.wcsph`
/// with α = 0.1, or `sph.dfsph` — and `sph.akinci_boundary`).
#[allow(clippy::too_many_arguments)]
fn mixture(
    water_solver: &WaterSolver,
    r: Real,
    speed_of_sound: Real,
    regions: &[(Vec3, Vec3, Real)],
    grains: Vec<Vec3>,
    walls: Vec<Vec3>,
    gravity: Real,
    terms: Vec<TermConfig>,
) -> Result<(SolverConfig, State)> {
    let water = WaterParams::new(r, speed_of_sound);
    let mass = water.validate()?.particle_mass();
    let positions: Vec<Vec3> = regions
        .iter()
        .flat_map(|(lo, hi, s)| geometry::fill_box(*lo, *hi, *s))
        .collect();
    let material = dem_core::SoilMaterial {
        density: GRAIN_DENSITY,
        ..Default::default()
    };
    let state = State {
        water: ParticleSet::at_rest(positions, mass, r),
        soil: ParticleSet::at_rest(grains, material.validate()?.grain_mass(r), r),
        boundary: BoundarySet::new(walls),
        ..State::default()
    };
    let solver_term = match water_solver {
        WaterSolver::Wcsph => TermConfig::Wcsph(WcsphParams {
            viscosity: 0.1,
            ..WcsphParams::default()
        }),
        WaterSolver::Dfsph(p) => TermConfig::Dfsph(p.clone()),
    };
    let mut all = vec![
        solver_term,
        TermConfig::AkinciBoundary(AkinciBoundaryParams { friction: 0.0 }),
    ];
    all.extend(terms);
    let config = SolverConfig {
        water: Some(water),
        soil: Some(material),
        terms: all,
        coupling: Default::default(),
        soil_bodies: Vec::new(),
        settings: SolverSettings {
            gravity: [0.0, 0.0, -gravity],
            ..SolverSettings::default()
        },
    };
    Ok((config, state))
}

/// Advances to `t_end` holding the grains in place, calling `sample` every `sample_dt`.
fn run_held(
    solver: &mut Solver,
    state: &mut State,
    t_end: Real,
    sample_dt: Real,
    mut sample: impl FnMut(&State, &Solver),
) -> Result<(u64, f64)> {
    let held = state.soil.position.clone();
    let mut next = 0.0;
    while state.time < t_end - 1e-12 {
        next = Real::min(next + sample_dt, t_end);
        while state.time < next - 1e-12 {
            solver.step(state)?;
            state.soil.position.copy_from_slice(&held);
            state.soil.velocity.iter_mut().for_each(|v| *v = Vec3::zeros());
        }
        sample(state, solver);
    }
    Ok((solver.stats().steps, solver.stats().physics_seconds()))
}

// ---------------------------------------------------------------------------------------------

/// §7.1: grains held at several depths in a hydrostatic tank feel `ρ_w g V_k` upwards.
pub fn archimedes(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let depth = 0.4;
    let mut out = Vec::new();
    let mut curves = Vec::new();
    for n in levels(mode, &[8.0, 12.0], &[16.0, 24.0]) {
        let spacing = depth / n;
        let r = 0.5 * spacing;
        let h = 2.0 * spacing;
        // Four layers of 3 × 3 grains, 0.1 m apart (one support at n = 8), at depths 0.28, 0.2
        // and 0.12 m (the bulk) and half a support below the surface.
        let heights = [0.12, 0.2, 0.28, depth - 0.5 * h];
        let grains: Vec<Vec3> = heights
            .iter()
            .flat_map(|&z| (0..9).map(move |q| Vec3::new(0.1 + 0.1 * (q % 3) as Real, 0.1 + 0.1 * (q / 3) as Real, z)))
            .collect();
        let walls = geometry::box_walls(
            Vec3::zeros(),
            Vec3::new(depth, depth, 1.5 * depth),
            WallSampling::open_tank(spacing),
        );
        let (cfg, mut state) = mixture(
            water_solver,
            r,
            10.0 * (2.0 * GRAVITY * depth).sqrt(),
            &[(Vec3::zeros(), Vec3::repeat(depth), spacing)],
            grains.clone(),
            walls,
            GRAVITY,
            vec![TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default())],
        )?;
        let mut solver = Solver::new(&cfg, &mut state).context("Archimedes set-up")?;
        let weight = 1000.0 * GRAVITY * sphere_volume(r);
        let (t_end, window) = (1.0, 0.6);
        let mut sums = vec![0.0; grains.len()];
        let mut samples = 0usize;
        let (steps, wall) = run_held(&mut solver, &mut state, t_end, 0.0025, |s, solver| {
            if s.time >= window - 1e-9 {
                for (k, sum) in sums.iter_mut().enumerate() {
                    *sum += solver.forces().soil[k].z / weight;
                }
                samples += 1;
            }
        })?;
        // Mean over each layer of nine grains.
        let ratios: Vec<Real> = sums
            .chunks(9)
            .map(|layer| layer.iter().sum::<Real>() / (9 * samples.max(1)) as Real)
            .collect();
        let error = ratios[..3].iter().map(|q| (q - 1.0).abs()).fold(0.0, Real::max);
        curves.push(Curve {
            label: format!("H/dx = {n}"),
            x: heights.iter().map(|z| depth - z).collect(),
            y: ratios.clone(),
            reference: false,
        });
        out.push(Level {
            label: format!("H/dx = {n}"),
            spacing,
            particles: state.water.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error,
            details: details(&[
                ("ratio_depth_0.28m", ratios[0]),
                ("ratio_depth_0.20m", ratios[1]),
                ("ratio_depth_0.12m", ratios[2]),
                ("ratio_near_surface", ratios[3]),
                ("near_surface_depth_over_support", 0.5),
            ]),
        });
    }
    curves.push(Curve {
        label: "Archimedes".into(),
        x: vec![0.0, depth],
        y: vec![1.0, 1.0],
        reference: true,
    });
    let (case, title, companion) = with_solver(
        "seepage_archimedes",
        "Buoyancy of held grains in a still tank (Archimedes)",
        water_solver,
    );
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: "Archimedes: F = ρ_w g V_k upwards (VALIDATION §7.1)".into(),
        metric: "max over the three bulk layers of |F_z / (ρ_w g V_k) − 1|, F_z averaged over the nine grains of a layer and over t ∈ [0.6, 1.0] s; the layer half a support below the surface is reported, not gated".into(),
        threshold: 0.05,
        threshold_reason: "VALIDATION §7.1 expects a few per cent in the bulk (kernel-sum error of ∇p)".into(),
        levels: out,
        curves: Some(("depth below the surface (m)".into(), "F_z / (ρ_w g V_k)".into(), curves)),
        ..CaseResult::default()
    }
    .finish(2))
}

// ---------------------------------------------------------------------------------------------

/// §5.1 test B: a frozen grain bed under a free water layer at rest stays hydrostatic.
pub fn saturated_bed(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let depth = 0.4;
    let bed_top = 0.4 * depth;
    let n0 = lattice_porosity();
    let mut out = Vec::new();
    let mut curves = Vec::new();
    for n in levels(mode, &[8.0, 12.0], &[16.0, 24.0]) {
        let spacing = depth / n;
        let r = 0.5 * spacing;
        let h = 2.0 * spacing;
        let gs = LATTICE * r;
        let m = (depth / gs).floor() as usize;
        let layers = (bed_top / gs).round() as usize;
        let mut grains = Vec::new();
        for k in 0..layers {
            for j in 0..m {
                for i in 0..m {
                    grains.push(Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * gs);
                }
            }
        }
        let bed = layers as Real * gs;
        let walls = geometry::box_walls(
            Vec3::zeros(),
            Vec3::new(depth, depth, 1.5 * depth),
            WallSampling::open_tank(spacing),
        );
        // Water fills the tank and the bed at its free-water spacing (the default superficial
        // pore model: water overlaps the grains).
        let (cfg, mut state) = mixture(
            water_solver,
            r,
            10.0 * (2.0 * GRAVITY * depth).sqrt(),
            &[(Vec3::zeros(), Vec3::repeat(depth), spacing)],
            grains,
            walls,
            GRAVITY,
            vec![
                TermConfig::SeepageDrag(seepage::DragParams {
                    drag_coefficient: 0.05,
                    by_body: Default::default(),
                }),
                TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default()),
            ],
        )?;
        let mut solver = Solver::new(&cfg, &mut state).context("saturated-bed set-up")?;
        let kernel = solver.water().expect("water").kernel;
        let rho_g = 1000.0 * GRAVITY;
        // Probes on the centre line from one support above the floor to one below the surface.
        let probes: Vec<Vec3> = (0..)
            .map(|k| Vec3::new(0.5 * depth, 0.5 * depth, h + k as Real * 0.5 * spacing))
            .take_while(|x| x.z <= depth - h)
            .collect();
        let (t_end, window) = (1.0, 0.6);
        let mut probe_sum = vec![0.0; probes.len()];
        let (mut samples, mut v2_bed, mut v_count) = (0usize, 0.0, 0usize);
        let mut grid = loam_base::NeighborGrid::new(kernel.support_radius());
        let (steps, wall) = run_held(&mut solver, &mut state, t_end, 0.0025, |s, solver| {
            if s.time < window - 1e-9 {
                return;
            }
            let p = &solver.fluid_fields().pressure;
            grid.rebuild(&s.water.position);
            for (sum, x) in probe_sum.iter_mut().zip(&probes) {
                *sum += shepard(&grid, p, &kernel, x);
            }
            for (x, v) in s.water.position.iter().zip(&s.water.velocity) {
                if x.z < bed - h && x.z > h && (h..depth - h).contains(&x.x) && (h..depth - h).contains(&x.y) {
                    v2_bed += v.norm_squared();
                    v_count += 1;
                }
            }
            samples += 1;
        })?;
        let mean: Vec<Real> = probe_sum.iter().map(|s| s / samples.max(1) as Real).collect();
        let exact = |z: Real| rho_g * (depth - z);
        let rms = |sel: &dyn Fn(Real) -> bool| {
            let v: Vec<Real> = probes
                .iter()
                .zip(&mean)
                .filter(|(x, _)| sel(x.z))
                .map(|(x, p)| (p - exact(x.z)).powi(2))
                .collect();
            (v.iter().sum::<Real>() / v.len().max(1) as Real).sqrt() / (rho_g * depth)
        };
        let error = rms(&|_| true);
        let error_bed = rms(&|z| z < bed);
        let v_rms = (v2_bed / v_count.max(1) as Real).sqrt();
        curves.push(Curve {
            label: format!("H/dx = {n}"),
            x: probes.iter().map(|x| x.z).collect(),
            y: mean.iter().map(|p| p / rho_g).collect(),
            reference: false,
        });
        out.push(Level {
            label: format!("H/dx = {n}"),
            spacing,
            particles: state.water.len() + state.soil.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error,
            details: details(&[
                ("rel_l2_pressure_in_bed", error_bed),
                ("bed_height_m", bed),
                ("lattice_porosity", n0),
                ("spurious_speed_rms_in_bed_m_per_s", v_rms),
                ("spurious_speed_over_sqrt_gH", v_rms / (GRAVITY * depth).sqrt()),
            ]),
        });
    }
    curves.push(Curve {
        label: "hydrostatic ρ g (H − z)".into(),
        x: vec![0.0, depth],
        y: vec![depth, 0.0],
        reference: true,
    });
    let (case, title, companion) = with_solver(
        "seepage_saturated_bed_at_rest",
        "Saturated grain bed at rest under free water (hydrostatic through the bed)",
        water_solver,
    );
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: "hydrostatic pore pressure p = ρ_w g (H − z) through the bed and above it, zero water velocity (VALIDATION §5.1 test B)".into(),
        metric: "relative L2 error of the time-averaged pore pressure on the centre line (t ∈ [0.6, 1.0] s) against ρ g (H − z), / ρ g H; the bed-only error and the rms water speed in the bed are reported".into(),
        threshold: 0.03,
        threshold_reason: "the free-water hydrostatic case reaches 1.6 % at H/dx = 12; the bed adds the kernel error of the porosity at its top".into(),
        levels: out,
        curves: Some(("z (m)".into(), "p / (ρ g) (m)".into(), curves)),
        secondary_error: Some("spurious_speed_over_sqrt_gH".into()),
        ..CaseResult::default()
    }
    .finish(2))
}

// ---------------------------------------------------------------------------------------------

/// §5.1 test A: water driven through a frozen packing by a hydraulic gradient `i` (gravity
/// `i g_n` in a tube filled with grains): Darcy's law `q = K i` with the model's conductivity.
pub fn darcy_column(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let r = 0.001;
    let spacing = 2.0 * r;
    let cd = 0.05;
    let n0 = lattice_porosity();
    let k_model = model_conductivity_flux(n0, cd);
    let gs = LATTICE * r;
    // Superficial pore model: water in the bed at its free-water spacing.
    let in_bed = spacing;
    let width = 5.0 * in_bed;
    let column = 24.0 * in_bed;
    let t_end = 0.18;
    let mut out = Vec::new();
    let mut curve = Curve {
        label: "loam".into(),
        x: vec![],
        y: vec![],
        reference: false,
    };
    for i in levels(mode, &[0.5, 1.0], &[0.25, 2.0]) {
        let travel = 1.5 * k_model * i / n0 * t_end;
        let height = column + travel + 4.0 * spacing;
        let h = 2.0 * spacing;
        // Grains fill the tube and extend one support beyond its walls, so that water near a
        // wall sees the same packing as in the middle.
        let (lo, hi) = (
            Vec3::new(-h, -h, -travel - h),
            Vec3::new(width + h, width + h, column + h),
        );
        let count = |a: usize| ((hi[a] - lo[a]) / gs).floor() as usize;
        let mut grains = Vec::new();
        for k in 0..count(2) {
            for j in 0..count(1) {
                for q in 0..count(0) {
                    grains.push(lo + Vec3::new(q as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * gs);
                }
            }
        }
        let walls = geometry::box_walls(
            Vec3::new(0.0, 0.0, -height + column),
            Vec3::new(width, width, column + spacing),
            WallSampling {
                open_top: false,
                ..WallSampling::open_tank(spacing)
            },
        );
        let g = i * STANDARD_GRAVITY;
        let (cfg, mut state) = mixture(
            water_solver,
            r,
            10.0,
            &[(Vec3::zeros(), Vec3::new(width, width, column), in_bed)],
            grains,
            walls,
            g,
            vec![
                TermConfig::SeepageDrag(seepage::DragParams {
                    drag_coefficient: cd,
                    by_body: Default::default(),
                }),
                TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default()),
            ],
        )?;
        let mut solver = Solver::new(&cfg, &mut state).context("Darcy set-up")?;
        let (mut v_sum, mut samples) = (0.0, 0usize);
        let (steps, wall) = run_held(&mut solver, &mut state, t_end, 0.002, |s, _| {
            if s.time < 0.6 * t_end - 1e-9 {
                return;
            }
            // Mean downward speed of the water away from the column's ends.
            let zs: Vec<Real> = s.water.position.iter().map(|x| x.z).collect();
            let (zmin, zmax) = zs
                .iter()
                .fold((Real::INFINITY, Real::NEG_INFINITY), |(a, b), z| (a.min(*z), b.max(*z)));
            let (mut sum, mut cnt) = (0.0, 0usize);
            for (x, v) in s.water.position.iter().zip(&s.water.velocity) {
                if x.z > zmin + 0.25 * (zmax - zmin) && x.z < zmax - 0.25 * (zmax - zmin) {
                    sum += -v.z;
                    cnt += 1;
                }
            }
            v_sum += sum / cnt.max(1) as Real;
            samples += 1;
        })?;
        let v = v_sum / samples.max(1) as Real;
        let flux = n0 * v;
        let expected = k_model * i;
        curve.x.push(i);
        curve.y.push(flux);
        let porosity_sph = {
            let c = solver.coupling_fields();
            c.water_porosity.iter().sum::<Real>() / c.water_porosity.len().max(1) as Real
        };
        out.push(Level {
            label: format!("i = {i}"),
            spacing: i,
            particles: state.water.len() + state.soil.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error: (flux / expected - 1.0).abs(),
            details: details(&[
                ("hydraulic_gradient", i),
                ("flux_m_per_s", flux),
                ("flux_model_m_per_s", expected),
                ("conductivity_model_m_per_s", k_model),
                ("lattice_porosity", n0),
                ("mean_sph_porosity_of_water", porosity_sph),
                ("rel_error_porosity", (porosity_sph / n0 - 1.0).abs()),
            ]),
        });
    }
    let mut pts: Vec<(Real, Real)> = curve.x.iter().copied().zip(curve.y.iter().copied()).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    (curve.x, curve.y) = pts.into_iter().unzip();
    // Linearity: least-squares line q = q_0 + K_fit i; the slope is gated, the intercept (flow at
    // zero gradient: drift of the water towards the lattice's larger pores, and the column ends)
    // is reported.
    let m = curve.x.len() as Real;
    let (mx, my) = (curve.x.iter().sum::<Real>() / m, curve.y.iter().sum::<Real>() / m);
    let sxx: Real = curve.x.iter().map(|x| (x - mx).powi(2)).sum();
    let sxy: Real = curve.x.iter().zip(&curve.y).map(|(x, y)| (x - mx) * (y - my)).sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    for l in &mut out {
        let point = l.error;
        l.error = (slope / k_model - 1.0).abs();
        l.details.insert("rel_error_point".into(), serde_json::json!(point));
        l.details
            .insert("fitted_conductivity_m_per_s".into(), serde_json::json!(slope));
        l.details
            .insert("flux_at_zero_gradient_m_per_s".into(), serde_json::json!(intercept));
    }
    let xs = curve.x.clone();
    let reference = Curve {
        label: format!("q = K i, K = C_d n³/(1−n)³ = {k_model:.4} m/s"),
        y: xs.iter().map(|i| k_model * i).collect(),
        x: xs,
        reference: true,
    };
    let (case, title, companion) = with_solver(
        "seepage_darcy_column",
        "Darcy flow through a frozen grain packing (flux against hydraulic gradient)",
        water_solver,
    );
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: "Darcy's law q = K i with the model's conductivity K = C_d n³/(1 − n)³ (derived from eq. 12 × V_k at the lattice porosity n = 0.548, C_d = 0.05 m/s; seepage::formulas)".into(),
        metric: "|K_fit/K − 1|, K_fit the slope of the least-squares line through (i, q) over all gradients (every level shows it); \
                 q = n × mean water speed in the middle half of the column over the last 40 % of 0.18 s (from 3.6 relaxation times ρ_0 C_d n/(γ_w (1−n)³) = 30 ms on). \
                 Per-gradient |q/(K i) − 1| and the zero-gradient intercept are in the details".into(),
        threshold: 0.1,
        threshold_reason: "the SPH porosity seen by the water differs from the lattice one by up to 5 % (drag ∝ (1−n)²/n: ≈ 10 %), and the column ends add partially wetted grains".into(),
        levels: out,
        curves: Some(("hydraulic gradient i".into(), "Darcy flux q (m/s)".into(), vec![curve, reference])),
        secondary_error: Some("rel_error_point".into()),
        ..CaseResult::default()
    }
    .finish(2))
}

// ---------------------------------------------------------------------------------------------

/// Validation references §7.2: a porous block of grains (a rigid lattice spanning the tank, so
/// the water cannot go round it) settling through still water reaches the model's Darcy terminal
/// velocity. With the superficial pore model the grains do not displace water, so the water stays
/// at rest and carries the drag as a pressure gradient `D/n` across the block (`D` the drag per
/// volume), which the grains feel as extra buoyancy: per grain `β v (1 + (1 − n)/n) = β v / n`
/// balances the buoyant weight, `v_t = n · v_D`, `v_D = (ρ_s/ρ_w − 1) (g/g_n) C_d n/(1 − n)²`
/// (`seepage::formulas::darcy_settling_velocity`).
///
/// That velocity is the bulk's. At each face the grain porosity of eq. 11 (a kernel sum over
/// the grains around) sees the missing grains beyond the face: the face layers have a larger
/// n_k, a much weaker drag (∝ (1 − n)²/n) and part of the pressure jump is smeared outside the
/// block, so a block of T layers sinks faster by a face term ∝ 1/T. The case measures blocks of
/// 4, 8, 12 and 16 layers and extrapolates `v(T) = v_∞ + a/T` (least squares over the three
/// thickest blocks up to each level) to the bulk value, which is compared with `v_t`.
pub fn porous_block(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let r = 0.001;
    let spacing = 2.0 * r;
    let cd = 0.01;
    let n0 = lattice_porosity();
    let gs = LATTICE * r;
    let cells = 11usize;
    let width = cells as Real * gs;
    let height = 0.06;
    let v_expected = n0 * seepage::formulas::darcy_settling_velocity(GRAIN_DENSITY, 1000.0, GRAVITY, n0, cd);
    let mut out = Vec::new();
    let mut curves = Vec::new();
    let mut measured_speeds: Vec<(Real, Real)> = Vec::new();
    for layers in levels(mode, &[4.0, 8.0], &[12.0, 16.0]) {
        let layers = layers as usize;
        let top = 0.7 * height;
        // The block spans the tank and goes on behind the side walls for one support, so that
        // water next to a wall sees the same packing as in the middle instead of a leak along
        // the wall. Only the grains at least one lattice cell from the walls drive the block;
        // the others follow it: next to an Akinci wall the water's SPH pressure gradient is
        // truncated, and a probe (8 layers) measured 0.94 of the grain weight carried by the
        // ring at the wall against 1.17–1.18 on every ring inside; with that ring driving too, the
        // extrapolated bulk speed came out 9.7 % above v_t in this 11-cell-wide tank, without it
        // 2.5 %. The interior stands for a wide block.
        let outer = 2i64;
        let (mut grains, mut inner, mut layer) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..layers {
            for j in -outer..cells as i64 + outer {
                for i in -outer..cells as i64 + outer {
                    grains.push(Vec3::new(
                        (i as Real + 0.5) * gs,
                        (j as Real + 0.5) * gs,
                        top - (k as Real + 0.5) * gs,
                    ));
                    let driving = 1..cells as i64 - 1;
                    inner.push(driving.contains(&i) && driving.contains(&j));
                    layer.push(k);
                }
            }
        }
        let walls = geometry::box_walls(
            Vec3::zeros(),
            Vec3::new(width, width, 1.2 * height),
            WallSampling::open_tank(spacing),
        );
        let (cfg, mut state) = mixture(
            water_solver,
            r,
            10.0,
            &[(Vec3::zeros(), Vec3::new(width, width, height), spacing)],
            grains,
            walls,
            GRAVITY,
            vec![
                TermConfig::SeepageDrag(seepage::DragParams {
                    drag_coefficient: cd,
                    by_body: Default::default(),
                }),
                TermConfig::SeepageBuoyancy(seepage::BuoyancyParams::default()),
            ],
        )?;
        let mut solver = Solver::new(&cfg, &mut state).context("porous-block set-up")?;
        // The water starts as a lattice without pressure: hold the block while it settles to
        // hydrostatic (its acoustic ringing would carry the block), then release it.
        let settle = 0.3;
        run_held(&mut solver, &mut state, settle, 0.05, |_, _| {})?;
        let start = state.soil.position.clone();
        let centre0 = start
            .iter()
            .zip(&inner)
            .filter(|(_, b)| **b)
            .fold(Vec3::zeros(), |a, (x, _)| a + x)
            / inner.iter().filter(|b| **b).count() as Real;
        let t_end = settle + 0.08;
        let (mut t, mut v) = (vec![0.0], vec![0.0]);
        let (mut sum, mut samples) = (0.0, 0usize);
        let mut next = settle;
        while state.time < t_end - 1e-12 {
            next = Real::min(next + 0.002, t_end);
            while state.time < next - 1e-12 {
                solver.step(&mut state)?;
                // The block moves as one rigid body with the mean velocity of its driving
                // grains; it only translates, and only vertically (the walls hold it).
                let n = inner.iter().filter(|b| **b).count() as Real;
                let vz = state
                    .soil
                    .velocity
                    .iter()
                    .zip(&inner)
                    .filter(|(_, b)| **b)
                    .map(|(v, _)| v.z)
                    .sum::<Real>()
                    / n;
                let z = state
                    .soil
                    .position
                    .iter()
                    .zip(&inner)
                    .filter(|(_, b)| **b)
                    .map(|(x, _)| x.z)
                    .sum::<Real>()
                    / n;
                for (x, x0) in state.soil.position.iter_mut().zip(&start) {
                    *x = x0 + Vec3::new(0.0, 0.0, z - centre0.z);
                }
                state
                    .soil
                    .velocity
                    .iter_mut()
                    .for_each(|x| *x = Vec3::new(0.0, 0.0, vz));
            }
            let speed = -state.soil.velocity[0].z;
            t.push(state.time - settle);
            v.push(speed);
            if state.time >= settle + 0.03 - 1e-9 {
                sum += speed;
                samples += 1;
            }
        }
        let measured = sum / samples.max(1) as Real;
        // Grain porosity n_k (eq. 11) of the inner grains of the top face layer and of the
        // middle layer: the face effect.
        let layer_porosity = |l: usize| {
            let n: Vec<Real> = (0..state.soil.len())
                .filter(|&k| inner[k] && layer[k] == l)
                .map(|k| solver.coupling_fields().soil_porosity[k])
                .collect();
            n.iter().sum::<Real>() / n.len().max(1) as Real
        };
        let (face_porosity, bulk_porosity) = (layer_porosity(0), layer_porosity(layers / 2));
        measured_speeds.push((layers as Real, measured));
        curves.push(Curve {
            label: format!("{layers} grain layers"),
            x: t,
            y: v,
            reference: false,
        });
        out.push(Level {
            label: format!("block {layers} grains thick"),
            spacing: 1.0 / layers as Real,
            particles: state.water.len() + state.soil.len() + state.boundary.len(),
            steps: solver.stats().steps,
            wall_seconds: solver.stats().physics_seconds(),
            error: (measured / v_expected - 1.0).abs(),
            details: details(&[
                ("terminal_velocity_m_per_s", measured),
                ("model_terminal_velocity_m_per_s", v_expected),
                ("rel_error_this_block", (measured / v_expected - 1.0).abs()),
                ("lattice_porosity", n0),
                ("grain_porosity_face_layer", face_porosity),
                ("grain_porosity_middle_layer", bulk_porosity),
                ("drag_coefficient_m_per_s", cd),
            ]),
        });
    }
    // Bulk speed: v(T) = v_∞ + a/T fitted to the (up to) three thickest blocks so far.
    for k in 1..out.len() {
        let pts = &measured_speeds[k.saturating_sub(2)..=k];
        let bulk = extrapolate_inverse_thickness(pts);
        out[k].error = (bulk / v_expected - 1.0).abs();
        out[k]
            .details
            .insert("bulk_terminal_velocity_m_per_s".into(), serde_json::json!(bulk));
    }

    curves.push(Curve {
        label: format!("model v_t = n v_D = {v_expected:.4} m/s"),
        x: vec![0.0, 0.08],
        y: vec![v_expected, v_expected],
        reference: true,
    });
    let (case, title, companion) = with_solver(
        "seepage_porous_block_settling",
        "Porous block settling at the model's Darcy terminal velocity",
        water_solver,
    );
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: "the model's terminal velocity v_t = n (ρ_s/ρ_w − 1) C_d n/(1 − n)² (derived from eq. 12 × V_k, the buoyancy and the superficial pore model; VALIDATION §7.2)".into(),
        metric: "|v_∞/v_t − 1|, v_∞ the bulk speed extrapolated from v(T) = v_∞ + a/T (least squares over the three thickest blocks up to the level; the first level shows its own |v/v_t − 1|), \
                 v the block's sinking speed averaged from 0.03 to 0.08 s after its release (≈ 7–20 relaxation times), the water settled for 0.3 s with the block held. \
                 Each block's own error and the face and middle layers' grain porosity are in the details".into(),
        threshold: 0.1,
        threshold_reason: "the extrapolation in 1/T leaves the O(1/T²) face terms (the 4-to-8-layer pair extrapolates to −6.5 %, the three thickest to +2.5 %), and the SPH porosity the water sees differs from the lattice one by a few per cent (drag ∝ (1−n)²/n)".into(),
        levels: out,
        curves: Some(("t (s)".into(), "sinking speed (m/s)".into(), curves)),
        secondary_error: Some("rel_error_this_block".into()),
        ..CaseResult::default()
    }
    .finish(4))
}

/// `v_∞` of the least-squares line `v = v_∞ + a/T` through `(T, v)` points (one point: its `v`).
fn extrapolate_inverse_thickness(points: &[(Real, Real)]) -> Real {
    let m = points.len() as Real;
    let (mx, my) = (
        points.iter().map(|(t, _)| 1.0 / t).sum::<Real>() / m,
        points.iter().map(|(_, v)| v).sum::<Real>() / m,
    );
    let sxx: Real = points.iter().map(|(t, _)| (1.0 / t - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return my;
    }
    let sxy: Real = points.iter().map(|(t, v)| (1.0 / t - mx) * (v - my)).sum();
    my - sxy / sxx * mx
}

#[cfg(test)]
mod tests {
    use super::extrapolate_inverse_thickness;

    /// The fit recovers `v_∞` of an exact `v_∞ + a/T` law and of a single point.
    #[test]
    fn inverse_thickness_extrapolation() {
        let law = |t: f64| 0.025 + 0.07 / t;
        let pts: Vec<(f64, f64)> = [8.0, 12.0, 16.0].iter().map(|&t| (t, law(t))).collect();
        assert!((extrapolate_inverse_thickness(&pts) - 0.025).abs() < 1e-12);
        assert_eq!(extrapolate_inverse_thickness(&pts[..1]), law(8.0));
    }
}
