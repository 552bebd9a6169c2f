//! The `loam` application: run a scene, check it, resume it. The binary (`src/main.rs`) is a
//! thin command-line layer over [`run_scene`], [`check_scene`] and [`resume`].

pub mod checkpoint;
#[cfg(feature = "mpi")]
pub mod distributed;
pub mod output;
pub mod preview;
pub mod surface;

use anyhow::{Context, Result, bail};
use checkpoint::Checkpoint;
use loam_base::{Real, Vec3};
use output::{Format, FrameData, FrameEntry};
use scene::{Overrides, SceneRunner};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Scenes shipped with loam (`scenes/*.toml`), by name.
pub const BUNDLED: &[(&str, &str)] = &[
    ("dam-break", include_str!("../../../scenes/dam-break.toml")),
    ("dam-break-wcsph", include_str!("../../../scenes/dam-break-wcsph.toml")),
    (
        "hydrostatic-tank",
        include_str!("../../../scenes/hydrostatic-tank.toml"),
    ),
    (
        "soil-pouring-sand",
        include_str!("../../../scenes/soil-pouring-sand.toml"),
    ),
    (
        "soil-pouring-low-cohesion",
        include_str!("../../../scenes/soil-pouring-low-cohesion.toml"),
    ),
    (
        "soil-pouring-clay",
        include_str!("../../../scenes/soil-pouring-clay.toml"),
    ),
    (
        "dam-seepage-erosion",
        include_str!("../../../scenes/dam-seepage-erosion.toml"),
    ),
    ("dam-overtopping", include_str!("../../../scenes/dam-overtopping.toml")),
    (
        "chess-flood-adhesion",
        include_str!("../../../scenes/chess-flood-adhesion.toml"),
    ),
    (
        "chess-flood-no-adhesion",
        include_str!("../../../scenes/chess-flood-no-adhesion.toml"),
    ),
    ("bunny-sand", include_str!("../../../scenes/bunny-sand.toml")),
    (
        "bunny-low-cohesion",
        include_str!("../../../scenes/bunny-low-cohesion.toml"),
    ),
    ("bunny-clay", include_str!("../../../scenes/bunny-clay.toml")),
    (
        "valley-three-dams",
        include_str!("../../../scenes/valley-three-dams.toml"),
    ),
];

/// A wall-clock duration for people: `42 s`, `3.5 min`, `2.1 h`, `6.8 days`, `3.2 years`.
pub fn human_duration(seconds: f64) -> String {
    const UNITS: [(f64, &str); 5] = [
        (365.25 * 86_400.0, "years"),
        (86_400.0, "days"),
        (3_600.0, "h"),
        (60.0, "min"),
        (1.0, "s"),
    ];
    if !seconds.is_finite() {
        return format!("{seconds} s");
    }
    for (size, unit) in UNITS {
        if seconds >= 2.0 * size || size == 1.0 {
            let v = seconds / size;
            return if v < 10.0 {
                format!("{v:.1} {unit}")
            } else {
                format!("{v:.0} {unit}")
            };
        }
    }
    unreachable!("the last unit takes every finite duration")
}

/// The most frames a run writes (a frame rate far above the step rate only repeats states).
pub const MAX_FRAMES: usize = 100_000;

/// The default scene of `loam run`.
pub const DEFAULT_SCENE: &str = "dam-break";

/// Where a scene comes from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneSource {
    /// Path of the scene file (for bundled scenes, `scenes/NAME.toml`); mesh paths are relative to its directory.
    pub path: PathBuf,
    /// The scene text.
    pub text: String,
}

impl SceneSource {
    /// A scene file path, or the name of a bundled scene.
    pub fn resolve(arg: Option<&str>) -> Result<Self> {
        let arg = arg.unwrap_or(DEFAULT_SCENE);
        let path = Path::new(arg);
        if path.exists() {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            return Ok(SceneSource {
                path: path.canonicalize().unwrap_or_else(|_| path.to_path_buf()),
                text,
            });
        }
        let name = arg.trim_end_matches(".toml").rsplit('/').next().unwrap_or(arg);
        match BUNDLED.iter().find(|(n, _)| *n == name) {
            Some((n, text)) => {
                // Meshes of bundled scenes (scenes/assets/) resolve against the checkout's
                // scenes/ folder when it is there, else against ./scenes.
                let checkout = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
                let dir = if checkout.is_dir() {
                    checkout.canonicalize().unwrap_or(checkout)
                } else {
                    PathBuf::from("scenes")
                };
                Ok(SceneSource {
                    path: dir.join(format!("{n}.toml")),
                    text: (*text).to_owned(),
                })
            }
            None => bail!(
                "no scene file `{arg}` and no bundled scene of that name; bundled scenes: {}",
                BUNDLED.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
            ),
        }
    }

    /// Parses and builds the scene.
    pub fn build(&self, overrides: Overrides) -> Result<(scene::SceneFile, scene::BuiltScene)> {
        let file = scene::parse(&self.text, &self.path)?;
        let built = scene::build(&file, &self.path, overrides)?;
        Ok((file, built))
    }
}

/// Where the physics runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The CPU solver (every term).
    #[default]
    Cpu,
    /// The whole step on the GPU through wgpu (a loam built with the `gpu` feature; every term
    /// has a GPU kernel; the experimental intrinsic pore model is refused).
    Gpu,
}

/// Whether this process was started by `mpirun` with more than one rank (Open MPI's
/// `OMPI_COMM_WORLD_SIZE`, or a PMI launcher's `PMI_SIZE`): then `loam run` runs over the
/// ranks. Read before MPI starts, so that a plain `loam run` never starts it.
pub fn launched_over_ranks() -> bool {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .iter()
        .filter_map(|k| std::env::var(k).ok())
        .any(|v| v.trim().parse::<usize>().is_ok_and(|n| n > 1))
}

/// Everything a run is configured with (saved as `run-config.json` for `loam resume`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunOptions {
    /// The scene.
    pub scene: SceneSource,
    /// Output directory.
    pub out: PathBuf,
    /// End time override, s.
    pub until: Option<Real>,
    /// Frames per second override.
    pub fps: Option<Real>,
    /// Output formats.
    pub formats: Vec<Format>,
    /// Particle radius override, m.
    pub particle_radius: Option<Real>,
    /// Particle-count factor.
    pub scale: Option<Real>,
    /// Simulated time between checkpoints, s.
    pub checkpoint_every: Option<Real>,
    /// Write a preview PNG per frame.
    pub preview: bool,
    /// Write the water surface mesh per frame.
    #[serde(default)]
    pub surface: bool,
    /// The surface meshes' format.
    #[serde(default)]
    pub surface_format: surface::SurfaceFormat,
    /// Where the physics runs.
    #[serde(default)]
    pub backend: Backend,
    /// Replace the output of an earlier run in `out` (its frames, previews, surfaces,
    /// checkpoints and run files) instead of refusing the folder.
    #[serde(default)]
    pub overwrite: bool,
}

impl RunOptions {
    fn overrides(&self) -> Overrides {
        Overrides {
            particle_radius: self.particle_radius,
            scale: self.scale,
        }
    }
}

/// Progress reported after each frame.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Frame just written.
    pub frame: usize,
    /// Last frame.
    pub frames: usize,
    /// Simulated time, s.
    pub time: Real,
    /// End time, s.
    pub end_time: Real,
    /// Steps so far.
    pub steps: u64,
    /// Wall seconds so far.
    pub wall: f64,
}

/// What a run did (written as `run.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Scene name.
    pub scene: String,
    /// Active terms (their time is in `stats.term_seconds`).
    pub terms: Vec<&'static str>,
    /// Terms of the scene left out because they would do nothing here, with the reason.
    pub pruned_terms: Vec<PrunedTerm>,
    /// Simulated time reached, s.
    pub sim_time_s: Real,
    /// End time asked for, s.
    pub end_time_s: Real,
    /// Wall time of this process's run, s.
    pub wall_time_s: f64,
    /// Particles per body at the start.
    pub bodies: Vec<scene::build::BodyCount>,
    /// Water particles at the end (emitters add some).
    pub water_particles: usize,
    /// Soil grains.
    pub soil_grains: usize,
    /// Boundary particles.
    pub boundary_particles: usize,
    /// Frames written (this process).
    pub frames_written: usize,
    /// Last frame index.
    pub last_frame: usize,
    /// Worker threads.
    pub threads: usize,
    /// `cpu`, or `gpu: ADAPTER` (the adapter's name, backend and type).
    pub backend: String,
    /// Stopped by an interrupt (SIGINT, SIGTERM) between two steps; the state it reached is in
    /// the checkpoint `interrupt_checkpoint`.
    pub interrupted: bool,
    /// The checkpoint written when the run was interrupted (`loam resume` continues from it).
    pub interrupt_checkpoint: Option<String>,
    /// Resumed from a checkpoint at this time, s.
    pub resumed_from: Option<Real>,
    /// Mean step, s.
    pub dt_mean_s: f64,
    /// Solver statistics: steps, dt min/max, active bound counts, time per stage and per term.
    pub stats: solver::RunStats,
    /// The error that stopped the run, if any.
    pub error: Option<String>,
    /// Wall time spent writing output (frames, surfaces, previews, checkpoints, indices), s: the
    /// stage of the run besides the solver's (`stats.stage_seconds`, the physics).
    pub output_seconds: f64,
    /// The watchdog's warnings (the first of each check; also in `stats.warnings`).
    pub warnings: Vec<solver::watchdog::Warning>,
}

/// A scene term that was not run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PrunedTerm {
    /// The term's id.
    pub term: &'static str,
    /// Why it was left out.
    pub reason: String,
}

fn pruned_terms(solver: &solver::Solver) -> Vec<PrunedTerm> {
    solver
        .pruned_terms()
        .iter()
        .map(|(term, reason)| PrunedTerm {
            term,
            reason: reason.clone(),
        })
        .collect()
}

/// Moves the solver to the backend asked for; returns its description for `run.json`.
fn select_backend(backend: Backend, solver: &mut solver::Solver) -> Result<String> {
    match backend {
        Backend::Cpu => {
            let _ = solver;
            Ok("cpu".into())
        }
        #[cfg(feature = "gpu")]
        Backend::Gpu => Ok(format!("gpu: {}", solver.use_gpu()?)),
        #[cfg(not(feature = "gpu"))]
        Backend::Gpu => bail!(
            "this loam was built without the GPU backend; rebuild it with \
             `cargo build --release -p loam --features gpu` (needs a Vulkan, Metal or DX12 adapter)"
        ),
    }
}

fn checkpoint_name(frame: usize) -> String {
    format!("checkpoint_{frame:05}.bin")
}

/// The checkpoint of a run interrupted after frame `frame` (its state lies between that frame
/// and the next).
fn interrupt_checkpoint_name(frame: usize) -> String {
    format!("checkpoint_{frame:05}_interrupted.bin")
}

/// Runs a scene (or continues it from `resume`), writing frames, previews, checkpoints and
/// `run.json` into `opts.out`. `stop` is polled after each frame (Ctrl-C).
pub fn run_scene(
    opts: &RunOptions,
    resume: Option<Checkpoint>,
    stop: Arc<AtomicBool>,
    mut on_frame: impl FnMut(&Progress),
) -> Result<RunSummary> {
    let wall = Instant::now();
    let (_, built) = opts.scene.build(opts.overrides())?;
    let out = &opts.out;
    let end_time = opts.until.unwrap_or(built.end_time);
    let fps = opts.fps.unwrap_or(built.fps);
    if !(end_time.is_finite() && end_time > 0.0) {
        bail!("the end time must be positive, got {end_time}");
    }
    if !(fps.is_finite() && fps > 0.0) {
        bail!("fps must be positive, got {fps}");
    }
    let frames = (end_time * fps - 1e-9).ceil().max(1.0);
    if frames > MAX_FRAMES as Real {
        bail!(
            "{frames:.0} frames ({fps} per simulated second to t = {end_time} s) are more than {MAX_FRAMES}: lower --fps"
        );
    }
    let frames = frames as usize;
    let (dlo, dhi) = built.domain;
    let radius = built.particle_radius;
    let name = built.name.clone();
    let bodies = built.bodies.clone();
    let mut runner = SceneRunner::new(built)?;
    let backend = select_backend(opts.backend, &mut runner.solver)?;
    runner.solver.set_interrupt(stop.clone());
    // The folder is touched only once the scene has built and the solver accepted it.
    prepare_out_dir(opts, resume.is_some())?;
    let camera = preview::Camera::front(dlo, dhi, 800);
    let boundary_positions: Vec<Vec3> = runner.state.boundary.position.clone();
    let mut index: Vec<FrameEntry> = std::fs::read_to_string(out.join("frames.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    let mut checkpoints = if resume.is_some() {
        checkpoint::read_index(out)?
    } else {
        Vec::new()
    };

    tracing::info!(
        scene = %name,
        water = runner.state.water.len(),
        soil = runner.state.soil.len(),
        boundary = runner.state.boundary.len(),
        terms = ?runner.solver.term_ids(),
        backend = %backend,
        threads = rayon::current_num_threads(),
        frames,
        end_time,
        "run starts"
    );
    // Wall time spent writing output (frames, surfaces, previews, checkpoints, indices), s.
    let mut output_seconds = 0.0;
    let (first_frame, resumed_from) = match resume {
        Some(c) => {
            let t = c.time;
            let state = loam_base::State {
                time: c.time,
                step: c.step,
                water: c.water,
                soil: c.soil,
                boundary: runner.state.boundary.clone(),
            };
            // The remembered wetness first: restoring recomputes the coupling fields from it.
            runner.solver.set_saturation_memory(c.saturation);
            runner.solver.restore_step_memory(&c.solver_memory)?;
            runner.solver.restore_term_history(&c.term_history)?;
            runner.restore(state, c.next_emission, c.next_id);
            index.retain(|e| e.frame <= c.frame as usize);
            checkpoints.retain(|e| e.frame <= c.frame);
            (c.frame as usize + 1, Some(t))
        }
        None => {
            runner.solver.refresh_fluid_fields(&runner.state);
            index.clear();
            let t = Instant::now();
            if opts.formats.contains(&Format::Vtk) {
                output::write_boundary(out, &runner.state.boundary, radius)?;
            }
            let entry = write_all(
                out,
                0,
                FrameSource::of(&runner),
                opts,
                opts.preview.then_some((&camera, &boundary_positions, radius)),
                radius,
            )?;
            index.push(entry);
            output::write_index(out, &index)?;
            output_seconds += t.elapsed().as_secs_f64();
            (1, None)
        }
    };

    let mut summary = RunSummary {
        scene: name,
        terms: runner.solver.term_ids(),
        pruned_terms: pruned_terms(&runner.solver),
        sim_time_s: runner.state.time,
        end_time_s: end_time,
        wall_time_s: 0.0,
        bodies,
        water_particles: 0,
        soil_grains: runner.state.soil.len(),
        boundary_particles: runner.state.boundary.len(),
        frames_written: usize::from(resumed_from.is_none()),
        last_frame: first_frame.saturating_sub(1),
        threads: rayon::current_num_threads(),
        backend,
        interrupted: false,
        interrupt_checkpoint: None,
        resumed_from,
        dt_mean_s: 0.0,
        stats: Default::default(),
        error: None,
        output_seconds: 0.0,
        warnings: Vec::new(),
    };
    let mut next_checkpoint = opts
        .checkpoint_every
        .map(|dt| (runner.state.time / dt).floor() * dt + dt);
    for k in first_frame..=frames {
        let t = (k as Real / fps).min(end_time);
        if let Err(e) = runner.advance_to(t) {
            if matches!(e, solver::SolverError::Interrupted { .. }) {
                summary.interrupted = true;
                break;
            }
            summary.error = Some(e.to_string());
            finish(out, &mut summary, &runner, wall, output_seconds)?;
            return Err(
                anyhow::Error::new(e).context(format!("simulating frame {k} (the frames before it are complete)"))
            );
        }
        let t = Instant::now();
        index.push(write_all(
            out,
            k,
            FrameSource::of(&runner),
            opts,
            opts.preview.then_some((&camera, &boundary_positions, radius)),
            radius,
        )?);
        output::write_index(out, &index)?;
        summary.frames_written += 1;
        summary.last_frame = k;
        if let Some(tc) = next_checkpoint
            && runner.state.time >= tc - 1e-9
        {
            write_checkpoint(out, &checkpoint_name(k), &mut runner, k, &mut checkpoints)?;
            let every = opts.checkpoint_every.unwrap_or(Real::INFINITY);
            next_checkpoint = Some(tc + every * ((runner.state.time - tc) / every).floor().max(0.0) + every);
        }
        output_seconds += t.elapsed().as_secs_f64();
        tracing::debug!(
            frame = k,
            time = runner.state.time,
            steps = runner.solver.stats().steps,
            write_s = t.elapsed().as_secs_f64(),
            "frame written"
        );
        on_frame(&Progress {
            frame: k,
            frames,
            time: runner.state.time,
            end_time,
            steps: runner.solver.stats().steps,
            wall: wall.elapsed().as_secs_f64(),
        });
        if stop.load(Ordering::SeqCst) && k < frames {
            summary.interrupted = true;
            break;
        }
    }
    if summary.interrupted {
        // The state after the last whole step, whatever frame it is in: `loam resume`
        // continues from it, bit for bit.
        let name = interrupt_checkpoint_name(summary.last_frame);
        write_checkpoint(out, &name, &mut runner, summary.last_frame, &mut checkpoints)?;
        summary.interrupt_checkpoint = Some(name);
    }
    finish(out, &mut summary, &runner, wall, output_seconds)?;
    Ok(summary)
}

/// Writes the runner's checkpoint after frame `frame` as `name` and lists it in the run's
/// checkpoint index (the only checkpoints `loam resume` takes).
fn write_checkpoint(
    out: &Path,
    name: &str,
    runner: &mut SceneRunner,
    frame: usize,
    index: &mut Vec<checkpoint::IndexEntry>,
) -> Result<()> {
    let c = capture(runner, frame)?;
    output::write_atomic(&out.join(name), &c.to_bytes())?;
    tracing::info!(file = name, time = c.time, step = c.step, "checkpoint written");
    index.retain(|e| e.file != name);
    index.push(checkpoint::IndexEntry {
        file: name.to_owned(),
        time: c.time,
        frame: c.frame,
        step: c.step,
    });
    checkpoint::write_index(out, index)
}

/// Creates the output folder; for a new run, refuses one that holds an earlier run's output
/// (unless `overwrite`, which removes it first) and writes `run-config.json` (what `loam resume`
/// needs).
fn prepare_out_dir(opts: &RunOptions, resuming: bool) -> Result<()> {
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if resuming {
        return Ok(());
    }
    let existing = output::earlier_output(out)?;
    if !existing.is_empty() && !opts.overwrite {
        let resumable = checkpoint::read_index(out)
            .ok()
            .and_then(|index| index.last().cloned())
            .filter(|_| out.join("run-config.json").is_file());
        // Whether that run reached its end (then only a later `--until` continues it).
        let finished = std::fs::read_to_string(out.join("run.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|r| Some(r["sim_time_s"].as_f64()? >= r["end_time_s"].as_f64()? - 1e-9))
            .unwrap_or(false);
        let resume = match resumable {
            Some(c) if finished => format!(
                "; or continue that run past its end with `loam resume {} --until T` (its checkpoint at t = {:.4} s)",
                out.display(),
                c.time
            ),
            Some(c) => format!(
                "; or continue that run with `loam resume {}` (its checkpoint at t = {:.4} s)",
                out.display(),
                c.time
            ),
            None => " (it left no checkpoint to resume from)".to_owned(),
        };
        bail!(
            "{} already holds the output of an earlier run ({}); loam never overwrites output: choose another \
             --out, or pass --overwrite to replace it{resume}",
            out.display(),
            output::describe_files(&existing),
        );
    }
    for f in &existing {
        std::fs::remove_file(f).with_context(|| format!("removing {} (--overwrite)", f.display()))?;
    }
    output::write_atomic(
        &out.join("run-config.json"),
        serde_json::to_string_pretty(opts)?.as_bytes(),
    )
}

/// The checkpoint of the runner's state after frame `frame` (the GPU backend's contact
/// history is read back from the device).
fn capture(runner: &mut SceneRunner, frame: usize) -> Result<Checkpoint> {
    Ok(Checkpoint {
        time: runner.state.time,
        step: runner.state.step,
        frame: frame as u64,
        next_id: runner.next_id,
        next_emission: runner.next_emission.clone(),
        water: runner.state.water.clone(),
        soil: runner.state.soil.clone(),
        saturation: runner.solver.saturation_memory().to_vec(),
        solver_memory: runner.solver.step_memory(),
        term_history: runner.solver.term_history()?,
    })
}

/// Completes the summary (its statistics and the output's wall time) and writes `run.json`.
fn finish(out: &Path, s: &mut RunSummary, runner: &SceneRunner, wall: Instant, output_seconds: f64) -> Result<()> {
    s.sim_time_s = runner.state.time;
    s.wall_time_s = wall.elapsed().as_secs_f64();
    s.water_particles = runner.state.water.len();
    s.soil_grains = runner.state.soil.len();
    s.stats = runner.solver.stats().clone();
    s.output_seconds = output_seconds;
    s.warnings = s.stats.warnings.clone();
    s.dt_mean_s = s.stats.dt_mean();
    output::write_atomic(&out.join("run.json"), serde_json::to_string_pretty(s)?.as_bytes())
}

/// What a frame shows: the state and the fields of the step that led to it.
struct FrameSource<'a> {
    state: &'a loam_base::State,
    fluid: &'a loam_base::term::FluidFields,
    coupling: &'a loam_base::term::CouplingFields,
}

impl<'a> FrameSource<'a> {
    fn of(runner: &'a SceneRunner) -> Self {
        FrameSource {
            state: &runner.state,
            fluid: runner.solver.fluid_fields(),
            coupling: runner.solver.coupling_fields(),
        }
    }
}

fn write_all(
    out: &Path,
    k: usize,
    frame: FrameSource<'_>,
    opts: &RunOptions,
    preview: Option<(&preview::Camera, &Vec<Vec3>, Real)>,
    radius: Real,
) -> Result<FrameEntry> {
    let state = frame.state;
    let data = FrameData::new(state, frame.fluid, frame.coupling);
    let mut files = output::write_frame(out, k, &data, &opts.formats)?;
    if opts.surface {
        let mesh = surface::reconstruct(&state.water.position, radius)?;
        let format = opts.surface_format;
        let name = format!("surface_{k:05}.{}", format.extension());
        output::write_atomic(&out.join(&name), &mesh.encode(format)?)?;
        files.push(name);
    }
    if let Some((cam, boundary, radius)) = preview {
        let rgb = preview::render(cam, &state.water.position, &state.soil.position, boundary, radius);
        let name = format!("preview_{k:05}.png");
        output::write_atomic(&out.join(&name), &preview::png_bytes(cam.size, &rgb))?;
        files.push(name);
    }
    Ok(FrameEntry {
        frame: k,
        time: state.time,
        files,
    })
}

/// The options of the run in `dir` (its `run-config.json`), writing into `dir`, to `until`
/// when given: what `loam resume` continues with.
pub fn read_run_options(dir: &Path, until: Option<Real>) -> Result<RunOptions> {
    let cfg = dir.join("run-config.json");
    let text = std::fs::read_to_string(&cfg).with_context(|| {
        format!(
            "{} has no run-config.json: is it a loam output directory?",
            dir.display()
        )
    })?;
    let mut opts: RunOptions = serde_json::from_str(&text).with_context(|| format!("reading {}", cfg.display()))?;
    opts.out = dir.to_path_buf();
    if until.is_some() {
        opts.until = until;
    }
    Ok(opts)
}

/// Continues the run in `dir` from its latest checkpoint, optionally to a later end time.
pub fn resume(
    dir: &Path,
    until: Option<Real>,
    stop: Arc<AtomicBool>,
    on_frame: impl FnMut(&Progress),
) -> Result<RunSummary> {
    let opts = read_run_options(dir, until)?;
    let index = checkpoint::read_index(dir)?;
    let latest = index.last().with_context(|| {
        format!(
            "{} holds no checkpoint of its run: run with --checkpoint-every T, or interrupt a run (Ctrl-C) to leave one",
            dir.display()
        )
    })?;
    let c = Checkpoint::read(&dir.join(&latest.file))?;
    if c.step != latest.step || c.frame != latest.frame {
        bail!(
            "checkpoint {} is not the one its run wrote (step {}, frame {} in checkpoints.json; the file has step {}, frame {})",
            dir.join(&latest.file).display(),
            latest.step,
            latest.frame,
            c.step,
            c.frame
        );
    }
    let (_, built) = opts.scene.build(opts.overrides())?;
    let end_time = opts.until.unwrap_or(built.end_time);
    if end_time <= c.time {
        bail!(
            "the checkpoint {} is at t = {:.6} s, already at or past the end time {end_time} s{}: pass `--until` a later time",
            latest.file,
            c.time,
            if until.is_some() { " given by --until" } else { "" }
        );
    }
    // Frames, previews and surfaces after the checkpoint are superseded by the resumed run.
    let frame = c.frame as usize;
    for f in output::existing_frames(dir) {
        let later = f
            .file_name()
            .and_then(|s| output::frame_number(&s.to_string_lossy()))
            .is_some_and(|k| k > frame);
        if later {
            std::fs::remove_file(&f).with_context(|| format!("removing {}", f.display()))?;
        }
    }
    run_scene(&opts, Some(c), stop, on_frame)
}

/// What `loam check` reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckReport {
    /// Scene name.
    pub scene: String,
    /// Particle radius, m.
    pub particle_radius: Real,
    /// Particles per body.
    pub bodies: Vec<scene::build::BodyCount>,
    /// Emitters and their rates (particles/s).
    pub emitters: Vec<(String, f64)>,
    /// Active terms.
    pub terms: Vec<&'static str>,
    /// Terms left out, with the reason.
    pub pruned_terms: Vec<PrunedTerm>,
    /// The first adaptive time step, s.
    pub initial_dt: Real,
    /// The bound that sets it.
    pub initial_bound: &'static str,
    /// The water's speed while it flows that the expected step assumes, `√(2 g H)` with `H`
    /// the height of the water (m/s; 0 without water).
    pub expected_speed: Real,
    /// The expected step while the scene flows, s: the smallest of the water's bounds at
    /// `expected_speed`, the soil's static bounds (or, when the grains take sub-steps,
    /// `max_soil_substeps` of them) and `max_dt`.
    pub expected_dt: Real,
    /// The bound that sets it.
    pub expected_bound: &'static str,
    /// The grains' sub-steps in each expected step (1: they step with the water).
    pub expected_soil_substeps: u32,
    /// The soil bound that sets the sub-steps, when there are more than one.
    pub expected_soil_bound: Option<&'static str>,
    /// Wall time of one step, measured over the trial steps on this machine, s.
    pub seconds_per_step: f64,
    /// Estimated wall time per simulated second at the expected step, s
    /// (`seconds_per_step / expected_dt`).
    pub wall_seconds_per_simulated_second: f64,
    /// Estimated peak memory, bytes.
    pub memory_bytes: f64,
    /// Memory available now, bytes.
    pub available_bytes: Option<f64>,
    /// End time, s.
    pub end_time: Real,
    /// What the run is likely to trip over (the watchdog's checks, before the run).
    pub warnings: Vec<String>,
}

/// Builds a scene and takes one trial step on a copy of its state.
pub fn check_scene(source: &SceneSource, overrides: Overrides) -> Result<CheckReport> {
    let (_, built) = source.build(overrides)?;
    let memory_bytes = built.memory_estimate();
    let available_bytes = scene::build::available_memory();
    if let Some(avail) = available_bytes
        && memory_bytes > avail
    {
        bail!(
            "the run would need about {:.1} GiB but {:.1} GiB are available; raise the particle radius or lower --scale",
            memory_bytes / 2f64.powi(30),
            avail / 2f64.powi(30)
        );
    }
    let report = CheckReport {
        scene: built.name.clone(),
        particle_radius: built.particle_radius,
        bodies: built.bodies.clone(),
        emitters: built
            .emitters
            .iter()
            .map(|e| (e.name.clone(), e.rate(2.0 * built.particle_radius)))
            .collect(),
        terms: Vec::new(),
        pruned_terms: Vec::new(),
        initial_dt: 0.0,
        initial_bound: "",
        expected_speed: 0.0,
        expected_dt: 0.0,
        expected_bound: "",
        expected_soil_substeps: 1,
        expected_soil_bound: None,
        seconds_per_step: 0.0,
        wall_seconds_per_simulated_second: 0.0,
        memory_bytes,
        available_bytes,
        end_time: built.end_time,
        warnings: Vec::new(),
    };
    let mut runner = SceneRunner::new(built)?;
    let step = runner.solver.step(&mut runner.state)?;
    let (expected_speed, expected) = expected_step(&runner);
    // The wall time of a step: a few trial steps on this machine (a step's cost hardly depends
    // on the flow; its length does, hence the expected step above).
    let trial = std::time::Instant::now();
    let trial_steps = 3;
    for _ in 0..trial_steps {
        runner.solver.step(&mut runner.state)?;
    }
    let seconds_per_step = trial.elapsed().as_secs_f64() / trial_steps as f64;
    let mut warnings = Vec::new();
    if let Some(w) = runner.solver.water()
        && runner.solver.term_ids().contains(&"sph.wcsph")
        && w.speed_of_sound < 10.0 * expected_speed
    {
        warnings.push(format!(
            "speed_of_sound = {} m/s is below 10 √(2 g H) = {:.1} m/s for this scene's water height: the flow will \
             reach Mach {:.2} and the watchdog will warn above Mach {} and stop above {}; raise it or use `sph.dfsph`",
            w.speed_of_sound,
            10.0 * expected_speed,
            expected_speed / w.speed_of_sound,
            solver::watchdog::MACH_WARN,
            solver::watchdog::MACH_STOP
        ));
    }
    Ok(CheckReport {
        warnings,
        terms: runner.solver.term_ids(),
        pruned_terms: pruned_terms(&runner.solver),
        initial_dt: step.dt,
        initial_bound: step.active_bound,
        expected_speed,
        expected_dt: expected.dt,
        expected_bound: expected.bound,
        expected_soil_substeps: expected.soil_substeps,
        expected_soil_bound: expected.soil_bound,
        seconds_per_step,
        wall_seconds_per_simulated_second: seconds_per_step / expected.dt,
        ..report
    })
}

/// The speed `√(2 g H)` of water falling the height `H` of the scene's water (m/s), and the
/// step the solver's bounds allow at it (with the soil's static bounds, its sub-steps and
/// `max_dt`).
fn expected_step(runner: &SceneRunner) -> (Real, solver::ExpectedStep) {
    let water = &runner.state.water.position;
    let height =
        water.iter().map(|x| x.z).fold(Real::MIN, Real::max) - water.iter().map(|x| x.z).fold(Real::MAX, Real::min);
    let g = runner.solver.settings().gravity().norm();
    let speed = if water.is_empty() {
        0.0
    } else {
        (2.0 * g * height.max(0.0)).sqrt()
    };
    (speed, runner.solver.expected_step(&runner.state, speed))
}

#[cfg(test)]
mod tests {
    use super::human_duration;

    #[test]
    fn durations_read_as_people_say_them() {
        assert_eq!(human_duration(42.0), "42 s");
        assert_eq!(human_duration(0.25), "0.2 s");
        assert_eq!(human_duration(210.0), "3.5 min");
        assert_eq!(human_duration(7_560.0), "2.1 h");
        assert_eq!(human_duration(6.8 * 86_400.0), "6.8 days");
        assert_eq!(human_duration(100.0 * 365.25 * 86_400.0), "100 years");
    }
}
