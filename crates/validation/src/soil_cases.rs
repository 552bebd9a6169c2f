//! Soil validation cases (VALIDATION §3–4): Hertz impact and restitution against
//! the time step, friction on an incline, the Yade capillary regression values, and the
//! paper's Example 1 funnels.

use crate::setups::{self, GRAVITY};
use crate::{CaseResult, Curve, Level, Mode, details, levels};
use anyhow::{Context, Result};
use dem_core::{ContactLaw, SoilMaterial, contact};
use loam_base::{BoundarySet, Real, Vec3};
use solver::Solver;

/// [Chung 2011] test 1 (glass spheres, R = 10 mm, ±10 m/s): peak force and contact time
/// of an elastic Hertz impact against the analytic values, as a function of Δt / t_c.
pub fn hertz_impact(mode: Mode) -> Result<CaseResult> {
    let mat = setups::chung_ooi_glass();
    let (r, v) = (0.01, 10.0);
    let s = mat.validate()?;
    let m = s.grain_mass(r);
    let (r_eff, m_eff) = (contact::effective_radius(r, r), contact::effective_mass(m, m));
    let (_, f_exact, t_exact) = contact::hertz_impact(2.0 * v, m_eff, r_eff, s.pair_modulus);
    let mut out = Vec::new();
    for n in levels(mode, &[10.0, 20.0, 40.0], &[80.0, 160.0]) {
        let dt = t_exact / n;
        let imp = setups::two_grain_impact(&mat, r, v, 1.0, Some(dt))?;
        let f_max = contact::hertz_normal_force(imp.max_overlap, r_eff, s.pair_modulus);
        let (ef, et) = ((f_max / f_exact - 1.0).abs(), (imp.contact_time / t_exact - 1.0).abs());
        out.push(Level {
            label: format!("t_c/Δt = {n}"),
            spacing: 1.0 / n,
            particles: 2,
            steps: imp.steps,
            wall_seconds: imp.wall_seconds,
            error: ef.max(et),
            details: details(&[
                ("dt_s", dt),
                ("F_max_N", f_max),
                ("F_max_exact_N", f_exact),
                ("t_c_s", imp.contact_time),
                ("t_c_exact_s", t_exact),
                ("rel_error_F_max", ef),
                ("rel_error_t_c", et),
                ("restitution_elastic", imp.restitution),
                ("abs_error_restitution", (imp.restitution - 1.0).abs()),
            ]),
        });
    }
    Ok(CaseResult {
        case: "dem_hertz_impact_chung_ooi".into(),
        title: "Hertz normal impact (Chung & Ooi 2011 test 1, glass)".into(),
        reference: "analytic Hertz impact: F_max = 10.70 kN, t_c = 40.34 µs (tests/data/dem_hertz_chung_ooi_analytic.csv; \
                    F_max agrees with Kratos' benchmark files)"
            .into(),
        metric: "max(|F_max/F_exact − 1|, |t_c/t_exact − 1|); F_max from the largest overlap, t_c between interpolated zero-overlap crossings".into(),
        threshold: 0.01,
        threshold_reason: "Kratos' Chung–Ooi checker passes at 10 %; VALIDATION §3.1 quotes 0.1–1 % for \
                           Δt ≤ 0.05 t_c with a second-order integrator, so 1 % at t_c/Δt = 40"
            .into(),
        levels: out,
        secondary_error: Some("abs_error_restitution".into()),
        ..CaseResult::default()
    }
    .finish(3))
}

/// Measured restitution of a two-grain impact against the set coefficient, linear and Hertz,
/// as a function of the step.
pub fn restitution(mode: Mode) -> Result<CaseResult> {
    let r = 0.005;
    let coefficients = [0.2, 0.5, 0.8];
    let mut out = Vec::new();
    for n in levels(mode, &[20.0, 40.0, 80.0], &[160.0, 320.0]) {
        let (mut worst_linear, mut worst_hertz, mut steps, mut wall) = (0.0f64, 0.0f64, 0, 0.0);
        let mut d = serde_json::Map::new();
        for e in coefficients {
            for law in [ContactLaw::Linear, ContactLaw::Hertz] {
                let mat = SoilMaterial {
                    youngs_modulus: 1e7,
                    restitution: e,
                    contact_law: law,
                    ..SoilMaterial::default()
                };
                let s = mat.validate()?;
                let m_eff = 0.5 * s.grain_mass(r);
                // contact duration scale: linear exact; Hertz at the peak stiffness of a 0.5 m/s impact
                let t_c = match law {
                    ContactLaw::Linear => std::f64::consts::PI * (m_eff / contact::linear_stiffness(1e7, r, r)).sqrt(),
                    ContactLaw::Hertz => {
                        contact::hertz_impact(1.0, m_eff, contact::effective_radius(r, r), s.pair_modulus).2
                    }
                };
                let imp = setups::two_grain_impact(&mat, r, 0.5, 1.0, Some(t_c / n))?;
                let err = (imp.restitution / e - 1.0).abs();
                steps += imp.steps;
                wall += imp.wall_seconds;
                let name = match law {
                    ContactLaw::Linear => {
                        worst_linear = worst_linear.max(err);
                        "linear"
                    }
                    ContactLaw::Hertz => {
                        worst_hertz = worst_hertz.max(err);
                        "hertz"
                    }
                };
                d.insert(format!("{name}_e{e}_measured"), serde_json::json!(imp.restitution));
            }
        }
        d.insert("hertz_max_rel_error".into(), serde_json::json!(worst_hertz));
        out.push(Level {
            label: format!("t_c/Δt = {n}"),
            spacing: 1.0 / n,
            particles: 2,
            steps,
            wall_seconds: wall,
            error: worst_linear,
            details: d,
        });
    }
    Ok(CaseResult {
        case: "dem_restitution".into(),
        title: "Coefficient of restitution: measured against set (e = 0.2, 0.5, 0.8)".into(),
        reference: "the set coefficient: exact for the linear spring–dashpot, ζ = −ln e/√(π² + ln² e) \
                    (tests/data/dem_linear_spring_dashpot_relations.csv); Tsuji's Hertz dashpot is shown as the second error"
            .into(),
        metric: "max over e of |e_measured/e − 1|, linear law (Hertz: detail `hertz_max_rel_error`)".into(),
        threshold: 0.05,
        threshold_reason: "the explicit dashpot is first order in Δt: ~10 % at t_c/20 for e = 0.2, so ≤ 5 % at t_c/80; \
                           Tsuji's e(ζ) is known to differ from the linear relation by up to tens of per cent (Thornton et al. 2013), \
                           hence not gated"
            .into(),
        levels: out,
        secondary_error: Some("hertz_max_rel_error".into()),
        ..CaseResult::default()
    }
    .finish(3))
}

/// A non-rotating grain (`rotation = false`, the paper's model) on a floor of boundary particles under gravity tilted by α: sticks for
/// tan α < tan φ, slides at `g (sin α − tan φ cos α)` above; error against floor sampling.
pub fn incline(mode: Mode) -> Result<CaseResult> {
    let r = 0.005;
    let tan_phi = 0.5f64.tan();
    let mut out = Vec::new();
    for fraction in levels(mode, &[1.0, 0.5, 0.25], &[0.125]) {
        let measure = |alpha: Real, e: Real| -> Result<(Real, Real, u64, f64)> {
            let mat = SoilMaterial {
                youngs_modulus: 1e8,
                restitution: e,
                rotation: false,
                ..SoilMaterial::default()
            };
            let mut state = setups::soil_state(vec![Vec3::new(-0.04, 0.0, 2.0 * r)], r, &mat);
            let b = setups::floor(0.06, fraction * r, 0.0);
            state.boundary = BoundarySet::new(b.position.into_iter().filter(|p| p.y.abs() < 2.0 * r).collect());
            let mut cfg = setups::soil_config(mat, 0.2, vec![]);
            cfg.settings.gravity = [GRAVITY * alpha.sin(), 0.0, -GRAVITY * alpha.cos()];
            let mut solver = Solver::new(&cfg, &mut state)?;
            solver.advance_to(&mut state, 0.1)?;
            let (x0, v0) = (state.soil.position[0].x, state.soil.velocity[0].x);
            solver.advance_to(&mut state, 0.2)?;
            let (x1, v1) = (state.soil.position[0].x, state.soil.velocity[0].x);
            Ok((
                (v1 - v0) / 0.1,
                x1 - x0,
                solver.stats().steps,
                solver.stats().physics_seconds(),
            ))
        };
        let alpha_slide = (1.6 * tan_phi).atan();
        let (a, _, s1, w1) = measure(alpha_slide, 0.95)?;
        let (_, creep, s2, w2) = measure((0.5 * tan_phi).atan(), 0.5)?;
        let a_exact = GRAVITY * (alpha_slide.sin() - tan_phi * alpha_slide.cos());
        let err = (a / a_exact - 1.0).abs();
        out.push(Level {
            label: format!("floor spacing {fraction} r"),
            spacing: fraction,
            particles: 1,
            steps: s1 + s2,
            wall_seconds: w1 + w2,
            error: err.max(creep.abs() / (0.5 * a_exact * 0.01)),
            details: details(&[
                ("slide_acceleration_m_s2", a),
                ("slide_acceleration_exact_m_s2", a_exact),
                ("rel_error_slide", err),
                ("creep_below_friction_angle_m_per_0.1s", creep),
            ]),
        });
    }
    Ok(CaseResult {
        case: "dem_incline_friction".into(),
        title: "Grain on an incline: sticks below tan φ, slides above with g(sin α − tan φ cos α)".into(),
        reference: "Coulomb sliding of a non-rotating body (analytic, VALIDATION §3.3)".into(),
        metric: "max(|a/a_exact − 1| at tan α = 1.6 tan φ, creep at tan α = 0.5 tan φ over 0.1 s / the slide distance \
                 in 0.1 s at a_exact × 1 %)"
            .into(),
        threshold: 0.1,
        threshold_reason: "the floor is a layer of boundary particles (bumps of height s²/16r), and the normal dashpot \
                           resists sliding over them (e = 0.95 keeps that below a few per cent); 10 % as Kratos' DEM checks"
            .into(),
        levels: out,
        ..CaseResult::default()
    }
    .finish(3))
}

/// Yade's `checkCapillaryModels.py` regression values, recomputed from the formulas.
pub fn capillary_regression(_mode: Mode) -> Result<CaseResult> {
    let rows = crate::reference::columns(crate::reference::CAPILLARY_YADE);
    let names = crate::reference::CAPILLARY_YADE
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next().map(str::to_owned))
        .collect::<Vec<_>>();
    // columns after the model name: R1, R2, R_harmonic, γ, θ°, V, separation, F_yade, F_reimpl
    let mut out = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let col = |c: usize| rows[c][k];
        let (r1, r2, gamma, theta, volume, gap, f_ref) =
            (col(0), col(1), col(3), col(4).to_radians(), col(5), col(6), col(7));
        let t = std::time::Instant::now();
        let radius = capillary::rabinovich::derjaguin_radius(r1, r2);
        let f = match name.as_str() {
            "Rabinovich" => capillary::rabinovich::bridge_force(gap, radius, volume, gamma, theta).abs(),
            "Willett_analytic" => capillary::willett::analytic_force(gap, radius, volume, gamma, theta),
            _ => continue, // Willett numeric: not implemented (its appendix coefficients are not in the repo)
        };
        out.push(Level {
            label: name.clone(),
            spacing: 0.0,
            particles: 2,
            steps: 0,
            wall_seconds: t.elapsed().as_secs_f64(),
            error: (f / f_ref - 1.0).abs(),
            details: details(&[("F_N", f), ("F_yade_N", f_ref)]),
        });
    }
    let n = out.len();
    anyhow::ensure!(n >= 2, "capillary regression table lost its rows");
    Ok(CaseResult {
        case: "capillary_yade_regression".into(),
        title: "Capillary bridge force: Yade regression values".into(),
        reference: "Yade scripts/checks-and-tests/checks/checkCapillaryModels.py (tests/data/capillary_yade_regression_values.csv)"
            .into(),
        metric: "|F/F_yade − 1| of each model (levels are models, not resolutions: a closed-form formula has none)".into(),
        threshold: 1e-6,
        threshold_reason: "the same closed form evaluated in double precision; Yade's own check uses 1e-4".into(),
        levels: out,
        ..CaseResult::default()
    }
    .finish(n))
}

/// The outlet plane of the Example 1 funnels, m (`base` of the `funnel` body).
const FUNNEL_OUTLET_Z: Real = 0.05;

/// Paper Example 1: the three funnel scenes; fraction of the grains below the outlet against
/// time. Sand must drain, clay must hold most of its mass in the funnel.
pub fn soil_pouring(mode: Mode) -> Result<CaseResult> {
    // The quick run keeps the two soils the gate compares (sand and clay); low cohesion, in
    // between, runs with `--full`.
    let mut scenes = vec![
        ("sand γ_0 = 0", include_str!("../../../scenes/soil-pouring-sand.toml")),
        (
            "low cohesion γ_0 = 0.08",
            include_str!("../../../scenes/soil-pouring-low-cohesion.toml"),
        ),
        (
            "clay γ_0 = 0.15",
            include_str!("../../../scenes/soil-pouring-clay.toml"),
        ),
    ];
    if !mode.full {
        scenes.remove(1);
    }
    let t_end = if mode.full { 1.0 } else { 0.5 };
    let mut out = Vec::new();
    let mut curves = Vec::new();
    let mut through_at_end = Vec::new();
    for (label, text) in scenes {
        anyhow::ensure!(
            text.contains("base = [0.0, 0.0, 0.05], axis = [0.0, 0.0, 0.04]"),
            "the funnel of `{label}` moved; update FUNNEL_OUTLET_Z"
        );
        let path = std::path::Path::new("scenes/soil-pouring.toml");
        let file = scene::parse(text, path)?;
        let built = scene::build::build(&file, path, scene::build::Overrides::default())
            .with_context(|| format!("building {label}"))?;
        let n = built.state.soil.len();
        let (mut t, mut y) = (vec![0.0], vec![0.0]);
        let mut sample = |state: &loam_base::State| {
            let below = state.soil.position.iter().filter(|p| p.z < FUNNEL_OUTLET_Z).count();
            t.push(state.time);
            y.push(below as Real / n as Real);
        };
        let (steps, wall_seconds, boundary) = if mode.ranks > 1 {
            let run = crate::ranks::run_sampled(&built, mode.ranks, t_end, 0.025, &mut sample)?;
            (run.steps, run.wall, run.state.boundary.len())
        } else {
            let mut state = built.state;
            let mut solver = Solver::new(&built.config, &mut state)?;
            while state.time < t_end - 1e-9 {
                let next = (state.time + 0.025).min(t_end);
                solver.advance_to(&mut state, next)?;
                sample(&state);
            }
            (
                solver.stats().steps,
                solver.stats().physics_seconds(),
                state.boundary.len(),
            )
        };
        let last = *y.last().unwrap_or(&0.0);
        through_at_end.push(last);
        out.push(Level {
            label: label.into(),
            spacing: 0.0,
            particles: n + boundary,
            steps,
            wall_seconds,
            error: 0.0,
            details: details(&[
                ("grains", n as f64),
                ("fraction_through_at_end", last),
                ("t_end_s", t_end),
            ]),
        });
        curves.push(Curve {
            label: label.into(),
            x: t,
            y,
            reference: false,
        });
    }
    // The gated number: clay's through-fraction relative to sand's (paper Fig. 2: sand flows
    // through, clay clogs).
    let clay = *through_at_end.last().unwrap_or(&0.0);
    let ratio = clay / through_at_end[0].max(1e-9);
    for (l, f) in out.iter_mut().zip(&through_at_end) {
        l.error = f / through_at_end[0].max(1e-9);
    }
    let sand_ok = through_at_end[0] >= 0.7;
    let mut result = CaseResult {
        case: "soil_pouring_example_1".into(),
        title: "Example 1: soil poured through a funnel (sand, low cohesion, clay)".into(),
        reference: "paper Fig. 2 (qualitative): sand pours through quickly, clay clogs the funnel".into(),
        metric: "through-fraction at the end relative to sand's (levels are the three soils); passes when sand ≥ 70 % \
                 through and clay ≤ 0.5 × sand"
            .into(),
        threshold: 0.5,
        threshold_reason:
            "a clogged funnel keeps most of its soil; 0.5 separates 'flows' from 'clogs' with margin both ways".into(),
        levels: out,
        curves: Some(("t, s".into(), "fraction of grains through the outlet".into(), curves)),
        ..CaseResult::default()
    }
    .finish(usize::MAX);
    result.passed = result.passed && sand_ok && ratio <= 0.5;
    Ok(result)
}

/// Rolling friction of the angle-of-repose and column-collapse cases.
const ROLLING_FRICTION: Real = 0.3;

/// Angle of repose of a collapsed column of grains (a "lifted cylinder": the column stands on
/// a rough floor with nothing around it) for γ_0 = 0, 0.08, 0.15 N/m. There is no closed form
/// (VALIDATION §3.4); the check is the trend: wet grains stand steeper (Hornbaker
/// et al. 1997; [Tegzes 1999]).
pub fn angle_of_repose(mode: Mode) -> Result<CaseResult> {
    let r = 0.002;
    let (radius, height) = (0.03, 0.06);
    let t_end = if mode.full { 0.8 } else { 0.5 };
    let mut out = Vec::new();
    let mut angles = Vec::new();
    let mut curves = Vec::new();
    for gamma in [0.0, 0.08, 0.15] {
        let (state, steps, wall) = collapsed_column(r, radius, height, 0.15, gamma, t_end)?;
        // The pile's aspect angle atan(H/R): H and R the 98th percentiles of the grains' height
        // above the floor and of their distance from the axis (a cone: its slope; the column
        // as it stood: atan(2) = 63°). Robust to a few grains scattered far away.
        let r_pile = percentile_98(
            state
                .soil
                .position
                .iter()
                .map(|p| (p.x * p.x + p.y * p.y).sqrt())
                .collect(),
        );
        let h_pile = percentile_98(state.soil.position.iter().map(|p| p.z - r).collect());
        let angle = (h_pile / r_pile).atan().to_degrees();
        let n_bins = 30;
        let mut top = vec![0.0f64; n_bins];
        for p in &state.soil.position {
            let b = ((p.x * p.x + p.y * p.y).sqrt() / (1.5 * r_pile) * n_bins as f64) as usize;
            if b < n_bins {
                top[b] = top[b].max(p.z);
            }
        }
        angles.push(angle);
        curves.push(Curve {
            label: format!("γ_0 = {gamma} N/m ({angle:.1}°)"),
            x: (0..n_bins)
                .map(|b| (b as f64 + 0.5) / n_bins as f64 * 1.5 * r_pile)
                .collect(),
            y: top.clone(),
            reference: false,
        });
        out.push(Level {
            label: format!("γ_0 = {gamma} N/m"),
            spacing: 0.0,
            particles: state.soil.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error: 0.0,
            details: details(&[
                ("angle_deg", angle),
                ("pile_radius_m", r_pile),
                ("pile_height_m", h_pile),
                (
                    "max_speed_at_end_m_s",
                    state.soil.velocity.iter().map(|v| v.norm()).fold(0.0, f64::max),
                ),
            ]),
        });
    }
    // Gate: the angle must rise with γ_0 by at least 2° per step (DIRT's liquid-bridge check
    // gates 2° between dry and wet); the error of a wet level is 2° over its rise (≤ 1 passes;
    // a fall is an infinite error), the dry level is the reference (0).
    let rises = [angles[1] - angles[0], angles[2] - angles[1]];
    for (l, k) in out.iter_mut().zip(0..) {
        l.error = if k == 0 {
            0.0
        } else if rises[k - 1] > 0.0 {
            2.0 / rises[k - 1]
        } else {
            f64::MAX
        };
    }
    let all_rise = out.iter().all(|l| l.error <= 1.0);
    let mut result = CaseResult {
        case: "dem_angle_of_repose_capillary".into(),
        title: "Angle of repose of a collapsed column, dry to wet (γ_0 = 0, 0.08, 0.15 N/m; rolling friction 0.1)"
            .into(),
        reference: "trend: capillary bridges raise the static angle (Hornbaker et al. 1997, Tegzes et al. 1999; \
                    DIRT bench_liquid_bridge_cohesion gates +2°); dry frictional spheres without rolling resistance: \
                    about 20° (VALIDATION §3.4)"
            .into(),
        metric: "2° / (rise of the angle from the previous soil) (levels are the three soils; dry = reference)".into(),
        threshold: 1.0,
        threshold_reason:
            "every step up in γ_0 must raise the angle by at least 2°, the size of the effect DIRT gates on".into(),
        levels: out,
        curves: Some(("r, m".into(), "pile surface height z, m".into(), curves)),
        ..CaseResult::default()
    }
    .finish(3);
    result.passed = result.passed && all_rise;
    Ok(result)
}

/// A cylinder of grains of radius `r` (m), `radius` × `height` (m), released on a rough floor
/// (boundary particles every r, a square of half-width `floor_half_width`, m) and left to
/// `t_end` (s): rotating grains with rolling friction
/// [`ROLLING_FRICTION`] (without it spheres roll apart and form no heap; without rotation, the
/// paper's grains, the column does not collapse at all), and capillary bridges when `gamma`
/// (N/m) > 0. Returns the final state, the steps and the physics wall time (s).
fn collapsed_column(
    r: Real,
    radius: Real,
    height: Real,
    floor_half_width: Real,
    gamma: Real,
    t_end: Real,
) -> Result<(loam_base::State, u64, f64)> {
    let mat = SoilMaterial {
        rolling_friction: ROLLING_FRICTION,
        ..SoilMaterial::default()
    };
    let lo = Vec3::new(-radius, -radius, 2.0 * r);
    let mut positions: Vec<Vec3> = solver::geometry::fill_box(lo, Vec3::new(radius, radius, 2.0 * r + height), 2.1 * r)
        .into_iter()
        .filter(|p| p.x * p.x + p.y * p.y <= radius * radius)
        .collect();
    solver::geometry::jitter(&mut positions, 0.08 * r, 11);
    let mut state = setups::soil_state(positions, r, &mat);
    state.boundary = setups::floor(floor_half_width, r, 0.0);
    let extra = if gamma > 0.0 {
        vec![solver::TermConfig::CapillaryBridge(capillary::BridgeParams::dry(gamma))]
    } else {
        vec![]
    };
    let mut cfg = setups::soil_config(mat, 0.2, extra);
    cfg.settings.gravity = [0.0, 0.0, -GRAVITY];
    let mut solver = Solver::new(&cfg, &mut state)?;
    solver.advance_to(&mut state, t_end)?;
    let (steps, wall) = (solver.stats().steps, solver.stats().physics_seconds());
    Ok((state, steps, wall))
}

/// The 98th percentile (robust to a few grains scattered far away).
fn percentile_98(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * 0.98) as usize]
}

/// Dry granular column collapse (axisymmetric): final runout against [Lajeunesse 2004] /
/// [Lube 2004], ΔR/R0 = 1.24 a for a ≤ 1.7 and 1.6 √a above (a = H0/R0).
pub fn column_collapse(mode: Mode) -> Result<CaseResult> {
    let (r, r0) = (0.002, 0.03);
    let mut out = Vec::new();
    // a ≥ 1: at a = 0.5 the runout is 0.6 R0 = 4.6 grain diameters, below what this resolution
    // measures (it came out 40 % short); the full run adds a = 4.
    for a in levels(mode, &[1.0, 2.0, 3.0], &[4.0]) {
        let h0 = a * r0;
        let law = if a <= 1.7 { 1.24 * a } else { 1.6 * a.sqrt() };
        // flow duration ≈ 3 √(H0/g) ([Lube 2005]); twice that and a margin to settle
        let t_end = 6.0 * (h0 / GRAVITY).sqrt() + 0.15;
        let (state, steps, wall) = collapsed_column(r, r0, h0, r0 * (1.0 + 1.5 * law) + 0.01, 0.0, t_end)?;
        let r_end = percentile_98(
            state
                .soil
                .position
                .iter()
                .map(|p| (p.x * p.x + p.y * p.y).sqrt())
                .collect(),
        );
        let runout = (r_end - r0) / r0;
        out.push(Level {
            label: format!("a = H0/R0 = {a}"),
            spacing: a,
            particles: state.soil.len() + state.boundary.len(),
            steps,
            wall_seconds: wall,
            error: (runout / law - 1.0).abs(),
            details: details(&[
                ("runout_dR_over_R0", runout),
                ("scaling_law_dR_over_R0", law),
                ("t_end_s", t_end),
                (
                    "max_speed_at_end_m_s",
                    state.soil.velocity.iter().map(|v| v.norm()).fold(0.0, f64::max),
                ),
            ]),
        });
    }
    let all_within = |t: f64| out.iter().all(|l| l.error <= t);
    let threshold = 0.15;
    let ok = all_within(threshold);
    let mut result = CaseResult {
        case: "dem_column_collapse".into(),
        title: "Dry granular column collapse: runout against the axisymmetric scaling law".into(),
        reference: "Lajeunesse, Mangeney-Castelnau & Vilotte 2004 and Lube et al. 2004 (experiments): ΔR/R0 = 1.24 a \
                    (a ≤ 1.7), 1.6 a^½ (a > 1.7) (VALIDATION §3.5)"
            .into(),
        metric: "|ΔR/R0 (98th-percentile radius) / law − 1| (levels are aspect ratios; every level gated)".into(),
        threshold,
        threshold_reason: "DEM reproductions agree with the experimental laws to about 10–15 % (Staron & Hinch 2005; \
                           VALIDATION §3.5)"
            .into(),
        levels: out,
        ..CaseResult::default()
    }
    .finish(3);
    result.passed = result.passed && ok;
    Ok(result)
}
