//! What ranks exchange over MPI (feature `mpi`, issue 16 in progress): the ghosts a rank's
//! part needs, as the particle records of `solver::decomposition`, and the owned particles'
//! results gathered on rank 0. Sent as f64 numbers: a record is
//! [`solver::decomposition::RECORD_NUMBERS`] of them. [`MpiRanks`] is the
//! [`solver::distributed::Collective`] a [`solver::distributed::RankRun`] runs over.

use loam_base::Real;
use mpi::Count;
use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use solver::SolverError;
use solver::distributed::Collective;

/// The ranks of `MPI_COMM_WORLD` as a [`Collective`] (MPI must be initialized, and stay so
/// while it is used). It holds no handle: each operation takes the world communicator anew.
#[derive(Debug, Clone, Copy)]
pub struct MpiRanks {
    rank: usize,
    size: usize,
}

impl MpiRanks {
    /// This process's place in `MPI_COMM_WORLD`.
    pub fn world() -> Self {
        let world = SimpleCommunicator::world();
        MpiRanks {
            rank: world.rank() as usize,
            size: world.size() as usize,
        }
    }
}

impl Collective for MpiRanks {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn exchange(&self, outgoing: Vec<Vec<f64>>) -> Result<Vec<Vec<f64>>, SolverError> {
        if outgoing.len() != self.size {
            return Err(SolverError::Ranks(format!(
                "{} messages for {} ranks",
                outgoing.len(),
                self.size
            )));
        }
        Ok(exchange(&SimpleCommunicator::world(), &outgoing))
    }

    /// `MPI_Allreduce` with `MPI_MIN`.
    fn min(&self, value: f64) -> Result<f64, SolverError> {
        let mut global = f64::INFINITY;
        SimpleCommunicator::world().all_reduce_into(&value, &mut global, SystemOperation::min());
        Ok(global)
    }

    /// Prints `why` and ends every rank (`MPI_Abort`): a rank waiting in a collective cannot
    /// be told otherwise.
    fn abort(&self, why: &str) {
        eprintln!("error: rank {}: {why}", self.rank);
        SimpleCommunicator::world().abort(1)
    }
}

/// The offsets of consecutive blocks of `counts` numbers.
fn offsets(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |at, &n| {
            let start = *at;
            *at += n;
            Some(start)
        })
        .collect()
}

/// Sends `outgoing[q]` to each rank `q` (nothing to itself) and returns what each rank sent
/// this one, by rank: one count exchange (`MPI_Alltoall`), then the numbers
/// (`MPI_Alltoallv`).
pub fn exchange(world: &SimpleCommunicator, outgoing: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let size = world.size() as usize;
    assert_eq!(outgoing.len(), size, "one message per rank");
    let send_counts: Vec<Count> = outgoing.iter().map(|m| m.len() as Count).collect();
    let mut receive_counts = vec![0 as Count; size];
    world.all_to_all_into(&send_counts[..], &mut receive_counts[..]);
    let send: Vec<f64> = outgoing.concat();
    let mut received = vec![0.0; receive_counts.iter().map(|&n| n as usize).sum()];
    let (send_at, receive_at) = (offsets(&send_counts), offsets(&receive_counts));
    {
        let out = Partition::new(&send[..], &send_counts[..], &send_at[..]);
        let mut into = PartitionMut::new(&mut received[..], &receive_counts[..], &receive_at[..]);
        world.all_to_all_varcount_into(&out, &mut into);
    }
    receive_at
        .iter()
        .zip(&receive_counts)
        .map(|(&at, &n)| received[at as usize..(at + n) as usize].to_vec())
        .collect()
}

/// Every rank's `numbers`, concatenated in rank order on rank 0 (`None` on the others).
pub fn gather_on_root(world: &SimpleCommunicator, numbers: &[f64]) -> Option<Vec<f64>> {
    let root = world.process_at_rank(0);
    let count = numbers.len() as Count;
    if world.rank() == 0 {
        let mut counts = vec![0 as Count; world.size() as usize];
        root.gather_into_root(&count, &mut counts[..]);
        let mut all = vec![0.0; counts.iter().map(|&n| n as usize).sum()];
        let at = offsets(&counts);
        {
            let mut into = PartitionMut::new(&mut all[..], &counts[..], &at[..]);
            root.gather_varcount_into_root(numbers, &mut into);
        }
        Some(all)
    } else {
        root.gather_into(&count);
        root.gather_varcount_into(numbers);
        None
    }
}

/// One rank's share of a run over ranks, in `run.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RankSummary {
    /// The rank.
    pub rank: usize,
    /// Water particles it owned at the end.
    pub water_particles: usize,
    /// Grains it owned at the end.
    pub soil_grains: usize,
    /// Ghosts its last part held.
    pub ghosts: usize,
    /// Wall time in its steps, communication included, s.
    pub step_seconds: f64,
    /// Wall time in communication (exchanges, reductions, waiting for the slowest rank), s.
    pub communication_seconds: f64,
    /// Bytes it sent to the other ranks.
    pub bytes_sent: u64,
    /// The largest `|ρ/ρ0 − 1|` of its own water after the last step (0 without water).
    pub density_deviation: f64,
}

/// What a run over ranks did (`run.json`, written by rank 0).
#[derive(Debug, Clone, serde::Serialize)]
pub struct RanksRunSummary {
    /// Scene name.
    pub scene: String,
    /// The number of ranks.
    pub ranks: usize,
    /// Worker threads per rank.
    pub threads_per_rank: usize,
    /// Simulated time reached, s.
    pub sim_time_s: Real,
    /// Steps taken.
    pub steps: usize,
    /// Wall time, s (rank 0).
    pub wall_time_s: f64,
    /// Wall time rank 0 spent writing output, s.
    pub output_seconds: f64,
    /// Water particles at the end, over all ranks.
    pub water_particles: usize,
    /// Grains at the end, over all ranks.
    pub soil_grains: usize,
    /// Frames written.
    pub frames_written: usize,
    /// Emitter slots left out because water was there.
    pub emission_blocked: u64,
    /// How often the ranks were cut anew (their measured costs more than 10 % uneven at a
    /// reorder step), and the imbalance when last looked at.
    pub rebalances: u64,
    /// The largest rank cost over the mean when the balance was last looked at.
    pub last_imbalance: Real,
    /// Each rank's share.
    pub per_rank: Vec<RankSummary>,
}

/// `loam run` under `mpirun -n N` (N > 1): the scene split over the ranks by particle count,
/// each rank stepping its part ([`scene::run::RankedRunner`] over [`MpiRanks`]). VTK frames are
/// parallel VTK: each rank writes its piece, rank 0 the `.pvtu` listing them (in `frames.pvd`).
/// Rank 0 writes the other formats, the previews and the surfaces from the particles gathered
/// from every rank, and `run.json` with each rank's counts, times and communication. Returns the summary on rank 0. Refused, with
/// the reason, for what does not run over ranks yet: the GPU backend. With `resume`, it goes on
/// from the latest checkpoint in `opts.out` (one file a rank, listed in
/// `rank-checkpoints.json`), over as many ranks as wrote it.
pub fn run_over_ranks(
    opts: &crate::RunOptions,
    resume: bool,
    mut on_frame: impl FnMut(&crate::Progress),
) -> anyhow::Result<Option<RanksRunSummary>> {
    use anyhow::{Context, bail};
    let wall = std::time::Instant::now();
    let ranks = MpiRanks::world();
    let (_, built) = opts.scene.build(opts.overrides())?;
    let not_yet = |what: &str| format!("{what} does not run over several ranks yet (issue 16): run it without mpirun");
    if opts.backend == crate::Backend::Gpu {
        bail!(not_yet("--backend gpu"));
    }
    let end_time = opts.until.unwrap_or(built.end_time);
    let fps = opts.fps.unwrap_or(built.fps);
    if !(end_time.is_finite() && end_time > 0.0 && fps.is_finite() && fps > 0.0) {
        bail!("the end time and fps must be positive, got {end_time} s and {fps}");
    }
    let frames = (end_time * fps - 1e-9).ceil().max(1.0) as usize;
    if frames > crate::MAX_FRAMES {
        bail!("{frames} frames are more than {}: lower --fps", crate::MAX_FRAMES);
    }
    let collective: std::sync::Arc<dyn Collective> = std::sync::Arc::new(ranks);
    let mut runner = scene::run::RankedRunner::new(&built, collective)?;
    let (lo, hi) = built.domain;
    let root = ranks.rank() == 0;
    let radius = built.particle_radius;
    let camera = crate::preview::Camera::front(lo, hi, 800);
    let boundary: Vec<loam_base::Vec3> = built.state.boundary.position.clone();
    let mut index = Vec::new();
    let mut output_seconds = 0.0;
    // VTK frames are written as pieces, one a rank, and a `.pvtu` listing them; the other
    // formats, the previews and the surfaces from the particles gathered on rank 0.
    let vtk = opts.formats.contains(&crate::output::Format::Vtk);
    let gathered_opts = crate::RunOptions {
        formats: opts
            .formats
            .iter()
            .copied()
            .filter(|f| *f != crate::output::Format::Vtk)
            .collect(),
        ..opts.clone()
    };
    let gather = !gathered_opts.formats.is_empty() || opts.preview || opts.surface;
    let (me, size) = (ranks.rank(), ranks.size());
    let pvtu = |k: usize, pieces: usize| -> anyhow::Result<String> {
        let names: Vec<String> = (0..pieces).map(|r| crate::output::piece_name(k, r)).collect();
        let name = format!("frame_{k:05}.pvtu");
        crate::output::write_atomic(&opts.out.join(&name), &crate::output::pvtu(&names))?;
        Ok(name)
    };
    let write_gathered = |k: usize, frame: crate::FrameSource<'_>| -> anyhow::Result<Vec<String>> {
        let preview = opts.preview.then_some((&camera, &boundary, radius));
        Ok(crate::write_all(&opts.out, k, frame, &gathered_opts, preview, radius)?.files)
    };
    let prepared = if root {
        crate::prepare_out_dir(opts, resume)
    } else {
        Ok(())
    };
    if runner.run.collective().min(if prepared.is_ok() { 1.0 } else { 0.0 })? < 1.0 {
        prepared?;
        bail!("rank 0 could not prepare the output folder {}", opts.out.display());
    }
    let mut checkpoints = if resume {
        read_rank_checkpoints(&opts.out)?
    } else {
        Vec::new()
    };
    let first_frame = match checkpoints.last().filter(|_| resume) {
        Some(c) => {
            if c.ranks != ranks.size() {
                bail!(
                    "the checkpoint of frame {} was written by a run over {} ranks: resume it with `mpirun -n {}` (a run over ranks does not redistribute)",
                    c.frame,
                    c.ranks,
                    c.ranks
                );
            }
            let file = opts.out.join(rank_checkpoint_name(c.frame, ranks.rank()));
            runner
                .restore(&read_numbers(&file)?)
                .with_context(|| format!("resuming from {}", file.display()))?;
            if root {
                index = serde_json::from_str(&std::fs::read_to_string(opts.out.join("frames.json"))?)?;
                index.retain(|e: &crate::output::FrameEntry| e.frame <= c.frame);
            }
            c.frame + 1
        }
        None if resume => bail!(
            "{} holds no checkpoint of a run over ranks: run with --checkpoint-every T",
            opts.out.display()
        ),
        None => 1,
    };
    let mut next_checkpoint = opts.checkpoint_every.map(|dt| (runner.time() / dt).floor() * dt + dt);
    if root && !resume {
        let t = std::time::Instant::now();
        let mut whole = built.state.clone();
        let mut solver = solver::Solver::new(&built.config, &mut whole)?;
        solver.refresh_fluid_fields(&whole);
        let frame = || crate::FrameSource {
            state: &whole,
            fluid: solver.fluid_fields(),
            coupling: solver.coupling_fields(),
        };
        let mut files = write_gathered(0, frame())?;
        if vtk {
            crate::output::write_boundary(&opts.out, &whole.boundary, radius)?;
            let data = crate::output::FrameData::new(&whole, solver.fluid_fields(), solver.coupling_fields());
            crate::output::write_atomic(
                &opts.out.join(crate::output::piece_name(0, 0)),
                &crate::output::vtu(&data),
            )?;
            files.insert(0, pvtu(0, 1)?);
        }
        index.push(crate::output::FrameEntry {
            frame: 0,
            time: whole.time,
            files,
        });
        crate::output::write_index(&opts.out, &index)?;
        output_seconds += t.elapsed().as_secs_f64();
    }
    let (mut steps, mut step_seconds) = (0, 0.0);
    for k in first_frame..=frames {
        let t = std::time::Instant::now();
        steps += runner.advance_to((k as Real / fps).min(end_time))?;
        step_seconds += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let mut files = Vec::new();
        if vtk {
            let piece = runner.run.local_frame()?;
            let data = crate::output::FrameData::new(&piece.state, &piece.fluid, &piece.coupling);
            crate::output::write_atomic(
                &opts.out.join(crate::output::piece_name(k, me)),
                &crate::output::vtu(&data),
            )
            .with_context(|| format!("rank {me}: writing its piece of frame {k}"))?;
            if root {
                files.push(pvtu(k, size)?);
            }
        }
        if gather && let Some(g) = runner.run.gather()? {
            let frame = crate::FrameSource {
                state: &g.state,
                fluid: &g.fluid,
                coupling: &g.coupling,
            };
            files.extend(write_gathered(k, frame).with_context(|| format!("writing frame {k}"))?);
        }
        if let Some(tc) = next_checkpoint
            && runner.time() >= tc - 1e-9
        {
            // Every rank its own file; rank 0 lists the checkpoint once all are written.
            let file = opts.out.join(rank_checkpoint_name(k, me));
            let written = write_numbers(&file, &runner.snapshot());
            if runner.run.collective().min(if written.is_ok() { 1.0 } else { 0.0 })? < 1.0 {
                written.with_context(|| format!("rank {me}: writing {}", file.display()))?;
                bail!("another rank could not write its checkpoint of frame {k}");
            }
            if root {
                checkpoints.push(RankCheckpoint {
                    frame: k,
                    time: runner.time(),
                    ranks: size,
                });
                crate::output::write_atomic(
                    &opts.out.join(RANK_CHECKPOINTS),
                    serde_json::to_string_pretty(&checkpoints)?.as_bytes(),
                )?;
            }
            let every = opts.checkpoint_every.unwrap_or(Real::INFINITY);
            next_checkpoint = Some(tc + every * ((runner.time() - tc) / every).floor().max(0.0) + every);
        }
        if root {
            index.push(crate::output::FrameEntry {
                frame: k,
                time: runner.time(),
                files,
            });
            crate::output::write_index(&opts.out, &index)?;
            output_seconds += t.elapsed().as_secs_f64();
            on_frame(&crate::Progress {
                frame: k,
                frames,
                time: runner.time(),
                end_time,
                steps: steps as u64,
                wall: wall.elapsed().as_secs_f64(),
            });
        }
    }
    let Some(per_rank) = gather_shares(&runner.run, step_seconds) else {
        return Ok(None);
    };
    let summary = RanksRunSummary {
        scene: built.name.clone(),
        ranks: per_rank.len(),
        threads_per_rank: rayon::current_num_threads(),
        sim_time_s: runner.time(),
        steps,
        wall_time_s: wall.elapsed().as_secs_f64(),
        output_seconds,
        water_particles: per_rank.iter().map(|r| r.water_particles).sum(),
        soil_grains: per_rank.iter().map(|r| r.soil_grains).sum(),
        frames_written: index.len(),
        emission_blocked: runner.emission_blocked,
        rebalances: runner.run.rebalances().0,
        last_imbalance: runner.run.rebalances().1,
        per_rank,
    };
    crate::output::write_atomic(
        &opts.out.join("run.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok(Some(summary))
}

/// The index of a run over ranks' checkpoints (rank 0 writes it once every rank's file is).
pub const RANK_CHECKPOINTS: &str = "rank-checkpoints.json";

/// A checkpoint of a run over ranks, in [`RANK_CHECKPOINTS`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RankCheckpoint {
    /// The frame after which it was taken.
    pub frame: usize,
    /// Simulated time, s.
    pub time: Real,
    /// The number of ranks that wrote it (one file each).
    pub ranks: usize,
}

/// Rank `rank`'s checkpoint file after frame `frame`.
pub fn rank_checkpoint_name(frame: usize, rank: usize) -> String {
    format!("checkpoint_{frame:05}_rank_{rank:04}.bin")
}

/// The first bytes of a rank's checkpoint file.
const RANK_CHECKPOINT_MAGIC: &[u8; 8] = b"LOAMRNK1";

/// Writes `numbers` to `path` atomically: the magic, their count, then each as little-endian f64.
fn write_numbers(path: &std::path::Path, numbers: &[Real]) -> anyhow::Result<()> {
    let mut bytes = Vec::with_capacity(16 + 8 * numbers.len());
    bytes.extend_from_slice(RANK_CHECKPOINT_MAGIC);
    bytes.extend_from_slice(&(numbers.len() as u64).to_le_bytes());
    for x in numbers {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    crate::output::write_atomic(path, &bytes)
}

/// Reads what [`write_numbers`] wrote; an error naming the file for anything else.
fn read_numbers(path: &std::path::Path) -> anyhow::Result<Vec<Real>> {
    use anyhow::Context;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let body = bytes
        .strip_prefix(RANK_CHECKPOINT_MAGIC.as_slice())
        .filter(|b| b.len() >= 8)
        .with_context(|| format!("{} is not a loam rank checkpoint", path.display()))?;
    let (count, numbers) = body.split_at(8);
    let count = u64::from_le_bytes(count.try_into().expect("8 bytes")) as usize;
    if numbers.len() != 8 * count {
        anyhow::bail!(
            "{} is cut short ({} of {} numbers)",
            path.display(),
            numbers.len() / 8,
            count
        );
    }
    Ok(numbers
        .chunks_exact(8)
        .map(|c| Real::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

/// The checkpoints of a run over ranks in `dir` (none: empty).
fn read_rank_checkpoints(dir: &std::path::Path) -> anyhow::Result<Vec<RankCheckpoint>> {
    use anyhow::Context;
    let path = dir.join(RANK_CHECKPOINTS);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).with_context(|| format!("reading {}", path.display())),
        Err(_) => Ok(Vec::new()),
    }
}

/// Every rank's [`RankSummary`] on rank 0 (`None` on the others), with `step_seconds` its wall
/// time in steps and its own particles' largest density deviation.
pub fn gather_shares(run: &solver::distributed::RankRun, step_seconds: f64) -> Option<Vec<RankSummary>> {
    let c = run.communication();
    let rest = run.solver().water().map_or(0.0, |w| w.rest_density);
    let deviation = run.local_frame().ok().map_or(0.0, |f| {
        f.fluid.density.iter().fold(0.0, |m: f64, d| m.max(d / rest - 1.0))
    });
    let mine = [
        run.owned().water.len() as f64,
        run.owned().soil.len() as f64,
        run.ghost_count() as f64,
        step_seconds,
        c.seconds,
        c.bytes_sent as f64,
        if rest > 0.0 { deviation } else { 0.0 },
    ];
    let all = gather_on_root(&SimpleCommunicator::world(), &mine)?;
    Some(
        all.chunks_exact(mine.len())
            .enumerate()
            .map(|(rank, r)| RankSummary {
                rank,
                water_particles: r[0] as usize,
                soil_grains: r[1] as usize,
                ghosts: r[2] as usize,
                step_seconds: r[3],
                communication_seconds: r[4],
                bytes_sent: r[5] as u64,
                density_deviation: r[6],
            })
            .collect(),
    )
}
