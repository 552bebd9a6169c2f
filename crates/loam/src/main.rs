//! `loam`: runs a simulation and writes frames.
//!
//! `loam run` without a scene runs the built-in default scene, a small 3D dam break
//! (about 8 000 water particles in an open tank). Scene files come with the scene issue; until
//! then `run` takes the default scene only.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use loam_base::State;
use solver::Solver;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "loam",
    version,
    about = "Soil and water simulation (SPH water, DEM soil)"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the default dam-break scene and write CSV frames and run.json.
    Run {
        /// Output directory (must not already hold frames).
        #[arg(long, default_value = "out/dam-break")]
        out: PathBuf,
        /// Simulated end time, s.
        #[arg(long, default_value_t = 1.0)]
        until: f64,
        /// Frames per simulated second.
        #[arg(long, default_value_t = 25.0)]
        fps: f64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print only the summary.
        #[arg(long)]
        quiet: bool,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Run {
            out,
            until,
            fps,
            threads,
            quiet,
        } => {
            if !(until.is_finite() && until > 0.0) {
                bail!("--until must be a positive time in seconds, got {until}");
            }
            if !(fps.is_finite() && fps > 0.0) {
                bail!("--fps must be positive, got {fps}");
            }
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build_global()
                    .context("setting the thread count")?;
            }
            run_default(&out, until, fps, quiet)
        }
    }
}

fn run_default(out: &Path, until: f64, fps: f64, quiet: bool) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if std::fs::read_dir(out)?
        .flatten()
        .any(|e| e.file_name().to_string_lossy().starts_with("frame_"))
    {
        bail!(
            "{} already holds frames; choose another --out or remove them (loam never overwrites a finished frame)",
            out.display()
        );
    }
    let (config, mut state) = validation::setups::benchmark_dam_break(8_000, 0.01).build();
    let mut solver = Solver::new(&config, &mut state)?;
    let frames = (until * fps).ceil() as usize;
    let wall = Instant::now();
    solver.refresh_fluid_fields(&state);
    write_frame(out, 0, &state, &solver)?;
    for k in 1..=frames {
        let t = (k as f64 / fps).min(until);
        solver
            .advance_to(&mut state, t)
            .with_context(|| format!("simulating frame {k}"))?;
        write_frame(out, k, &state, &solver)?;
        if !quiet {
            let el = wall.elapsed().as_secs_f64();
            eprintln!(
                "frame {k:4}/{frames}  t = {t:.3} s  steps {}  {:.0} steps/s  ETA {:.0} s",
                solver.stats().steps,
                solver.stats().steps as f64 / el,
                el / k as f64 * (frames - k) as f64
            );
        }
    }
    let stats = solver.stats();
    let summary = serde_json::json!({
        "scene": "built-in dam break",
        "terms": solver.term_ids(),
        "sim_time_s": state.time,
        "wall_time_s": wall.elapsed().as_secs_f64(),
        "water_particles": state.water.len(),
        "boundary_particles": state.boundary.len(),
        "frames": frames + 1,
        "threads": rayon::current_num_threads(),
        "stats": stats,
        "dt_mean_s": stats.dt_mean(),
    });
    write_atomic(
        &out.join("run.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    println!(
        "loam: {} steps to t = {:.3} s in {:.1} s wall ({} water + {} boundary particles, {:.2} M particle-steps/s); frames and run.json in {}",
        stats.steps,
        state.time,
        wall.elapsed().as_secs_f64(),
        state.water.len(),
        state.boundary.len(),
        stats.steps as f64 * state.water.len() as f64 / stats.physics_seconds().max(1e-9) / 1e6,
        out.display()
    );
    Ok(())
}

/// One CSV frame: id, position (m), velocity (m/s), density (kg/m³), pressure (Pa).
fn write_frame(out: &Path, k: usize, state: &State, solver: &Solver) -> Result<()> {
    let f = solver.fluid_fields();
    let mut s = String::with_capacity(state.water.len() * 96);
    s.push_str("id,x,y,z,vx,vy,vz,density,pressure\n");
    for i in 0..state.water.len() {
        let (x, v) = (state.water.position[i], state.water.velocity[i]);
        let (rho, p) = (
            f.density.get(i).copied().unwrap_or(f64::NAN),
            f.pressure.get(i).copied().unwrap_or(f64::NAN),
        );
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            state.water.id[i], x.x, x.y, x.z, v.x, v.y, v.z, rho, p
        ));
    }
    write_atomic(&out.join(format!("frame_{k:05}.csv")), s.as_bytes())
}

/// Writes through a temporary file and a rename: a frame is either complete or absent.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}
