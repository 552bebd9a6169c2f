//! `loam`: run soil-and-water scenes and write frames (see `loam --help`).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use loam::output::Format;
use loam::{Progress, RunOptions, RunSummary, SceneSource};
use scene::Overrides;
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

#[derive(Parser, Debug)]
#[command(
    name = "loam",
    version,
    about = "Soil and water simulation: SPH water, DEM soil (Wang, Fujisawa & Mikawa 2021, corrected)"
)]
struct Cli {
    /// Print only the summary (no progress bar).
    #[arg(long, global = true)]
    quiet: bool,
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scene file or a bundled scene (default: the dam break) and write frames.
    #[command(allow_negative_numbers = true)]
    Run {
        /// Scene file, or the name of a bundled scene (`loam scenes`).
        scene: Option<String>,
        /// Output directory (default: out/SCENE-NAME). It must not hold an earlier run's output
        /// unless --overwrite is given.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace the output of an earlier run in the output directory (its frames, previews,
        /// surfaces, checkpoints and run files) instead of refusing it.
        #[arg(long)]
        overwrite: bool,
        /// Simulated end time, s (default: the scene's).
        #[arg(long)]
        until: Option<f64>,
        /// Frames per simulated second (default: the scene's).
        #[arg(long)]
        fps: Option<f64>,
        /// Output formats, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "vtk")]
        format: Vec<Format>,
        /// Particle radius, m (overrides the scene).
        #[arg(long)]
        particle_radius: Option<f64>,
        /// Multiply the particle count by about this factor (preview ↔ paper size).
        #[arg(long)]
        scale: Option<f64>,
        /// Write a checkpoint every T simulated seconds (at the next frame), for `loam resume`.
        #[arg(long, value_name = "T")]
        checkpoint_every: Option<f64>,
        /// Write a preview PNG per frame.
        #[arg(long)]
        preview: bool,
        /// Write the water surface mesh per frame (splashsurf).
        #[arg(long)]
        surface: bool,
        /// The surface meshes' format: `ply.gz` (binary PLY, gzip; `gunzip` gives the PLY), `ply`
        /// (binary PLY, for direct import), `obj` (text).
        #[arg(long, value_enum, default_value = "ply.gz")]
        surface_format: loam::surface::SurfaceFormat,
        /// Where the physics runs: `cpu`, or `gpu` (the whole step on the GPU; a loam built
        /// with `--features gpu`).
        #[arg(long, default_value = "cpu", value_parser = ["cpu", "gpu"])]
        backend: String,
    },
    /// Check a scene: particle counts, terms, first time step and its bound, memory estimate.
    #[command(allow_negative_numbers = true)]
    Check {
        /// Scene file or bundled scene name.
        scene: String,
        /// Particle radius, m (overrides the scene).
        #[arg(long)]
        particle_radius: Option<f64>,
        /// Particle-count factor.
        #[arg(long)]
        scale: Option<f64>,
    },
    /// List the bundled scenes.
    Scenes,
    /// Continue a run from the latest checkpoint it wrote (at --checkpoint-every, or when it
    /// was interrupted).
    #[command(allow_negative_numbers = true)]
    Resume {
        /// The run's output directory.
        dir: PathBuf,
        /// New end time, s.
        #[arg(long)]
        until: Option<f64>,
    },
}

/// How an interrupted run ends: the exit status of the signal that stopped it (128 + its
/// number: 130 for SIGINT, 143 for SIGTERM), 0 while none came.
#[derive(Clone, Default)]
struct Interrupts {
    stop: Arc<AtomicBool>,
    status: Arc<AtomicI32>,
}

impl Interrupts {
    /// SIGINT and SIGTERM go to one thread of their own (blocked in every other thread: call
    /// this before any thread starts): the first asks the run to stop after the current step,
    /// a second exits at once. Every file is written whole or not at all (written beside and
    /// renamed), so exiting at once leaves no broken file, at most a `.partial` one.
    #[cfg(unix)]
    fn install() -> Result<Self> {
        use nix::sys::signal::{SigSet, Signal};
        let me = Interrupts::default();
        let mut set = SigSet::empty();
        set.add(Signal::SIGINT);
        set.add(Signal::SIGTERM);
        set.thread_block()
            .context("blocking SIGINT and SIGTERM for the signal thread")?;
        let (stop, status) = (me.stop.clone(), me.status.clone());
        std::thread::Builder::new()
            .name("loam-signals".into())
            .spawn(move || {
                loop {
                    let Ok(signal) = set.wait() else { continue };
                    let code = 128 + signal as i32;
                    if stop.swap(true, Ordering::SeqCst) {
                        eprintln!("\nloam: second {signal}: exiting now; the files written so far are complete");
                        std::process::exit(code);
                    }
                    status.store(code, Ordering::SeqCst);
                    eprintln!(
                        "\nloam: {signal}: stopping after the current step to write a checkpoint, the frames so far \
                         and run.json (send it again to exit at once)"
                    );
                }
            })
            .context("starting the signal thread")?;
        Ok(me)
    }

    /// Ctrl-C asks the run to stop after the current step (no second-signal exit here).
    #[cfg(not(unix))]
    fn install() -> Result<Self> {
        let me = Interrupts::default();
        let (stop, status) = (me.stop.clone(), me.status.clone());
        ctrlc::set_handler(move || {
            status.store(130, Ordering::SeqCst);
            stop.store(true, Ordering::SeqCst);
        })
        .context("installing the Ctrl-C handler")?;
        Ok(me)
    }

    /// The exit status of a run that ended interrupted.
    fn exit_status(&self) -> i32 {
        match self.status.load(Ordering::SeqCst) {
            0 => 130,
            code => code,
        }
    }
}

fn main() {
    let interrupts = match Interrupts::install() {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    };
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match run(cli, &interrupts) {
        Ok(Ended::Done) => {}
        Ok(Ended::Interrupted) => std::process::exit(interrupts.exit_status()),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}

/// How a command ended without an error.
enum Ended {
    Done,
    /// A run stopped by a signal, its state checkpointed.
    Interrupted,
}

/// A flag's value that must be a positive finite number.
fn positive(flag: &str, value: Option<f64>, unit: &str) -> Result<()> {
    match value {
        Some(v) if !(v.is_finite() && v > 0.0) => {
            anyhow::bail!("{flag} must be a positive number{unit}, got {v}")
        }
        _ => Ok(()),
    }
}

/// `--threads`: at least 1, at most 4× the cores (more only adds switching, and a typo such as
/// 100000 would start that many threads).
fn check_threads(threads: Option<usize>) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match threads {
        Some(0) => anyhow::bail!("--threads must be at least 1 (leave it out to use all {cores} cores)"),
        Some(n) if n > 4 * cores => anyhow::bail!(
            "--threads {n} is more than 4× the {cores} cores of this machine: the run would only switch between \
             threads; use at most {}",
            4 * cores
        ),
        _ => Ok(()),
    }
}

fn progress_bar(quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {msg} (ETA {eta})")
            .expect("valid template"),
    );
    bar
}

fn report(p: &Progress, bar: &ProgressBar, quiet: bool) {
    let rate = p.steps as f64 / p.wall.max(1e-9);
    bar.set_position((1000.0 * p.time / p.end_time) as u64);
    bar.set_message(format!(
        "t = {:.3}/{:.3} s, frame {}/{}, {:.0} steps/s",
        p.time, p.end_time, p.frame, p.frames, rate
    ));
    if bar.is_hidden() && !quiet && p.frame.is_multiple_of(10) {
        eprintln!(
            "frame {}/{} t = {:.3} s, {} steps, {:.0} steps/s",
            p.frame, p.frames, p.time, p.steps, rate
        );
    }
}

/// The pressure projection's solves over the run, in one line: iterations per solve and the
/// most, the solves that stopped at their limit, the steps taken again with half the step.
fn projection_line(p: &solver::stats::ProjectionStats) -> String {
    let solve = |name: &str, s: &solver::stats::SolveStats| {
        format!(
            "{name} {:.1} iterations a solve (at most {}), {} at the iteration limit",
            s.mean_iterations(),
            s.max_iterations,
            s.unconverged
        )
    };
    format!(
        "pressure solves: {}; {}; {} steps taken again with half the step",
        solve("constant-density", &p.density),
        solve("divergence-free", &p.divergence),
        p.retried_steps
    )
}

fn print_summary(s: &RunSummary, out: &std::path::Path) -> Ended {
    // Moving particles (water and soil) per step; boundary particles are static.
    let particle_steps = s.stats.steps as f64 * (s.water_particles + s.soil_grains) as f64;
    println!(
        "loam: {}: {} steps to t = {:.3} s{} in {:.1} s wall ({} water, {} soil, {} boundary particles, {:.2} M particle-steps/s, dt {:.2e}–{:.2e} s); {} frames in {}",
        s.scene,
        s.stats.steps,
        s.sim_time_s,
        if s.interrupted { " (interrupted)" } else { "" },
        s.wall_time_s,
        s.water_particles,
        s.soil_grains,
        s.boundary_particles,
        particle_steps / s.stats.physics_seconds().max(1e-9) / 1e6,
        s.stats.dt_min,
        s.stats.dt_max,
        s.last_frame + 1,
        out.display()
    );
    if s.stats.soil_substeps > s.stats.steps {
        let bounds: Vec<String> = s
            .stats
            .soil_active_bound_counts
            .iter()
            .map(|(b, n)| format!("{b} {n}"))
            .collect();
        println!(
            "loam: soil sub-steps: {} in all, {:.1} per step, up to {} (steps by the bound that set the grains' step: {})",
            s.stats.soil_substeps,
            s.stats.soil_substeps as f64 / s.stats.steps.max(1) as f64,
            s.stats.soil_substeps_max,
            bounds.join(", ")
        );
    }
    if let Some(p) = &s.stats.projection {
        println!("loam: {}", projection_line(p));
    }
    println!(
        "loam: physics {:.1} s, output {:.1} s (frames, surfaces, previews, checkpoints)",
        s.stats.physics_seconds(),
        s.output_seconds
    );
    let total = s.stats.physics_seconds().max(1e-12);
    let shares: Vec<String> = s
        .terms
        .iter()
        .map(|t| {
            let secs = s.stats.term_seconds.get(*t).copied().unwrap_or(0.0);
            format!("{t} {:.1} s ({:.0} %)", secs, 100.0 * secs / total)
        })
        .collect();
    if s.backend == "cpu" {
        println!("loam: terms: {}", shares.join(", "));
    } else {
        // The GPU runs the terms in one submission: their time is the `gpu_step` stage.
        let gpu = s.stats.stage_seconds.get("gpu_step").copied().unwrap_or(0.0);
        println!(
            "loam: {}; terms {} on the GPU together: {gpu:.1} s ({:.0} %)",
            s.backend,
            s.terms.join(" + "),
            100.0 * gpu / total
        );
        let device = &s.stats.gpu_kernel_seconds;
        let device_total: f64 = device.values().sum();
        let timed = s.stats.gpu_profiled_steps;
        if device_total > 0.0 && timed > 0 {
            let mut groups: Vec<(&String, &f64)> = device.iter().collect();
            groups.sort_by(|a, b| b.1.total_cmp(a.1));
            let parts: Vec<String> = groups
                .iter()
                .map(|(g, t)| format!("{g} {:.0} %", 100.0 * *t / device_total))
                .collect();
            println!(
                "loam: device time per step {:.2} ms (timestamps, {timed} steps timed): {}",
                1e3 * device_total / timed as f64,
                parts.join(", ")
            );
        }
    }
    for p in &s.pruned_terms {
        println!("loam: left out: {} ({})", p.term, p.reason);
    }
    if s.stats.steps > 0 && s.frames_written as u64 > s.stats.steps {
        eprintln!(
            "warning: {} frames for {} steps: frames closer than the time step repeat states; lower --fps",
            s.frames_written, s.stats.steps
        );
    }
    if !s.interrupted {
        return Ended::Done;
    }
    match &s.interrupt_checkpoint {
        Some(c) => println!(
            "loam: interrupted at t = {:.6} s (step {}); its state is in {}: continue with `loam resume {}`",
            s.sim_time_s,
            s.stats.steps,
            out.join(c).display(),
            out.display()
        ),
        None => println!("loam: interrupted at t = {:.6} s", s.sim_time_s),
    }
    Ended::Interrupted
}

/// `loam run` under `mpirun -n N` (feature `mpi`): rank 0 shows the progress and the summary.
#[cfg(feature = "mpi")]
/// With `resume`, `loam resume` of the folder `opts.out` (`loam::read_run_options`).
fn run_over_ranks(opts: &RunOptions, resume: bool, quiet: bool) -> Result<Ended> {
    use solver::distributed::Collective;
    let _universe = mpi::initialize().context("MPI did not start (is this mpirun?)")?;
    let root = loam::distributed::MpiRanks::world().rank() == 0;
    let bar = progress_bar(quiet || !root);
    let summary = loam::distributed::run_over_ranks(opts, resume, |p| report(p, &bar, quiet));
    bar.finish_and_clear();
    if let Some(s) = summary? {
        println!(
            "{}: {} steps to t = {:.4} s over {} ranks ({} threads each) in {}; {} frames in {}",
            s.scene,
            s.steps,
            s.sim_time_s,
            s.ranks,
            s.threads_per_rank,
            loam::human_duration(s.wall_time_s),
            s.frames_written,
            opts.out.display()
        );
        println!(
            "  cut anew {} times (imbalance {:.3} when last looked at)",
            s.rebalances, s.last_imbalance
        );
        for r in &s.per_rank {
            println!(
                "  rank {}: {} water, {} grains, {} ghosts; steps {:.2} s, of which communication {:.2} s; {} sent",
                r.rank,
                r.water_particles,
                r.soil_grains,
                r.ghosts,
                r.step_seconds,
                r.communication_seconds,
                human_bytes(r.bytes_sent)
            );
        }
    }
    Ok(Ended::Done)
}

/// `n` bytes as kB, MB or GB.
#[cfg(feature = "mpi")]
fn human_bytes(n: u64) -> String {
    let n = n as f64;
    match n {
        n if n >= 1e9 => format!("{:.2} GB", n / 1e9),
        n if n >= 1e6 => format!("{:.1} MB", n / 1e6),
        n => format!("{:.1} kB", n / 1e3),
    }
}

fn run(cli: Cli, interrupts: &Interrupts) -> Result<Ended> {
    check_threads(cli.threads)?;
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("setting the thread count")?;
    }
    let stop = interrupts.stop.clone();
    let quiet = cli.quiet;
    let mut ended = Ended::Done;
    match cli.command {
        Cmd::Run {
            scene,
            out,
            overwrite,
            until,
            fps,
            format,
            particle_radius,
            scale,
            checkpoint_every,
            preview,
            surface,
            surface_format,
            backend,
        } => {
            positive("--until", until, " of seconds")?;
            positive("--fps", fps, " of frames per simulated second")?;
            positive("--particle-radius", particle_radius, " of metres")?;
            positive("--scale", scale, "")?;
            if let Some(every) = checkpoint_every
                && !(every.is_finite() && every > 0.0)
            {
                anyhow::bail!(
                    "--checkpoint-every must be a positive simulated time in seconds, got {every} \
                     (leave it out for no periodic checkpoints; an interrupted run still writes one)"
                );
            }
            let source = SceneSource::resolve(scene.as_deref())?;
            let name = source
                .path
                .file_stem()
                .map_or("scene".into(), |s| s.to_string_lossy().into_owned());
            let out = out.unwrap_or_else(|| PathBuf::from("out").join(name));
            let opts = RunOptions {
                scene: source,
                out: out.clone(),
                until,
                fps,
                formats: format,
                particle_radius,
                scale,
                checkpoint_every,
                preview,
                surface,
                surface_format,
                backend: if backend == "gpu" {
                    loam::Backend::Gpu
                } else {
                    loam::Backend::Cpu
                },
                overwrite,
            };
            if loam::launched_over_ranks() {
                #[cfg(feature = "mpi")]
                return run_over_ranks(&opts, false, quiet);
                #[cfg(not(feature = "mpi"))]
                anyhow::bail!(
                    "started by mpirun with several ranks, but this loam was built without MPI: every rank \
                     would run the whole scene into the same folder. Rebuild with \
                     `cargo build --release -p loam --features mpi` (needs Open MPI and libclang)"
                );
            }
            let bar = progress_bar(quiet);
            let summary = loam::run_scene(&opts, None, stop, |p| report(p, &bar, quiet));
            bar.finish_and_clear();
            ended = print_summary(&summary?, &out);
        }
        Cmd::Resume { dir, until } => {
            positive("--until", until, " of seconds")?;
            if loam::launched_over_ranks() {
                #[cfg(feature = "mpi")]
                return run_over_ranks(&loam::read_run_options(&dir, until)?, true, quiet);
                #[cfg(not(feature = "mpi"))]
                anyhow::bail!(
                    "started by mpirun with several ranks, but this loam was built without MPI: rebuild with \
                     `cargo build --release -p loam --features mpi`"
                );
            }
            let bar = progress_bar(quiet);
            let summary = loam::resume(&dir, until, stop, |p| report(p, &bar, quiet));
            bar.finish_and_clear();
            ended = print_summary(&summary?, &dir);
        }
        Cmd::Check {
            scene,
            particle_radius,
            scale,
        } => {
            positive("--particle-radius", particle_radius, " of metres")?;
            positive("--scale", scale, "")?;
            let source = SceneSource::resolve(Some(&scene))?;
            let r = loam::check_scene(&source, Overrides { particle_radius, scale })?;
            println!(
                "scene {} (particle radius {} m, end time {} s)",
                r.scene, r.particle_radius, r.end_time
            );
            for b in &r.bodies {
                println!(
                    "  body {:<20} {:<9} {:>9} particles",
                    b.name,
                    format!("{:?}", b.material).to_lowercase(),
                    b.particles
                );
            }
            for (name, rate) in &r.emitters {
                println!("  emitter {name:<17} {rate:>9.0} particles/s");
            }
            println!("  terms: {}", r.terms.join(", "));
            for p in &r.pruned_terms {
                println!("  left out: {} ({})", p.term, p.reason);
            }
            println!(
                "  initial time step: {:.3e} s, limited by {}",
                r.initial_dt, r.initial_bound
            );
            println!(
                "  expected time step while it flows: {:.3e} s, limited by {} (water at √(2gH) = {:.2} m/s)",
                r.expected_dt, r.expected_bound, r.expected_speed
            );
            if let Some(bound) = r.expected_soil_bound {
                println!(
                    "  soil sub-steps: {} per step ({:.3e} s each), limited by {bound}",
                    r.expected_soil_substeps,
                    r.expected_dt / f64::from(r.expected_soil_substeps)
                );
            }
            println!(
                "  estimated wall time: {} per simulated second ({:.2} ms per step on this machine), {} to the end time ({} s)",
                loam::human_duration(r.wall_seconds_per_simulated_second),
                1e3 * r.seconds_per_step,
                loam::human_duration(r.wall_seconds_per_simulated_second * r.end_time),
                r.end_time
            );
            for w in &r.warnings {
                println!("  warning: {w}");
            }
            println!(
                "  memory estimate: {:.1} MiB{}",
                r.memory_bytes / 2f64.powi(20),
                r.available_bytes
                    .map_or(String::new(), |a| format!(" of {:.1} GiB available", a / 2f64.powi(30)))
            );
        }
        Cmd::Scenes => {
            for (name, text) in loam::BUNDLED {
                let desc = scene::parse(text, std::path::Path::new(name))
                    .ok()
                    .and_then(|s| s.description)
                    .unwrap_or_default();
                println!("{name:<20} {desc}");
            }
        }
    }
    Ok(ended)
}
