//! The paper's Examples 2–4 (Fig. 3, 4, 9) run from their scene files, with the behaviour the
//! paper describes measured against time, so that a change in behaviour shows in the report.
//! There is no quantitative reference: each case gates the contrast the paper shows (which
//! variant keeps its shape, which dam lets the water through) and draws the curves.

use crate::{CaseResult, Curve, Level, Mode, details};
use anyhow::{Context, Result};
use loam_base::{Real, State, Vec3};
use scene::build::Overrides;
use scene::run::SceneRunner;

/// A scene of `scenes/` run to `t_end` at `scale`, sampled every `every` s.
struct Run {
    state: State,
    t: Vec<Real>,
    samples: Vec<Vec<Real>>,
    steps: u64,
    wall: f64,
    particles: usize,
    grains: usize,
}

fn run_scene(
    file: &str,
    text: &str,
    (scale, ranks): (Real, usize),
    t_end: Real,
    every: Real,
    mut sample: impl FnMut(&State, &[Vec3]) -> Vec<Real>,
) -> Result<Run> {
    // The scene's own directory, so that meshes (scenes/assets/) resolve from any working dir.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes")
        .join(file);
    let parsed = scene::parse(text, &path)?;
    let built = scene::build::build(
        &parsed,
        &path,
        Overrides {
            particle_radius: None,
            scale: Some(scale),
        },
    )
    .with_context(|| format!("building {file}"))?;
    if ranks > 1 {
        let initial = built.state.soil.position.clone();
        let (mut t, mut samples) = (vec![0.0], vec![sample(&built.state, &initial)]);
        let run = crate::ranks::run_sampled(&built, ranks, t_end, every, |s| {
            t.push(s.time);
            samples.push(sample(s, &initial));
        })
        .with_context(|| format!("running {file} over {ranks} ranks"))?;
        return Ok(Run {
            steps: run.steps,
            wall: run.wall,
            particles: run.state.water.len() + run.state.soil.len() + run.state.boundary.len(),
            grains: run.state.soil.len(),
            state: run.state,
            t,
            samples,
        });
    }
    let mut runner = SceneRunner::new(built).with_context(|| format!("starting {file}"))?;
    let initial = runner.state.soil.position.clone();
    let (mut t, mut samples) = (vec![0.0], vec![sample(&runner.state, &initial)]);
    while runner.state.time < t_end - 1e-9 {
        let next = (runner.state.time + every).min(t_end);
        runner.advance_to(next).with_context(|| format!("running {file}"))?;
        t.push(runner.state.time);
        samples.push(sample(&runner.state, &initial));
    }
    let stats = runner.solver.stats();
    Ok(Run {
        steps: stats.steps,
        wall: stats.physics_seconds(),
        particles: runner.state.water.len() + runner.state.soil.len() + runner.state.boundary.len(),
        grains: runner.state.soil.len(),
        state: runner.state,
        t,
        samples,
    })
}

/// Fraction of grains that moved more than two grain diameters from where they started.
fn displaced_fraction(state: &State, initial: &[Vec3]) -> Real {
    let n = state.soil.len().max(1);
    let moved = state
        .soil
        .position
        .iter()
        .zip(&state.soil.id)
        .filter(|(x, id)| (*x - initial[**id as usize]).norm() > 4.0 * state.soil.radius[0])
        .count();
    moved as Real / n as Real
}

fn series(run: &Run, k: usize) -> Vec<Real> {
    run.samples.iter().map(|s| s[k]).collect()
}

/// First time a series reaches `level` (None if never).
fn first_time(t: &[Real], y: &[Real], level: Real) -> Option<Real> {
    t.iter().zip(y).find(|(_, v)| **v >= level).map(|(t, _)| *t)
}

// ---------------------------------------------------------------------------------------------

/// The dam of the Example 4 scenes: toes at x = 0.16 and 0.25 m, crest 0.19–0.22 m, 6 cm high.
const DAM_TOES: (Real, Real) = (0.16, 0.25);
const DAM_HEIGHT: Real = 0.06;

/// Example 4: the permeable dam (C_d = 0.05) against the tight one (C_d = 0.015). Measured:
/// eroded soil fraction, crest height, seepage front inside the dam and the water that has
/// passed the downstream toe, against time. Gated: the permeable dam lets water through its
/// body first (the front below half the dam height reaches the downstream toe earlier, or
/// only there).
pub fn dam_breaking(mode: Mode) -> Result<CaseResult> {
    let (scale, t_end) = if mode.full { (1.0, 1.2) } else { (0.5, 0.8) };
    let scenes = [
        (
            "permeable C_d = 0.05",
            "dam-seepage-erosion.toml",
            include_str!("../../../scenes/dam-seepage-erosion.toml"),
        ),
        (
            "tight C_d = 0.015",
            "dam-overtopping.toml",
            include_str!("../../../scenes/dam-overtopping.toml"),
        ),
    ];
    let mut out = Vec::new();
    let mut curves = Vec::new();
    let mut front_times = Vec::new();
    for (label, file, text) in scenes {
        anyhow::ensure!(
            text.contains("origin = [0.16, 0.0], size = [0.09, 0.08]") && text.contains("0.06, 0.06"),
            "the dam of {file} moved; update DAM_TOES / DAM_HEIGHT"
        );
        let run = run_scene(file, text, (scale, mode.ranks), t_end, 0.02, |s, initial| {
            let crest: Vec<Real> = s
                .soil
                .position
                .iter()
                .filter(|x| x.x > 0.19 && x.x < 0.22)
                .map(|x| x.z)
                .collect();
            let crest_height = crest.iter().copied().fold(0.0, Real::max) / DAM_HEIGHT;
            // Seepage front: the furthest water below half the dam height, 0 at the upstream toe
            // and 1 at the downstream toe.
            let front = s
                .water
                .position
                .iter()
                .filter(|x| x.z < 0.5 * DAM_HEIGHT)
                .map(|x| (x.x - DAM_TOES.0) / (DAM_TOES.1 - DAM_TOES.0))
                .fold(0.0, Real::max);
            let passed =
                s.water.position.iter().filter(|x| x.x > DAM_TOES.1).count() as Real / s.water.len().max(1) as Real;
            vec![
                displaced_fraction(s, initial),
                crest_height.min(1.5),
                front.min(2.0),
                passed,
            ]
        })?;
        let (eroded, crest, front, passed) = (series(&run, 0), series(&run, 1), series(&run, 2), series(&run, 3));
        let t_front = first_time(&run.t, &front, 1.0);
        let t_breach = run.t.iter().zip(&crest).find(|(_, c)| **c < 0.8).map(|(t, _)| *t);
        front_times.push(t_front.unwrap_or(Real::INFINITY));
        out.push(Level {
            label: label.into(),
            spacing: 0.0,
            particles: run.particles,
            steps: run.steps,
            wall_seconds: run.wall,
            error: 0.0,
            details: details(&[
                ("grains", run.grains as f64),
                ("water_particles_at_end", run.state.water.len() as f64),
                ("eroded_fraction_at_end", *eroded.last().unwrap_or(&0.0)),
                ("water_past_the_dam_at_end", *passed.last().unwrap_or(&0.0)),
                ("seepage_front_reaches_toe_s", t_front.unwrap_or(-1.0)),
                ("crest_below_80_percent_s", t_breach.unwrap_or(-1.0)),
                ("t_end_s", t_end),
                ("scale", scale),
            ]),
        });
        for (name, y) in [
            ("eroded fraction", eroded),
            ("seepage front (toe = 1)", front),
            ("water past the dam", passed),
        ] {
            curves.push(Curve {
                label: format!("{label}: {name}"),
                x: run.t.clone(),
                y,
                reference: false,
            });
        }
    }
    // Gate: the permeable dam's front reaches the downstream toe first (error = t_perm / t_tight).
    let ratio = front_times[0] / front_times[1];
    for l in &mut out {
        l.error = if ratio.is_finite() {
            ratio
        } else if front_times[0].is_finite() {
            0.0
        } else {
            Real::INFINITY
        };
    }
    Ok(CaseResult {
        case: "example_4_dam_breaking".into(),
        title: "Example 4: dam breaking, permeable (internal seepage) against tight (overtopping)".into(),
        reference: "paper Fig. 9 (qualitative): the permeable dam is eroded by the seepage through it, the tight one by the overflow".into(),
        metric: "time for the seepage front (water below half the dam height) to reach the downstream toe, permeable / tight \
                 (0 when only the permeable dam lets it through); curves: eroded fraction, front, water past the dam"
            .into(),
        threshold: 0.9,
        threshold_reason: "the permeable dam must pass water through its body clearly earlier than the tight one".into(),
        levels: out,
        curves: Some(("t (s)".into(), "fraction".into(), curves)),
        ..CaseResult::default()
    }
    .finish(2))
}

// ---------------------------------------------------------------------------------------------

/// Example 3: the soil bunny under pouring water, sand / low cohesion / clay. Measured: the
/// fraction of grains that stay in the shape (moved less than two diameters) against time.
/// Gated: clay keeps more of its shape than sand (paper Fig. 4).
pub fn bunny(mode: Mode) -> Result<CaseResult> {
    let (scale, t_end) = if mode.full { (1.0, 1.0) } else { (0.5, 0.6) };
    let scenes = [
        (
            "sand γ_0 = 0",
            "bunny-sand.toml",
            include_str!("../../../scenes/bunny-sand.toml"),
        ),
        (
            "low cohesion γ_0 = 0.08",
            "bunny-low-cohesion.toml",
            include_str!("../../../scenes/bunny-low-cohesion.toml"),
        ),
        (
            "clay γ_0 = 0.8",
            "bunny-clay.toml",
            include_str!("../../../scenes/bunny-clay.toml"),
        ),
    ];
    shape_kept(
        mode,
        "example_3_bunny",
        "Example 3: soil bunny under pouring water (sand, low cohesion, clay)",
        "paper Fig. 4 (qualitative): the sand bunny loses its shape, the clay bunny keeps it",
        &scenes,
        scale,
        t_end,
    )
}

/// Example 2: the sandy chess piece flooded in a cup, without and with adhesion. Measured: the
/// fraction of grains that stay in the shape and the mean saturation against time. Gated: with
/// adhesion the piece keeps less of its shape (the water clings to the grains and weakens the
/// bridges, paper Fig. 3 bottom row).
pub fn chess_flood(mode: Mode) -> Result<CaseResult> {
    let (scale, t_end) = if mode.full { (1.0, 1.0) } else { (0.5, 0.7) };
    let scenes = [
        (
            "with adhesion",
            "chess-flood-adhesion.toml",
            include_str!("../../../scenes/chess-flood-adhesion.toml"),
        ),
        (
            "without adhesion",
            "chess-flood-no-adhesion.toml",
            include_str!("../../../scenes/chess-flood-no-adhesion.toml"),
        ),
    ];
    shape_kept(
        mode,
        "example_2_chess_flood",
        "Example 2: sandy chess piece flooded in a cup, with and without adhesion",
        "paper Fig. 3 (qualitative): with adhesion the water clings to the grains and the piece falls apart faster",
        &scenes,
        scale,
        t_end,
    )
}

/// Runs each scene, draws the kept fraction and the mean saturation; the error of each level is
/// its kept fraction at the end over the last scene's, gated at the first level (the variant that
/// must keep less).
fn shape_kept(
    mode: Mode,
    case: &str,
    title: &str,
    reference: &str,
    scenes: &[(&str, &str, &str)],
    scale: Real,
    t_end: Real,
) -> Result<CaseResult> {
    let mut out = Vec::new();
    let mut curves = Vec::new();
    let mut kept_at_end = Vec::new();
    for (label, file, text) in scenes {
        let run = run_scene(file, text, (scale, mode.ranks), t_end, 0.02, |s, initial| {
            vec![1.0 - displaced_fraction(s, initial)]
        })?;
        let kept = series(&run, 0);
        let last = *kept.last().unwrap_or(&1.0);
        kept_at_end.push(last);
        out.push(Level {
            label: (*label).into(),
            spacing: 0.0,
            particles: run.particles,
            steps: run.steps,
            wall_seconds: run.wall,
            error: 0.0,
            details: details(&[
                ("grains", run.grains as f64),
                ("water_particles_at_end", run.state.water.len() as f64),
                ("kept_fraction_at_end", last),
                ("t_end_s", t_end),
                ("scale", scale),
            ]),
        });
        curves.push(Curve {
            label: format!("{label}: grains in place"),
            x: run.t,
            y: kept,
            reference: false,
        });
    }
    let last = *kept_at_end.last().unwrap_or(&1.0);
    for (l, k) in out.iter_mut().zip(&kept_at_end) {
        l.error = k / last.max(1e-9);
    }
    Ok(CaseResult {
        case: case.into(),
        title: title.into(),
        reference: reference.into(),
        metric: format!(
            "fraction of grains within two diameters of their start at t = {t_end} s, relative to `{}` (levels are the variants)",
            scenes.last().map_or("", |s| s.0)
        ),
        threshold: 0.95,
        threshold_reason: "the first variant must keep clearly less of its shape than the last".into(),
        levels: out,
        curves: Some(("t (s)".into(), "fraction of grains in place".into(), curves)),
        ..CaseResult::default()
    }
    .finish(1))
}

// ---------------------------------------------------------------------------------------------

/// Example 5: three dams side by side, C_d = 0.02 (left), 0.015 (middle), 0.05 (right), under
/// one flood. Measured per dam: eroded fraction and the water that has passed it, against time.
/// Gated: the tight middle dam lets the least water through (paper Fig. 10: it fails only by
/// overtopping, the other two by seepage).
pub fn valley(mode: Mode) -> Result<CaseResult> {
    let (scale, t_end) = if mode.full { (1.0, 1.5) } else { (0.4, 0.8) };
    let text = include_str!("../../../scenes/valley-three-dams.toml");
    anyhow::ensure!(
        text.contains("origin = [0.16, 0.09]") && text.contains("origin = [0.16, 0.18]"),
        "the dams of valley-three-dams moved; update the lanes"
    );
    // Lanes (y ranges) and C_d of the three dams, in scene order.
    let lanes = [
        ("left C_d = 0.02", 0.0, 0.08),
        ("middle C_d = 0.015", 0.09, 0.17),
        ("right C_d = 0.05", 0.18, 0.26),
    ];
    let mut body_of: Vec<usize> = Vec::new();
    let run = run_scene(
        "valley-three-dams.toml",
        text,
        (scale, mode.ranks),
        t_end,
        0.02,
        |s, initial| {
            if body_of.is_empty() {
                // Grain ids follow the scene's body order; the dams are equal, so thirds.
                let n = s.soil.len();
                body_of = (0..n).map(|i| i * 3 / n.max(1)).collect();
            }
            let r = s.soil.radius.first().copied().unwrap_or(0.0);
            let mut out = Vec::new();
            for (d, (_, y0, y1)) in lanes.iter().enumerate() {
                let (mut moved, mut total) = (0usize, 0usize);
                for (x, id) in s.soil.position.iter().zip(&s.soil.id) {
                    if body_of[*id as usize] == d {
                        total += 1;
                        if (x - initial[*id as usize]).norm() > 4.0 * r {
                            moved += 1;
                        }
                    }
                }
                let passed = s
                    .water
                    .position
                    .iter()
                    .filter(|x| x.x > DAM_TOES.1 && x.y > *y0 && x.y < *y1)
                    .count() as Real
                    / s.water.len().max(1) as Real;
                out.push(moved as Real / total.max(1) as Real);
                out.push(passed);
            }
            out
        },
    )?;
    let mut out = Vec::new();
    let mut curves = Vec::new();
    let mut passed_at_end = Vec::new();
    for (d, (label, _, _)) in lanes.iter().enumerate() {
        let (eroded, passed) = (series(&run, 2 * d), series(&run, 2 * d + 1));
        passed_at_end.push(*passed.last().unwrap_or(&0.0));
        out.push(Level {
            label: (*label).into(),
            spacing: 0.0,
            particles: run.particles,
            steps: run.steps,
            wall_seconds: if d == 0 { run.wall } else { 0.0 },
            error: 0.0,
            details: details(&[
                ("eroded_fraction_at_end", *eroded.last().unwrap_or(&0.0)),
                ("water_past_the_dam_at_end", *passed.last().unwrap_or(&0.0)),
                ("t_end_s", t_end),
                ("scale", scale),
            ]),
        });
        curves.push(Curve {
            label: format!("{label}: eroded fraction"),
            x: run.t.clone(),
            y: eroded,
            reference: false,
        });
        curves.push(Curve {
            label: format!("{label}: water past the dam"),
            x: run.t.clone(),
            y: passed,
            reference: false,
        });
    }
    // error = the middle dam's through-flow over the smaller of the other two.
    let others = passed_at_end[0].min(passed_at_end[2]);
    let ratio = if others > 0.0 {
        passed_at_end[1] / others
    } else if passed_at_end[1] == 0.0 {
        0.0
    } else {
        Real::INFINITY
    };
    for l in &mut out {
        l.error = ratio;
    }
    Ok(CaseResult {
        case: "example_5_valley_three_dams".into(),
        title: "Example 5: three dams in a valley (C_d = 0.02, 0.015, 0.05) under one flood".into(),
        reference: "paper Fig. 10 (qualitative): the permeable dams fail by seepage, the tight middle one only by overtopping".into(),
        metric: "water past the middle (tight) dam at the end over the smaller of the other two; curves: eroded fraction and water past each dam".into(),
        threshold: 0.9,
        threshold_reason: "the tight dam must pass clearly less water than either permeable one".into(),
        levels: out,
        curves: Some(("t (s)".into(), "fraction".into(), curves)),
        ..CaseResult::default()
    }
    .finish(1))
}
