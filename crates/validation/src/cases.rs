//! The water validation cases (VALIDATION §1–2) and the case registry.

use crate::setups::{self, GRAVITY, WaterInTank, WaterSolver};
use crate::{CaseResult, Curve, Level, Mode, details, interpolate, levels, reference};
use anyhow::{Context, Result};
use loam_base::{Real, State, Vec3};
use solver::Solver;
use solver::geometry::WallSampling;
use sph_core::CubicSpline;

/// Names of all cases, in report order.
pub const CASES: &[&str] = &[
    "kernel_moments",
    "hydrostatic_tank",
    "hydrostatic_tank_irregular_walls",
    "dam_break_2d_martin_moyce",
    "dam_break_2d_koshizuka_oka",
    "dam_break_3d_lobovsky",
    "dam_break_2d_trixi_h400",
    "hydrostatic_tank_dfsph",
    "hydrostatic_tank_irregular_walls_dfsph",
    "dam_break_2d_martin_moyce_dfsph",
    "dam_break_2d_koshizuka_oka_dfsph",
    "dam_break_3d_lobovsky_dfsph",
    "dam_break_2d_trixi_h400_dfsph",
    "dem_hertz_impact_chung_ooi",
    "dem_restitution",
    "dem_incline_friction",
    "capillary_yade_regression",
    "dem_angle_of_repose_capillary",
    "dem_column_collapse",
    "soil_pouring_example_1",
    "seepage_archimedes",
    "seepage_saturated_bed_at_rest",
    "seepage_darcy_column",
    "seepage_porous_block_settling",
    "seepage_archimedes_dfsph",
    "seepage_saturated_bed_at_rest_dfsph",
    "seepage_darcy_column_dfsph",
    "seepage_porous_block_settling_dfsph",
    "example_2_chess_flood",
    "example_3_bunny",
    "example_4_dam_breaking",
    "example_5_valley_three_dams",
];

/// Cases that only `--full` runs (or naming them): the paper's Examples 2, 3 and 5 take minutes
/// each at their preview size (the quick run keeps Example 4, at half size); the porous-block
/// settling case needs four blocks up to 16 layers thick for its extrapolation (12 min).
pub const FULL_ONLY: &[&str] = &[
    "seepage_porous_block_settling",
    "seepage_porous_block_settling_dfsph",
    "example_2_chess_flood",
    "example_3_bunny",
    "example_5_valley_three_dams",
];

/// Runs one case by name.
pub fn run(name: &str, mode: Mode) -> Result<CaseResult> {
    match name {
        "kernel_moments" => Ok(kernel_moments(mode)),
        "hydrostatic_tank" => hydrostatic(mode, false, &WaterSolver::Wcsph),
        "hydrostatic_tank_irregular_walls" => hydrostatic(mode, true, &WaterSolver::Wcsph),
        "dam_break_2d_martin_moyce" => dam_break_front(mode, FrontCase::MartinMoyce, &WaterSolver::Wcsph),
        "dam_break_2d_koshizuka_oka" => dam_break_front(mode, FrontCase::KoshizukaOka, &WaterSolver::Wcsph),
        "dam_break_3d_lobovsky" => lobovsky(mode, &WaterSolver::Wcsph),
        "dam_break_2d_trixi_h400" => dam_break_trixi(mode, &WaterSolver::Wcsph),
        "hydrostatic_tank_dfsph" => hydrostatic(mode, false, &dfsph()),
        "hydrostatic_tank_irregular_walls_dfsph" => hydrostatic(mode, true, &dfsph()),
        "dam_break_2d_martin_moyce_dfsph" => dam_break_front(mode, FrontCase::MartinMoyce, &dfsph()),
        "dam_break_2d_koshizuka_oka_dfsph" => dam_break_front(mode, FrontCase::KoshizukaOka, &dfsph()),
        "dam_break_3d_lobovsky_dfsph" => lobovsky(mode, &dfsph()),
        "dam_break_2d_trixi_h400_dfsph" => dam_break_trixi(mode, &dfsph()),
        "dem_hertz_impact_chung_ooi" => crate::soil_cases::hertz_impact(mode),
        "dem_restitution" => crate::soil_cases::restitution(mode),
        "dem_incline_friction" => crate::soil_cases::incline(mode),
        "capillary_yade_regression" => crate::soil_cases::capillary_regression(mode),
        "soil_pouring_example_1" => crate::soil_cases::soil_pouring(mode),
        "dem_angle_of_repose_capillary" => crate::soil_cases::angle_of_repose(mode),
        "dem_column_collapse" => crate::soil_cases::column_collapse(mode),
        "seepage_archimedes" => crate::seepage_cases::archimedes(mode, &WaterSolver::Wcsph),
        "seepage_saturated_bed_at_rest" => crate::seepage_cases::saturated_bed(mode, &WaterSolver::Wcsph),
        "seepage_darcy_column" => crate::seepage_cases::darcy_column(mode, &WaterSolver::Wcsph),
        "seepage_porous_block_settling" => crate::seepage_cases::porous_block(mode, &WaterSolver::Wcsph),
        "seepage_archimedes_dfsph" => crate::seepage_cases::archimedes(mode, &dfsph()),
        "seepage_saturated_bed_at_rest_dfsph" => crate::seepage_cases::saturated_bed(mode, &dfsph()),
        "seepage_darcy_column_dfsph" => crate::seepage_cases::darcy_column(mode, &dfsph()),
        "seepage_porous_block_settling_dfsph" => crate::seepage_cases::porous_block(mode, &dfsph()),
        "example_2_chess_flood" => crate::example_cases::chess_flood(mode),
        "example_3_bunny" => crate::example_cases::bunny(mode),
        "example_4_dam_breaking" => crate::example_cases::dam_breaking(mode),
        "example_5_valley_three_dams" => crate::example_cases::valley(mode),
        other => anyhow::bail!("unknown validation case `{other}`; cases: {}", CASES.join(", ")),
    }
}

/// The incompressible solver of the `_dfsph` twins of the water cases: `sph.dfsph` with its
/// defaults (the twin of a case is the case with this solver, every other setting the same).
fn dfsph() -> WaterSolver {
    WaterSolver::Dfsph(sph_core::DfsphParams::default())
}

/// A case's name and title with its solver: the WCSPH case keeps its name, the DFSPH twin
/// gets `_dfsph` and "(sph.dfsph)"; and the case it is compared with in the plots.
pub(crate) fn with_solver(case: &str, title: &str, solver: &WaterSolver) -> (String, String, Option<String>) {
    match solver {
        WaterSolver::Wcsph => (case.into(), title.into(), None),
        WaterSolver::Dfsph(_) => (
            format!("{case}_dfsph"),
            format!("{title} (sph.dfsph)"),
            Some(case.into()),
        ),
    }
}

/// Runs `solver` to `t_end`, calling `sample` every `sample_dt` (not timed). Returns the steps
/// and the wall time of the physics loop.
fn simulate(
    solver: &mut Solver,
    state: &mut State,
    t_end: Real,
    sample_dt: Real,
    mut sample: impl FnMut(&State, &Solver),
) -> Result<(u64, f64)> {
    let mut next = 0.0;
    while state.time < t_end - 1e-12 {
        next = (next + sample_dt).min(t_end);
        solver.advance_to(state, next)?;
        sample(state, solver);
    }
    Ok((solver.stats().steps, solver.stats().physics_seconds()))
}

// ---------------------------------------------------------------------------------------------
// Kernel properties

/// Lattice quadrature of the kernel's zeroth and second moments against their exact values.
fn kernel_moments(mode: Mode) -> CaseResult {
    let (m0_exact, m2_exact) = reference::cubic_kernel_moments();
    let support = 1.0;
    let kernel = CubicSpline::new(support);
    let mut out = Vec::new();
    for n in levels(mode, &[4.0, 8.0, 16.0], &[32.0, 64.0]) {
        let t = std::time::Instant::now();
        let n = n as i64;
        let dx = support / n as f64;
        let (mut m0, mut m2) = (0.0, 0.0);
        for i in -n..n {
            for j in -n..n {
                for k in -n..n {
                    let x = Vec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * dx;
                    let w = kernel.value(x.norm());
                    m0 += w;
                    m2 += w * x.x * x.x;
                }
            }
        }
        let v = dx.powi(3);
        let (m0, m2) = (m0 * v, m2 * v / (support * support));
        let e0 = (m0 - m0_exact).abs() / m0_exact;
        let e2 = (m2 - m2_exact).abs() / m2_exact;
        out.push(Level {
            label: format!("R/dx = {n}"),
            spacing: dx,
            particles: (2 * n as usize).pow(3),
            steps: 0,
            wall_seconds: t.elapsed().as_secs_f64(),
            error: e0.max(e2),
            details: details(&[
                ("integral_W", m0),
                ("integral_x2_W_over_R2", m2),
                ("rel_error_W", e0),
                ("rel_error_x2W", e2),
            ]),
        });
    }
    // Discrete consistency on the simulation's own lattice (R = 2Δx): partition of unity
    // Σ_j V W_ij and gradient completeness −Σ_j V (x_j − x_i)_z ∂W/∂z_i (both 1 in the continuum).
    let lattice = CubicSpline::new(2.0);
    let (mut unity, mut completeness) = (0.0, 0.0);
    for i in -3i32..=3 {
        for j in -3i32..=3 {
            for k in -3i32..=3 {
                let d = -Vec3::new(i as f64, j as f64, k as f64);
                unity += lattice.value(d.norm());
                completeness += -d.z * lattice.gradient(&d, d.norm_squared()).z;
            }
        }
    }
    if let Some(last) = out.last_mut() {
        last.details
            .insert("lattice_R_2dx_partition_of_unity".into(), serde_json::json!(unity));
        last.details.insert(
            "lattice_R_2dx_gradient_completeness".into(),
            serde_json::json!(completeness),
        );
    }
    CaseResult {
        case: "kernel_moments".into(),
        title: "Cubic spline kernel: normalisation and second moment".into(),
        reference: "exact moments ∫W dV = 1, ∫x²W dV/R² = 3/40 (analytic; tests/data/sph_kernel_moments.csv)".into(),
        metric: "max relative error of the two moments by midpoint lattice quadrature".into(),
        threshold: 1e-3,
        threshold_reason: "the kernel is C² with compact support, so midpoint quadrature converges at second order; \
                           at 16 points per support radius an error of order (1/16)²/10 ≈ 4e-4 is expected, \
                           a kernel with a wrong constant (e.g. the 1/(πh³) cubic of the authors' code, ∫W = 1/8) fails by 0.9"
            .into(),
        levels: out,
        ..CaseResult::default()
    }
    .finish(3)
}

// ---------------------------------------------------------------------------------------------
// Hydrostatic tank

fn hydrostatic(mode: Mode, irregular: bool, water_solver: &WaterSolver) -> Result<CaseResult> {
    let depth = 0.4;
    let mut out = Vec::new();
    for n in levels(mode, &[8.0, 12.0, 16.0], &[24.0, 32.0]) {
        let spacing = depth / n;
        let walls = if irregular {
            WallSampling {
                spacing: 0.63 * spacing,
                jitter: 0.3,
                seed: 7,
                ..WallSampling::open_tank(spacing)
            }
        } else {
            WallSampling::open_tank(spacing)
        };
        let setup = WaterInTank {
            tank: Vec3::new(depth, depth, 1.5 * depth),
            water_lo: Vec3::zeros(),
            water_hi: Vec3::new(depth, depth, depth),
            spacing,
            speed_of_sound: 10.0 * (2.0 * GRAVITY * depth).sqrt(),
            viscosity: 0.1,
            wall_friction: 0.0,
            walls,
            solver: water_solver.clone(),
        };
        let (config, mut state) = setup.build();
        let mut solver = Solver::new(&config, &mut state).context("hydrostatic set-up")?;
        let support = 2.0 * spacing;
        let rho_g = 1000.0 * GRAVITY;
        let (t_end, t_window) = (1.5, 1.0);
        let kernel = solver.water().expect("water").kernel;
        // Probes on a lattice more than one support radius from the walls and the surface; the
        // pressure at a probe is the Shepard (kernel-weighted) average of the particle pressures,
        // as a pressure sensor would read it, averaged over t ∈ [1, 1.5] s. This filters the
        // 2Δx particle-scale mode and the acoustic noise of WCSPH, which the per-particle error
        // (reported too) keeps.
        let m = ((depth - 2.0 * support) / spacing).floor() as usize;
        let probes: Vec<Vec3> = (0..m * m * m)
            .map(|k| {
                Vec3::new((k % m) as f64, ((k / m) % m) as f64, (k / (m * m)) as f64) * spacing
                    + Vec3::repeat(support + 0.5 * spacing)
            })
            .collect();
        let n_water = state.water.len();
        let mut probe_sum = vec![0.0; probes.len()];
        let (mut p_sum, mut z_sum, mut samples, mut escaped) = (vec![0.0; n_water], vec![0.0; n_water], 0usize, 0usize);
        let mut grid = loam_base::NeighborGrid::new(kernel.support_radius());
        let (steps, wall) = simulate(&mut solver, &mut state, t_end, 0.0025, |s, solver| {
            if s.time < t_window - 1e-9 {
                return;
            }
            let p = &solver.fluid_fields().pressure;
            for (i, x) in s.water.position.iter().enumerate() {
                let id = s.water.id[i] as usize;
                p_sum[id] += p[i];
                z_sum[id] += x.z;
            }
            grid.rebuild(&s.water.position);
            for (sum, x) in probe_sum.iter_mut().zip(&probes) {
                *sum += shepard(&grid, p, &kernel, x);
            }
            samples += 1;
            escaped = escaped.max(
                s.water
                    .position
                    .iter()
                    .filter(|x| x.x < 0.0 || x.y < 0.0 || x.z < 0.0 || x.x > depth || x.y > depth)
                    .count(),
            );
        })?;
        let samples_f = samples.max(1) as f64;
        let error = (probes
            .iter()
            .zip(&probe_sum)
            .map(|(x, sum)| (sum / samples_f - rho_g * (depth - x.z)).powi(2))
            .sum::<f64>()
            / probes.len().max(1) as f64)
            .sqrt()
            / (rho_g * depth);
        let (mut sq, mut count) = (0.0, 0usize);
        for (i, x) in state.water.position.iter().enumerate() {
            let id = state.water.id[i] as usize;
            let inside = x.x > support && x.x < depth - support && x.y > support && x.y < depth - support;
            let z = z_sum[id] / samples_f;
            if inside && z > support && z < depth - support {
                sq += (p_sum[id] / samples_f - rho_g * (depth - z)).powi(2);
                count += 1;
            }
        }
        let particle_error = (sq / count.max(1) as f64).sqrt() / (rho_g * depth);
        let particles = state.water.len() + state.boundary.len();
        out.push(Level {
            label: format!("H/dx = {n}"),
            spacing,
            particles,
            steps,
            wall_seconds: wall,
            error,
            details: details(&[
                ("particle_l2_error", particle_error),
                ("probes", probes.len() as f64),
                ("water_particles", state.water.len() as f64),
                ("boundary_particles", state.boundary.len() as f64),
                ("interior_particles", count as f64),
                ("particles_outside_tank", escaped as f64),
            ]),
        });
    }
    let (case, title) = if irregular {
        (
            "hydrostatic_tank_irregular_walls",
            "Hydrostatic tank, walls sampled irregularly (0.63 dx, 30 % jitter)",
        )
    } else {
        ("hydrostatic_tank", "Hydrostatic tank, regular walls")
    };
    let (case, title, companion) = with_solver(case, title, water_solver);
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: "hydrostatic pressure p = ρ g (H − z) (analytic), H the fill depth".into(),
        metric: "L2 error over ρgH of the time-averaged (t ∈ [1, 1.5] s) Shepard-interpolated pressure at probes more than one support radius from walls and surface; particle_l2_error is the same for each particle's own averaged pressure".into(),
        threshold: 0.05,
        threshold_reason: "Adami et al. 2012 recover hydrostatics to about 1 % in the bulk; Akinci-type walls under-predict \
                           near-wall pressure by a few percent (VALIDATION §2.2); 5 % at 16 particles per depth"
            .into(),
        levels: out,
        ..CaseResult::default()
    }
    .finish(3))
}

// ---------------------------------------------------------------------------------------------
// Dam break fronts (quasi-2D slab)

/// The delay `δ` (in the case's dimensionless time, 0 to 0.8 by 0.01) that brings a front
/// `Z(T − δ)` closest to the experiment's, and the mean relative error with it: a diagnostic of
/// how much of the error a later release explains (the experiments' gates take tens of
/// milliseconds to clear the column; loam releases it at once). Reported, not gated.
fn best_release_delay(ts: &[f64], zs: &[f64], t_ref: &[f64], z_ref: &[f64], t_end: f64) -> (f64, f64) {
    (0..=80)
        .map(|k| {
            let delay = 0.01 * k as f64;
            let e: Vec<f64> = t_ref
                .iter()
                .zip(z_ref)
                .filter(|(t, _)| **t > 0.0 && **t <= t_end)
                .map(|(t, z)| interpolate(ts, zs, (t - delay).max(0.0)).map_or(f64::INFINITY, |f| (f - z).abs() / z))
                .collect();
            (delay, e.iter().sum::<f64>() / e.len().max(1) as f64)
        })
        .fold((0.0, f64::INFINITY), |best, c| if c.1 < best.1 { c } else { best })
}

#[derive(Debug, Clone, Copy)]
enum FrontCase {
    MartinMoyce,
    KoshizukaOka,
}

fn dam_break_front(mode: Mode, which: FrontCase, water_solver: &WaterSolver) -> Result<CaseResult> {
    // Column width a, height ratio, tank length (in a), end time T, reference data.
    let (width, height_ratio, tank_len, t_end_dimless, data, case, title, reference_text) = match which {
        FrontCase::MartinMoyce => (
            0.05715,
            2f64.sqrt(),
            10.0,
            5.0,
            reference::MARTIN_MOYCE_A225,
            "dam_break_2d_martin_moyce",
            "Dam break (quasi-2D), surge front vs Martin & Moyce 1952 (n² = 2, a = 2.25 in)",
            "Martin & Moyce 1952 experiment, Fig. 3, n² = 2, a = 2.25 in (tests/data)",
        ),
        FrontCase::KoshizukaOka => (
            0.146,
            2.0,
            4.0,
            3.0,
            reference::KOSHIZUKA_OKA_EXP,
            "dam_break_2d_koshizuka_oka",
            "Dam break (quasi-2D), surge front vs Koshizuka & Oka 1996 (L = 0.146 m, 2L high, tank 4L)",
            "Koshizuka & Oka 1996 experiment (tests/data)",
        ),
    };
    let cols = reference::columns(data);
    let (t_ref, z_ref) = (&cols[0], &cols[1]);
    let time_scale = (2.0 * GRAVITY / width).sqrt(); // T = t √(2g/a)
    let t_end = t_end_dimless / time_scale;
    let mut out = Vec::new();
    let mut curves = vec![Curve {
        label: "experiment".into(),
        x: t_ref.clone(),
        y: z_ref.clone(),
        reference: true,
    }];
    let mut coarser: Option<(Vec<f64>, Vec<f64>)> = None;
    for n in levels(mode, &[10.0, 15.0, 20.0], &[30.0, 40.0]) {
        let spacing = width / n;
        let height = height_ratio * width;
        let thickness = 4.0 * spacing;
        let setup = WaterInTank {
            tank: Vec3::new(tank_len * width, thickness, 1.5 * height),
            water_lo: Vec3::zeros(),
            water_hi: Vec3::new(width, thickness, height),
            spacing,
            speed_of_sound: 20.0 * (GRAVITY * height).sqrt(),
            viscosity: 0.02,
            wall_friction: 0.0,
            walls: WallSampling::open_tank(spacing),
            solver: water_solver.clone(),
        };
        let (config, mut state) = setup.build();
        let mut solver = Solver::new(&config, &mut state).context("dam-break set-up")?;
        let (mut ts, mut zs) = (vec![0.0], vec![1.0]);
        let (steps, wall) = simulate(&mut solver, &mut state, t_end, t_end / 100.0, |s, _| {
            // Front: the largest x reached by water, centre plus half a spacing.
            let front = s.water.position.iter().map(|x| x.x).fold(f64::MIN, f64::max) + 0.5 * spacing;
            ts.push(s.time * time_scale);
            zs.push(front / width);
        })?;
        let errors: Vec<f64> = t_ref
            .iter()
            .zip(z_ref)
            .filter(|(t, _)| **t > 0.0 && **t <= t_end_dimless)
            .filter_map(|(t, z)| interpolate(&ts, &zs, *t).map(|zs| (zs - z).abs() / z))
            .collect();
        let error = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
        let (delay, delayed_error) = best_release_delay(&ts, &zs, t_ref, z_ref, t_end_dimless);
        // The MPS computation of Koshizuka & Oka (same paper) as a numerical cross-check.
        let mps_error = matches!(which, FrontCase::KoshizukaOka).then(|| {
            let mps = reference::columns(reference::KOSHIZUKA_OKA_MPS);
            let e: Vec<f64> = mps[0]
                .iter()
                .zip(&mps[1])
                .filter(|(t, _)| **t > 0.0 && **t <= t_end_dimless)
                .filter_map(|(t, z)| interpolate(&ts, &zs, *t).map(|zs| (zs - z).abs() / z))
                .collect();
            e.iter().sum::<f64>() / e.len().max(1) as f64
        });
        // Self-convergence: how far this level's front moved from the coarser level's, at the
        // experiment's times (it shrinks while the error against the experiment does not).
        let change = coarser.as_ref().map(|(tc, zc)| {
            let e: Vec<f64> = t_ref
                .iter()
                .zip(z_ref)
                .filter(|(t, _)| **t > 0.0 && **t <= t_end_dimless)
                .filter_map(|(t, z)| Some((interpolate(&ts, &zs, *t)? - interpolate(tc, zc, *t)?).abs() / z))
                .collect();
            e.iter().sum::<f64>() / e.len().max(1) as f64
        });
        coarser = Some((ts.clone(), zs.clone()));
        curves.push(Curve {
            label: format!("loam a/dx = {n}"),
            x: ts,
            y: zs,
            reference: false,
        });
        out.push(Level {
            label: format!("a/dx = {n}"),
            spacing,
            particles: state.water.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error,
            details: {
                let mut d = details(&[
                    ("water_particles", state.water.len() as f64),
                    ("reference_points", errors.len() as f64),
                ]);
                if let Some(e) = mps_error {
                    d.insert("mean_rel_error_vs_koshizuka_oka_mps".into(), serde_json::json!(e));
                }
                d.insert("fitted_release_delay_T".into(), serde_json::json!(delay));
                d.insert(
                    "mean_rel_error_with_fitted_delay".into(),
                    serde_json::json!(delayed_error),
                );
                if let Some(c) = change {
                    d.insert("mean_rel_change_from_coarser_level".into(), serde_json::json!(c));
                }
                d
            },
        });
    }
    let (case, title, companion) = with_solver(case, title, water_solver);
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: reference_text.into(),
        metric: format!("mean relative error of the front x/a at the experiment's times 0 < T ≤ {t_end_dimless}"),
        threshold: 0.15,
        threshold_reason: "inviscid particle methods run ahead of these experiments (gate removal, bed friction; \
                           VALIDATION §2.5): Koshizuka & Oka's own MPS computation in the same paper reaches Z = 3 at T = 2.28 where \
                           their experiment needs T = 2.72 (tests/data); 15 % mean over the record at 20 particles per column width"
            .into(),
        levels: out,
        curves: Some(("T = t √(2g/a)".into(), "Z = x_front / a".into(), curves)),
        secondary_error: matches!(which, FrontCase::KoshizukaOka).then(|| "mean_rel_error_vs_koshizuka_oka_mps".to_owned()),
        ..CaseResult::default()
    }
    .finish(3))
}

// ---------------------------------------------------------------------------------------------
// Quasi-2D dam break against a converged SPH reference (TrixiParticles, Δx = H/400)

/// Heights of the centres of the far-wall sensors P1–P4 of [Marrone 2011] over the water
/// height `H` (6, 30, 60 and 160 mm at H = 0.6 m; tests/data/SOURCES.md).
const TRIXI_SENSORS: [f64; 4] = [6.0 / 600.0, 30.0 / 600.0, 60.0 / 600.0, 160.0 / 600.0];

/// Mean of `y` over `|x − at| ≤ half_width` (a moving average that removes the acoustic ringing
/// of a weakly compressible run, period 2H/c ≈ 0.1 in t√(g/H), from a pressure record).
fn moving_mean(x: &[f64], y: &[f64], at: f64, half_width: f64) -> Option<f64> {
    let lo = x.partition_point(|&v| v < at - half_width);
    let hi = x.partition_point(|&v| v <= at + half_width);
    (hi > lo).then(|| y[lo..hi].iter().sum::<f64>() / (hi - lo) as f64)
}

/// The effective kinematic viscosity of the reference run, m²/s: Monaghan's `α h c0 / (2(d+2))`
/// in 2D with its α = 0.01, h = 2Δx = 3 mm, c0 = 48.5 m/s.
const TRIXI_EFFECTIVE_VISCOSITY: f64 = 0.01 * 0.003 * 48.5 / 8.0;

/// The solver of a level: WCSPH keeps loam's α = 0.02 (ν = α ℓ c / 10 → 0 with the spacing);
/// DFSPH gets the reference's effective viscosity in place of its default 1e-3 m²/s, which
/// holds back the thin tongue ahead of the front (measured at H/dx = 10, 15, 20: the mean
/// front error 0.043, 0.038, 0.040 with 1e-3 — no convergence — against 0.038, 0.033, 0.023).
fn with_reference_viscosity(water_solver: &WaterSolver) -> WaterSolver {
    match water_solver {
        WaterSolver::Dfsph(p) => WaterSolver::Dfsph(sph_core::DfsphParams {
            viscosity: TRIXI_EFFECTIVE_VISCOSITY,
            ..p.clone()
        }),
        other => other.clone(),
    }
}

/// The same dam break as TrixiParticles' validation case (H = 0.6 m, column 2H × H against
/// the left wall, tank 5.366H long) as a slab four spacings thick between frictionless walls,
/// against that code's converged run (Δx = H/400, 10–27× finer than these levels). Both
/// solvers converge to the same flow: the front while it crosses the tank (the gated error)
/// and the far-wall pressure after the impact (the secondary error, each with its order).
fn dam_break_trixi(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let height = 0.6;
    let (width, tank_len) = (2.0 * height, 5.366 * height);
    let time_scale = (GRAVITY / height).sqrt(); // T = t √(g/H)
    let rho_g_h = 1000.0 * GRAVITY * height;
    // The front before it reaches the far wall (T ≈ 2.4); the pressures after the impact's
    // peak and before the plunging jet lands (T ≈ 6.4), sensors P2–P4 (P1, 6 mm above the
    // floor, is below the first water particle at every level and is only reported).
    let (front_until, pressure_window, average_half_width) = (2.2, (3.0, 6.0), 0.125);
    let cols = reference::columns(reference::TRIXI_H400);
    let t_ref: Vec<f64> = cols[0].iter().map(|t| t * time_scale).collect();
    // The reference's front is its largest particle centre; its surface is half its spacing on.
    let front_ref: Vec<f64> = cols[1].iter().map(|x| (x + 0.5 * height / 400.0) / height).collect();
    let p_ref: Vec<Vec<f64>> = cols[2..6]
        .iter()
        .map(|p| p.iter().map(|p| p / rho_g_h).collect())
        .collect();
    let mut curves = vec![Curve {
        label: "TrixiParticles H/400".into(),
        x: t_ref.clone(),
        y: front_ref.clone(),
        reference: true,
    }];
    curves.push(Curve {
        label: "TrixiParticles H/400, P4 / (ρgH)".into(),
        x: t_ref.clone(),
        y: p_ref[3].clone(),
        reference: true,
    });
    let t_end = (pressure_window.1 + average_half_width) / time_scale;
    let mut out = Vec::new();
    for n in levels(mode, &[10.0, 15.0, 20.0], &[30.0, 40.0]) {
        let spacing = height / n;
        let thickness = 4.0 * spacing;
        let setup = WaterInTank {
            tank: Vec3::new(tank_len, thickness, 2.0 * height),
            water_lo: Vec3::zeros(),
            water_hi: Vec3::new(width, thickness, height),
            spacing,
            speed_of_sound: 20.0 * (GRAVITY * height).sqrt(),
            viscosity: 0.02,
            wall_friction: 0.0,
            walls: WallSampling::open_tank(spacing),
            solver: with_reference_viscosity(water_solver),
        };
        let (config, mut state) = setup.build();
        let mut solver = Solver::new(&config, &mut state).context("dam-break set-up")?;
        let kernel = solver.water().expect("water").kernel;
        let (mut ts, mut fronts, mut pressures) = (Vec::new(), Vec::new(), vec![Vec::new(); TRIXI_SENSORS.len()]);
        let (steps, wall) = simulate(&mut solver, &mut state, t_end, 0.0025, |s, solver| {
            let front = s.water.position.iter().map(|x| x.x).fold(f64::MIN, f64::max) + 0.5 * spacing;
            ts.push(s.time * time_scale);
            fronts.push(front / height);
            for (k, z) in TRIXI_SENSORS.iter().enumerate() {
                let x = Vec3::new(tank_len - 0.5 * spacing, 0.5 * thickness, z * height);
                pressures[k].push(probe_field(s, &solver.fluid_fields().pressure, &kernel, &x) / rho_g_h);
            }
        })?;
        let front_errors: Vec<f64> = t_ref
            .iter()
            .zip(&front_ref)
            .filter(|(t, _)| **t > 0.0 && **t <= front_until)
            .filter_map(|(t, x)| interpolate(&ts, &fronts, *t).map(|f| (f - x).abs()))
            .collect();
        let error = front_errors.iter().sum::<f64>() / front_errors.len().max(1) as f64;
        let sensor_errors: Vec<f64> = (0..TRIXI_SENSORS.len())
            .map(|k| {
                let e: Vec<f64> = t_ref
                    .iter()
                    .filter(|t| **t >= pressure_window.0 && **t <= pressure_window.1)
                    .filter_map(|t| {
                        let ours = moving_mean(&ts, &pressures[k], *t, average_half_width)?;
                        let theirs = moving_mean(&t_ref, &p_ref[k], *t, average_half_width)?;
                        Some((ours - theirs).abs())
                    })
                    .collect();
                e.iter().sum::<f64>() / e.len().max(1) as f64
            })
            .collect();
        let pressure_error = sensor_errors[1..].iter().sum::<f64>() / (sensor_errors.len() - 1) as f64;
        curves.push(Curve {
            label: format!("loam H/dx = {n}"),
            x: ts.clone(),
            y: fronts,
            reference: false,
        });
        curves.push(Curve {
            label: format!("loam H/dx = {n}, P4 / (ρgH)"),
            x: ts,
            y: pressures[3].clone(),
            reference: false,
        });
        let mut d = details(&[
            ("water_particles", state.water.len() as f64),
            ("front_samples", front_errors.len() as f64),
            ("pressure_error_P2_P4", pressure_error),
        ]);
        for (k, e) in sensor_errors.iter().enumerate() {
            d.insert(format!("pressure_error_P{}", k + 1), serde_json::json!(e));
        }
        out.push(Level {
            label: format!("H/dx = {n}"),
            spacing,
            particles: state.water.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error,
            details: d,
        });
    }
    let (case, title, companion) = with_solver(
        "dam_break_2d_trixi_h400",
        "Dam break (quasi-2D, H = 0.6 m, column 2H), front and far-wall pressure vs TrixiParticles' converged WCSPH (Δx = H/400)",
        water_solver,
    );
    let mut result = CaseResult {
        case,
        title,
        companion,
        reference: "TrixiParticles.jl's own WCSPH run of Marrone et al. 2011's dam break at Δx = H/400 (numerical, \
                    an independent code; tests/data)"
            .into(),
        metric: format!(
            "mean |x_front − x_ref| / H at the reference's samples 0 < t√(g/H) ≤ {front_until} (front: the largest x of \
             the water plus half a spacing, as the reference's); pressure_error_P2_P4: mean over P2–P4 and \
             {} ≤ t√(g/H) ≤ {} of |p̄ − p̄_ref| / (ρgH), p̄ the mean over ±{average_half_width} in t√(g/H)",
            pressure_window.0, pressure_window.1
        ),
        threshold: 0.05,
        threshold_reason: "the front converges to the reference's until the tongue ahead of it thins below two spacings \
                           (T ≈ 1.4 at H/dx = 20); from then on the tip trails a run 20× finer by up to 0.1H, and a slab four \
                           spacings thick between frictionless walls adds its own lag (eight spacings: 0.021 instead of 0.031 \
                           at H/dx = 10, VALIDATION §2.8); 5 % of H mean over the crossing at 20 particles per H, and a positive observed order"
            .into(),
        levels: out,
        curves: Some(("T = t √(g/H)".into(), "x_front / H; p / (ρgH) at P4".into(), curves)),
        secondary_error: Some("pressure_error_P2_P4".into()),
        ..CaseResult::default()
    }
    .finish(3);
    // Against a converged reference the front must also converge: a positive observed order.
    result.passed &= result.observed_order.is_some_and(|o| o > 0.0);
    Ok(result)
}

// ---------------------------------------------------------------------------------------------
// 3D dam break, [Lobovsky 2014]

/// Shepard-interpolated value of a water field at `x` (0 where no water is near).
fn probe_field(state: &State, field: &[f64], kernel: &CubicSpline, x: &Vec3) -> f64 {
    let (mut pw, mut w) = (0.0, 0.0);
    for (i, xj) in state.water.position.iter().enumerate() {
        let r = (x - xj).norm();
        if r < kernel.support_radius() {
            let wk = kernel.value(r);
            pw += field[i] * wk;
            w += wk;
        }
    }
    if w > 0.0 { pw / w } else { 0.0 }
}

/// Shepard-interpolated pressure at `x` from the particles binned in `grid` (0 where no water is near).
pub(crate) fn shepard(grid: &loam_base::NeighborGrid, pressure: &[f64], kernel: &CubicSpline, x: &Vec3) -> f64 {
    let (mut pw, mut w) = (0.0, 0.0);
    grid.for_each_neighbor(x, kernel.support_radius(), |j, _, r2| {
        let wk = kernel.value(r2.sqrt());
        pw += pressure[j as usize] * wk;
        w += wk;
    });
    if w > 0.0 { pw / w } else { 0.0 }
}

/// First time the series reaches `level` (linear interpolation).
fn arrival(t: &[f64], p: &[f64], level: f64) -> Option<f64> {
    (1..t.len()).find(|&k| p[k] >= level).map(|k| {
        let (t0, t1, p0, p1) = (t[k - 1], t[k], p[k - 1], p[k]);
        if p1 > p0 {
            t0 + (t1 - t0) * (level - p0) / (p1 - p0)
        } else {
            t1
        }
    })
}

fn window_mean(t: &[f64], p: &[f64], lo: f64, hi: f64) -> f64 {
    let v: Vec<f64> = t
        .iter()
        .zip(p)
        .filter(|(t, _)| **t >= lo && **t <= hi)
        .map(|(_, p)| *p)
        .collect();
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn lobovsky(mode: Mode, water_solver: &WaterSolver) -> Result<CaseResult> {
    let height = 0.3;
    let time_scale = (GRAVITY / height).sqrt();
    let (t_end_dimless, arrival_level, window) = (5.5, 0.2, (3.3, 5.5));
    let sensors = [(0.03, reference::LOBOVSKY_Z30), (0.08, reference::LOBOVSKY_Z80)];
    let refs: Vec<(f64, f64)> = sensors
        .iter()
        .map(|(_, csv)| {
            let c = reference::columns(csv);
            (
                arrival(&c[0], &c[1], arrival_level).expect("reference reaches the level"),
                window_mean(&c[0], &c[1], window.0, window.1),
            )
        })
        .collect();
    let mut curves: Vec<Curve> = sensors
        .iter()
        .map(|(z, csv)| {
            let c = reference::columns(csv);
            Curve {
                label: format!("experiment z = {} mm", z * 1000.0),
                x: c[0].clone(),
                y: c[1].clone(),
                reference: true,
            }
        })
        .collect();
    let mut out = Vec::new();
    for n in levels(mode, &[8.0, 12.0, 16.0], &[24.0, 32.0]) {
        let spacing = height / n;
        let setup = WaterInTank {
            solver: water_solver.clone(),
            ..setups::lobovsky_dam_break(spacing)
        };
        let (config, mut state) = setup.build();
        let mut solver = Solver::new(&config, &mut state).context("Lobovsky set-up")?;
        let kernel = solver.water().expect("water").kernel;
        let mut series = vec![(Vec::new(), Vec::new()); sensors.len()];
        let (steps, wall) = simulate(
            &mut solver,
            &mut state,
            t_end_dimless / time_scale,
            0.004,
            |s, solver| {
                for (k, (z, _)) in sensors.iter().enumerate() {
                    let x = Vec3::new(setup.tank.x, 0.5 * setup.tank.y, *z);
                    let p = probe_field(s, &solver.fluid_fields().pressure, &kernel, &x);
                    series[k].0.push(s.time * time_scale);
                    series[k].1.push(p / (1000.0 * GRAVITY * height));
                }
            },
        )?;
        let mut errs = Vec::new();
        let mut det = Vec::new();
        for (k, (z, _)) in sensors.iter().enumerate() {
            let (t, p) = &series[k];
            let ta = arrival(t, p, arrival_level).unwrap_or(f64::INFINITY);
            let mean = window_mean(t, p, window.0, window.1);
            let (ea, em) = ((ta - refs[k].0).abs() / refs[k].0, (mean - refs[k].1).abs() / refs[k].1);
            errs.push(ea.max(em));
            det.push((format!("z{}mm_arrival", z * 1000.0), ta));
            det.push((format!("z{}mm_plateau", z * 1000.0), mean));
            curves.push(Curve {
                label: format!("loam H/dx = {n}, z = {} mm", z * 1000.0),
                x: t.clone(),
                y: p.clone(),
                reference: false,
            });
        }
        let mut d = serde_json::Map::new();
        for (k, v) in det {
            d.insert(k, serde_json::json!(v));
        }
        d.insert("water_particles".into(), serde_json::json!(state.water.len()));
        out.push(Level {
            label: format!("H/dx = {n}"),
            spacing,
            particles: state.water.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            // Gate on the z = 80 mm sensor; z = 30 mm is 1.6 spacings above the floor at
            // H/dx = 16 and is reported, not gated.
            error: errs[1],
            details: d,
        });
    }
    let (case, title, companion) = with_solver(
        "dam_break_3d_lobovsky",
        "3D dam break, far-wall pressure vs Lobovsky et al. 2014 (H = 300 mm)",
        water_solver,
    );
    Ok(CaseResult {
        case,
        title,
        companion,
        reference: format!(
            "Lobovsky et al. 2014 experiment, sensors z = 30 and 80 mm (tests/data); reference arrival t√(g/H) = {:.3}, {:.3}; plateau p/ρgH = {:.3}, {:.3}",
            refs[0].0, refs[1].0, refs[0].1, refs[1].1
        ),
        metric: format!(
            "sensor z = 80 mm: max(relative error of the arrival time at p/ρgH = {arrival_level}, relative error of the mean p/ρgH over t√(g/H) ∈ [{}, {}]); \
             the sensor reads the Shepard (kernel-weighted) average of the particle pressures at the wall point; z = 30 mm is reported in the details, \
             not gated (1.6 spacings above the floor at H/dx = 16)",
            window.0, window.1
        ),
        threshold: 0.25,
        threshold_reason: "impact peaks scatter strongly between repeats (Lobovsky ran ~100); VOF and SPH codes gate arrival and \
                           impact pressure at 20 % on the SPHERIC/Kleefsman case (VALIDATION §2.6); 25 % at 16 particles per column height"
            .into(),
        levels: out,
        curves: Some(("t √(g/H)".into(), "p / (ρ g H)".into(), curves)),
        ..CaseResult::default()
    }
    .finish(3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_front_released_later_is_found_with_its_delay() {
        // An "experiment" that is the front Z = 1 + T² started 0.3 later.
        let ts: Vec<f64> = (0..=300).map(|k| 0.01 * k as f64).collect();
        let zs: Vec<f64> = ts.iter().map(|t| 1.0 + t * t).collect();
        let t_ref: Vec<f64> = (1..=10).map(|k| 0.3 * k as f64).collect();
        let z_ref: Vec<f64> = t_ref.iter().map(|t| 1.0 + (t - 0.3f64).max(0.0).powi(2)).collect();
        let (delay, error) = best_release_delay(&ts, &zs, &t_ref, &z_ref, 3.0);
        assert!((delay - 0.3).abs() < 1e-9, "delay {delay}");
        assert!(error < 1e-4, "error {error}");
    }

    #[test]
    fn moving_mean_removes_a_fast_oscillation() {
        let x: Vec<f64> = (0..=1000).map(|k| 0.001 * k as f64).collect();
        let y: Vec<f64> = x
            .iter()
            .map(|t| 2.0 + (2.0 * std::f64::consts::PI * t / 0.05).sin())
            .collect();
        // ±0.05 spans two whole periods.
        let m = moving_mean(&x, &y, 0.5, 0.05).unwrap();
        assert!((m - 2.0).abs() < 0.03, "{m}");
        assert_eq!(moving_mean(&x, &y, 5.0, 0.05), None);
    }
}
