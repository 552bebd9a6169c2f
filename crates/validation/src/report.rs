//! Writes `report.md`, `report.json` and the plots (PNG).

use crate::CaseResult;
use anyhow::{Context, Result};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Machine facts written next to the figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Machine {
    /// Host name.
    pub host: String,
    /// CPU model.
    pub cpu: String,
    /// Threads used by rayon.
    pub threads: usize,
    /// Whether the finer levels were run.
    pub full: bool,
}

impl Machine {
    /// Reads the facts of this machine.
    pub fn detect(full: bool) -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        let host = std::fs::read_to_string("/etc/hostname")
            .map(|s| s.trim().to_owned())
            .unwrap_or_else(|_| "unknown".into());
        Machine {
            host,
            cpu,
            threads: rayon::current_num_threads(),
            full,
        }
    }
}

/// Writes everything into `dir`, atomically per file.
pub fn write(dir: &Path, machine: &Machine, results: &[CaseResult]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    register_font();
    for r in results {
        let companion = r.companion.as_ref().and_then(|c| results.iter().find(|o| &o.case == c));
        plot_error_vs_time(&dir.join(format!("{}.png", r.case)), r, companion)?;
        if let Some((xl, yl, curves)) = &r.curves {
            plot_curves(&dir.join(format!("{}_curves.png", r.case)), &r.title, xl, yl, curves)?;
        }
    }
    let json = serde_json::json!({ "machine": machine, "cases": results });
    write_atomic(
        &dir.join("report.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    write_atomic(&dir.join("report.md"), markdown(machine, results).as_bytes())?;
    Ok(())
}

/// Writes via a temporary file and a rename, so a reader never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

fn markdown(machine: &Machine, results: &[CaseResult]) -> String {
    let mut s = String::new();
    let passed = results.iter().filter(|r| r.passed).count();
    let _ = writeln!(s, "# loam validation report\n");
    let _ = writeln!(
        s,
        "Machine: {} ({}), {} threads. Mode: {}. {passed}/{} cases within their thresholds.\n",
        machine.host,
        machine.cpu,
        machine.threads,
        if machine.full { "full" } else { "quick" },
        results.len()
    );
    let _ = writeln!(
        s,
        "Wall time is the physics loop only (neighbour search, density, forces, time step, integration), not set-up or sampling.\n"
    );
    let _ = writeln!(
        s,
        "| case | gated error (finest quick level) | threshold | observed order | result |\n|---|---|---|---|---|"
    );
    for r in results {
        let gate = r
            .gated_level
            .and_then(|i| r.levels.get(i))
            .map_or(f64::NAN, |l| l.error);
        let _ = writeln!(
            s,
            "| [{}](#{}) | {:.3e} | {:.1e} | {} | {} |",
            r.case,
            r.case,
            gate,
            r.threshold,
            r.observed_order.map_or("–".into(), |o| format!("{o:.2}")),
            if r.passed { "pass" } else { "**FAIL**" }
        );
    }
    for r in results {
        let _ = writeln!(s, "\n## {}\n\n<a id=\"{}\"></a>{}\n", r.case, r.case, r.title);
        let _ = writeln!(s, "- Reference: {}", r.reference);
        if let Some(c) = &r.companion {
            let _ = writeln!(
                s,
                "- The same case with the other water solver: [{c}](#{c}); the plot draws both (error against wall time)"
            );
        }
        let _ = writeln!(s, "- Error: {}", r.metric);
        let _ = writeln!(
            s,
            "- Threshold {:.2e} on the finest quick level: {}",
            r.threshold, r.threshold_reason
        );
        let _ = writeln!(
            s,
            "- Observed order (slope of log error vs log spacing): {}",
            r.observed_order.map_or("–".into(), |o| format!("{o:.2}"))
        );
        if let (Some(key), Some(order)) = (&r.secondary_error, r.secondary_order) {
            let _ = writeln!(s, "- Observed order of `{key}` (drawn in grey in the plot): {order:.2}");
        }
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "| level | spacing | particles | steps | wall s | error | details |\n|---|---|---|---|---|---|---|"
        );
        for l in &r.levels {
            let det: Vec<String> = l
                .details
                .iter()
                .map(|(k, v)| match v.as_f64() {
                    Some(x) if x.fract() == 0.0 && x.abs() < 1e9 => format!("{k} = {x}"),
                    Some(x) if x != 0.0 && x.abs() < 1e-3 => format!("{k} = {x:.3e}"),
                    Some(x) => format!("{k} = {x:.4}"),
                    None => format!("{k} = {v}"),
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} | {:.4e} | {} | {} | {:.3} | {:.4e} | {} |",
                l.label,
                l.spacing,
                l.particles,
                l.steps,
                l.wall_seconds,
                l.error,
                det.join(", ")
            );
        }
        let _ = writeln!(s, "\n![error vs wall time]({}.png)", r.case);
        if r.curves.is_some() {
            let _ = writeln!(s, "\n![curves]({}_curves.png)", r.case);
        }
    }
    s
}

fn register_font() {
    // Embedded DejaVu Sans: no system fonts or fontconfig needed.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
}

/// The (wall time, secondary error) points of a case's levels that a log plot can show.
fn secondary_points(r: &CaseResult) -> Vec<(f64, f64)> {
    let Some(key) = &r.secondary_error else {
        return Vec::new();
    };
    r.levels
        .iter()
        .filter_map(|l| {
            let error = l.details.get(key)?.as_f64()?;
            Some((l.wall_seconds.max(1e-6), error))
        })
        .filter(|p| p.1 > 0.0 && p.1.is_finite())
        .collect()
}

/// The (wall time, error) points of a case's levels that a log plot can show.
fn work_precision(r: &CaseResult) -> Vec<(f64, f64)> {
    r.levels
        .iter()
        .filter(|l| l.error > 0.0 && l.error.is_finite())
        .map(|l| (l.wall_seconds.max(1e-6), l.error))
        .collect()
}

/// Error against wall time of a case's levels; with `companion` (the other solver's twin of
/// the case), both solvers' curves on the same axes (the work–precision plot).
fn plot_error_vs_time(path: &Path, r: &CaseResult, companion: Option<&CaseResult>) -> Result<()> {
    let pts = work_precision(r);
    let other = companion.map(work_precision).unwrap_or_default();
    let secondary = secondary_points(r);
    let other_secondary = companion.map(secondary_points).unwrap_or_default();
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (xmin, xmax) = span(pts.iter().chain(&other).map(|p| p.0));
    let (ymin, ymax) = span(
        pts.iter()
            .chain(&other)
            .chain(&secondary)
            .chain(&other_secondary)
            .map(|p| p.1)
            .chain(std::iter::once(r.threshold)),
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(&r.case, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((xmin..xmax).log_scale(), (ymin..ymax).log_scale())
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("wall time of the physics loop, s")
        .y_desc("error")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .x_label_formatter(&|v| format!("{v:.1e}"))
        .draw()
        .map_err(plot_err)?;
    let label = match companion {
        Some(_) => "loam sph.dfsph",
        None => "loam",
    };
    chart
        .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
        .map_err(plot_err)?
        .label(label)
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(pts.iter().map(|p| Circle::new(*p, 5, BLUE.filled())))
        .map_err(plot_err)?;
    if !other.is_empty() {
        let green = RGBColor(0, 140, 60);
        chart
            .draw_series(LineSeries::new(other.clone(), green.stroke_width(2)))
            .map_err(plot_err)?
            .label("loam sph.wcsph")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], green.stroke_width(2)));
        chart
            .draw_series(other.iter().map(|p| Circle::new(*p, 5, green.filled())))
            .map_err(plot_err)?;
    }
    let key = r.secondary_error.as_deref().unwrap_or("");
    for (points, colour, solver) in [
        (
            &secondary,
            RGBColor(110, 110, 110),
            if companion.is_some() { " (sph.dfsph)" } else { "" },
        ),
        (&other_secondary, RGBColor(120, 200, 150), " (sph.wcsph)"),
    ] {
        if points.is_empty() {
            continue;
        }
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(1)))
            .map_err(plot_err)?
            .label(format!("{key}{solver}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        chart
            .draw_series(points.iter().map(|p| TriangleMarker::new(*p, 5, colour.filled())))
            .map_err(plot_err)?;
    }
    if r.threshold > 0.0 {
        chart
            .draw_series(LineSeries::new(
                vec![(xmin, r.threshold), (xmax, r.threshold)],
                RED.stroke_width(1),
            ))
            .map_err(plot_err)?
            .label("threshold")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    }
    for (l, p) in r.levels.iter().zip(&pts) {
        chart
            .draw_series(std::iter::once(Text::new(
                l.label.clone(),
                (p.0, p.1),
                ("sans-serif", 14),
            )))
            .map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn plot_curves(path: &Path, title: &str, xl: &str, yl: &str, curves: &[crate::Curve]) -> Result<()> {
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let xs = curves.iter().flat_map(|c| c.x.iter().copied());
    let ys = curves.iter().flat_map(|c| c.y.iter().copied());
    let (x0, x1) = lin_span(xs);
    let (y0, y1) = lin_span(ys);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    chart.configure_mesh().x_desc(xl).y_desc(yl).draw().map_err(plot_err)?;
    for (k, c) in curves.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let pts: Vec<(f64, f64)> = c.x.iter().copied().zip(c.y.iter().copied()).collect();
        if c.reference {
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, color.filled())))
                .map_err(plot_err)?
                .label(c.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        } else {
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(plot_err)?
                .label(c.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting failed: {e:?}")
}

/// Range of the positive finite values, padded ×2 both ways (for log axes, where 0 has no place).
fn span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| *x > 0.0 && x.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi { (1e-3, 1.0) } else { (lo / 2.0, hi * 2.0) }
}

fn lin_span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if lo > hi {
        (0.0, 1.0)
    } else {
        let pad = 0.05 * (hi - lo).max(1e-9);
        (lo - pad, hi + pad)
    }
}
