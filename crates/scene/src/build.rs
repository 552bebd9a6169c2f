//! From a parsed scene to the solver's configuration and initial state: shapes are built and
//! checked, water bodies are filled with a particle lattice, boundaries are sampled on their
//! surfaces, and everything is checked against the domain and the memory of the machine
//! before anything large is allocated.

use crate::error::SceneError;
use crate::format::{Body, Material, SceneFile, WaterSide};
use crate::mesh::TriangleMesh;
use crate::shape::{Shape, ShapeSpec, close_profile};
use loam_base::{BoundarySet, ParticleSet, Real, State, Vec3};
use rayon::prelude::*;
use solver::SolverConfig;
use solver::geometry::{self, WALL_OFFSET, WallSampling};
use sph_core::WaterParams;
use std::path::{Path, PathBuf};

/// Overrides from the command line.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Overrides {
    /// Replace the particle radius, m.
    pub particle_radius: Option<Real>,
    /// Multiply the particle count by about this factor (radius / ∛scale).
    pub scale: Option<Real>,
}

/// Bytes per particle a run needs (state, fields, forces, grids; measured 157–226 B per water
/// particle in the benchmarks, rounded up with margin for output buffers).
pub const BYTES_PER_PARTICLE: f64 = 400.0;

/// Counts of one body.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyCount {
    /// The body's name.
    pub name: String,
    /// Water or boundary.
    pub material: Material,
    /// Particles sampled.
    pub particles: usize,
}

/// An emitter, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct EmitterPlan {
    /// Name.
    pub name: String,
    /// Centre, m.
    pub center: Vec3,
    /// Unit direction.
    pub direction: Vec3,
    /// Disc offsets of one emitted layer (lattice points within the radius), m.
    pub disc: Vec<Vec3>,
    /// Speed, m/s.
    pub speed: Real,
    /// Start time, s.
    pub start: Real,
    /// End time, s.
    pub end: Real,
}

impl EmitterPlan {
    /// Particles emitted per second.
    pub fn rate(&self, spacing: Real) -> Real {
        self.disc.len() as Real * self.speed / spacing
    }
}

/// A scene ready to run.
#[derive(Debug, Clone)]
pub struct BuiltScene {
    /// Name.
    pub name: String,
    /// Solver configuration.
    pub config: SolverConfig,
    /// Initial state.
    pub state: State,
    /// Particles per body.
    pub bodies: Vec<BodyCount>,
    /// Emitters.
    pub emitters: Vec<EmitterPlan>,
    /// Particle radius used, m.
    pub particle_radius: Real,
    /// End time, s.
    pub end_time: Real,
    /// Frames per second.
    pub fps: Real,
    /// Domain, m.
    pub domain: (Vec3, Vec3),
    /// The boundary bodies as walls, for the watchdog's `inside_wall` check.
    pub walls: Vec<std::sync::Arc<dyn solver::watchdog::Wall>>,
}

impl BuiltScene {
    /// Particles emitted up to the end time (upper bound).
    pub fn emitted_particles(&self) -> usize {
        let spacing = 2.0 * self.particle_radius;
        self.emitters
            .iter()
            .map(|e| (e.rate(spacing) * (e.end - e.start).max(0.0)).ceil() as usize)
            .sum()
    }

    /// Memory estimate of the run at its largest, bytes.
    pub fn memory_estimate(&self) -> f64 {
        let n = self.state.water.len() + self.state.boundary.len() + self.emitted_particles();
        n as f64 * BYTES_PER_PARTICLE
    }
}

/// Memory available to a new run, bytes (`MemAvailable` of /proc/meminfo), if known.
pub fn available_memory() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<f64>()
        .ok()
        .map(|kb| kb * 1024.0)
}

struct Ctx<'a> {
    file: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, key: impl Into<String>, message: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            file: self.file.to_path_buf(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// `lo < hi`, both finite (false for NaN).
fn ordered(lo: Real, hi: Real) -> bool {
    lo.is_finite() && hi.is_finite() && lo < hi
}

fn v3(a: [Real; 3]) -> Vec3 {
    Vec3::from(a)
}

fn positive(ctx: &Ctx<'_>, key: &str, name: &str, v: Real) -> Result<Real, SceneError> {
    positive_quantity(ctx, key, name, "length in m", v)
}

/// `v` if it is finite and positive, else an error saying what `name` is (`what`: "length in m",
/// "time in s", …).
fn positive_quantity(ctx: &Ctx<'_>, key: &str, name: &str, what: &str, v: Real) -> Result<Real, SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("`{name}` must be a positive {what}, got {v}")))
    }
}

fn unit(ctx: &Ctx<'_>, key: &str, name: &str, v: [Real; 3]) -> Result<Vec3, SceneError> {
    let v = v3(v);
    let n = v.norm();
    if n.is_finite() && n > 0.0 {
        Ok(v / n)
    } else {
        Err(ctx.err(key, format!("`{name}` must be a non-zero vector, got {v:?}")))
    }
}

/// Builds a shape, checking its parameters. Mesh paths are relative to `dir`.
fn build_shape(ctx: &Ctx<'_>, key: &str, spec: &ShapeSpec, dir: &Path) -> Result<Shape, SceneError> {
    Ok(match spec {
        ShapeSpec::Box { min, max, open_top } => {
            if (0..3).any(|a| !ordered(min[a], max[a])) {
                return Err(ctx.err(
                    format!("{key}.box"),
                    format!("`min` {min:?} must be below `max` {max:?} on every axis"),
                ));
            }
            Shape::Box {
                min: v3(*min),
                max: v3(*max),
                open_top: *open_top,
            }
        }
        ShapeSpec::Sphere { center, radius } => Shape::Sphere {
            center: v3(*center),
            radius: positive(ctx, &format!("{key}.sphere"), "radius", *radius)?,
        },
        ShapeSpec::Cylinder { base, axis, radius } => {
            let k = format!("{key}.cylinder");
            let r = positive(ctx, &k, "radius", *radius)?;
            revolution(ctx, &k, *base, *axis, &[[r, 0.0], [r, 1.0]], [false, false], true)?
        }
        ShapeSpec::Cup { base, axis, radius } => {
            let k = format!("{key}.cup");
            let r = positive(ctx, &k, "radius", *radius)?;
            revolution(ctx, &k, *base, *axis, &[[r, 0.0], [r, 1.0]], [false, true], true)?
        }
        ShapeSpec::ConeFrustum {
            base,
            axis,
            bottom_radius,
            top_radius,
            open_ends,
        } => {
            let k = format!("{key}.cone_frustum");
            let (r0, r1) = (*bottom_radius, *top_radius);
            if !(r0 >= 0.0 && r1 >= 0.0 && r0 + r1 > 0.0 && r0.is_finite() && r1.is_finite()) {
                return Err(ctx.err(k, format!("radii must be ≥ 0 and not both 0, got {r0} and {r1}")));
            }
            revolution(ctx, &k, *base, *axis, &[[r0, 0.0], [r1, 1.0]], *open_ends, true)?
        }
        ShapeSpec::Revolution { base, axis, profile } => {
            let k = format!("{key}.revolution");
            if profile.len() < 2
                || profile
                    .iter()
                    .any(|p| !(p[0].is_finite() && p[0] >= 0.0 && p[1].is_finite()))
            {
                return Err(ctx.err(k, "`profile` needs at least 2 points [radius, height] with radius ≥ 0"));
            }
            revolution(ctx, &k, *base, *axis, profile, [false, false], false)?
        }
        ShapeSpec::Plane { point, normal, size } => {
            let k = format!("{key}.plane");
            Shape::Plane {
                point: v3(*point),
                normal: unit(ctx, &k, "normal", *normal)?,
                size: positive(ctx, &k, "size", *size)?,
            }
        }
        ShapeSpec::Heightfield {
            origin,
            size,
            heights,
            base_z,
        } => {
            let k = format!("{key}.heightfield");
            positive(ctx, &k, "size[0]", size[0])?;
            positive(ctx, &k, "size[1]", size[1])?;
            let nx = heights.first().map_or(0, Vec::len);
            if heights.len() < 2 || nx < 2 || heights.iter().any(|r| r.len() != nx) {
                return Err(ctx.err(
                    k,
                    "`heights` must be a rectangular table of at least 2 × 2 values (rows along y)",
                ));
            }
            if heights.iter().flatten().any(|h| !h.is_finite() || h < base_z) {
                return Err(ctx.err(k, format!("every height must be finite and above `base_z` = {base_z}")));
            }
            Shape::Heightfield {
                origin: *origin,
                size: *size,
                heights: heights.clone(),
                base_z: *base_z,
            }
        }
        ShapeSpec::Mesh { path, scale, translate } => {
            let k = format!("{key}.mesh");
            let full = dir.join(path);
            let text = std::fs::read_to_string(&full)
                .map_err(|e| ctx.err(&k, format!("cannot read the mesh `{}`: {e}", full.display())))?;
            let mesh = TriangleMesh::from_obj(&text, positive(ctx, &k, "scale", *scale)?, v3(*translate))
                .map_err(|e| ctx.err(&k, format!("{}: {e}", full.display())))?;
            Shape::Mesh(Box::new(mesh))
        }
        ShapeSpec::Union { shapes } => {
            if shapes.is_empty() {
                return Err(ctx.err(format!("{key}.union"), "`shapes` is empty"));
            }
            Shape::Union(
                shapes
                    .iter()
                    .enumerate()
                    .map(|(i, s)| build_shape(ctx, &format!("{key}.union.shapes[{i}]"), s, dir))
                    .collect::<Result<_, _>>()?,
            )
        }
        ShapeSpec::Difference { base, subtract } => Shape::Difference(
            Box::new(build_shape(ctx, &format!("{key}.difference.base"), base, dir)?),
            subtract
                .iter()
                .enumerate()
                .map(|(i, s)| build_shape(ctx, &format!("{key}.difference.subtract[{i}]"), s, dir))
                .collect::<Result<_, _>>()?,
        ),
    })
}

/// A revolution solid; with `scale_to_axis`, profile heights are fractions of the axis length.
fn revolution(
    ctx: &Ctx<'_>,
    key: &str,
    base: [Real; 3],
    axis: [Real; 3],
    profile: &[[Real; 2]],
    open_ends: [bool; 2],
    scale_to_axis: bool,
) -> Result<Shape, SceneError> {
    let length = v3(axis).norm();
    let dir = unit(ctx, key, "axis", axis)?;
    let scale = if scale_to_axis { length } else { 1.0 };
    let profile: Vec<[Real; 2]> = profile.iter().map(|p| [p[0], p[1] * scale]).collect();
    let height = profile.iter().map(|p| p[1]).fold(Real::MIN, Real::max);
    Ok(Shape::Revolution {
        base: v3(base),
        axis: dir,
        polygon: close_profile(&profile),
        open_ends,
        height,
    })
}

/// Lattice points `lo + (i + ½) spacing` covering `[lo, hi]`, visited in order.
fn lattice(lo: Vec3, hi: Vec3, spacing: Real) -> impl IndexedParallelIterator<Item = Vec3> {
    let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / spacing).ceil().max(0.0) as usize).max(1));
    (0..n[0] * n[1] * n[2]).into_par_iter().map(move |k| {
        let (i, j, l) = (k % n[0], (k / n[0]) % n[1], k / (n[0] * n[1]));
        lo + Vec3::new(i as Real + 0.5, j as Real + 0.5, l as Real + 0.5) * spacing
    })
}

/// Water particles filling `shape`: lattice points at least half a spacing inside.
fn fill(shape: &Shape, spacing: Real) -> Vec<Vec3> {
    let (lo, hi) = shape.bounds();
    lattice(lo, hi, spacing)
        .filter(|x| shape.distance(x) <= -0.5 * spacing * (1.0 - 1e-9))
        .collect()
}

/// Soil grains filling `shape`: a lattice of spacing `1.05 · 2r` with every grain moved by up
/// to `±0.02 · 2r` per axis (deterministic, seeded by the body index). Grains start apart (no
/// stored elastic energy), and the jitter breaks the lattice's symmetry, which otherwise holds
/// up perfect arches and columns no real packing would.
fn fill_soil(shape: &Shape, spacing: Real, seed: u64) -> Vec<Vec3> {
    let mut pts = fill(shape, 1.05 * spacing);
    solver::geometry::jitter(&mut pts, 0.04 * spacing, 0x5eed ^ seed);
    pts
}

/// Boundary particles on the surface of `shape`, [`WALL_OFFSET`] spacings away from the water.
fn sample_surface(shape: &Shape, spacing: Real, side: WaterSide) -> Vec<Vec3> {
    let offset = WALL_OFFSET * spacing;
    match (shape, side) {
        // Tanks: the validated regular wall sampling.
        (Shape::Box { min, max, open_top }, WaterSide::Inside) => geometry::box_walls(
            *min,
            *max,
            WallSampling {
                open_top: *open_top,
                ..WallSampling::open_tank(spacing)
            },
        ),
        (Shape::Plane { point, normal, size }, _) => {
            let t1 = if normal.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() }
                .cross(normal)
                .normalize();
            let t2 = normal.cross(&t1);
            let n = (size / spacing).round().max(1.0) as i64;
            let step = size / n as Real;
            let origin = point - normal * offset - (t1 + t2) * (0.5 * size);
            let mut out = Vec::with_capacity(((n + 1) * (n + 1)) as usize);
            for j in 0..=n {
                for i in 0..=n {
                    out.push(origin + t1 * (i as Real * step) + t2 * (j as Real * step));
                }
            }
            out
        }
        _ => {
            // Lattice points in a band one spacing thick around the offset surface, projected
            // onto it along the distance gradient.
            let s = if side == WaterSide::Inside { 1.0 } else { -1.0 };
            let target = s * offset;
            let (lo, hi) = shape.bounds();
            let pad = Vec3::repeat(offset + 2.0 * spacing);
            lattice(lo - pad, hi + pad, spacing)
                .filter_map(|x| {
                    let d = shape.distance(&x);
                    if (d - target).abs() >= 0.5 * spacing {
                        return None;
                    }
                    let p = x - shape.normal(&x, 1e-3 * spacing) * (d - target);
                    (!shape.on_open_face(&p)).then_some(p)
                })
                .collect()
        }
    }
}

fn body_key(i: usize, b: &Body) -> String {
    format!("bodies[{i}] (\"{}\")", b.name)
}

/// Builds `scene` (read from `file`, whose directory anchors relative mesh paths).
pub fn build(scene: &SceneFile, file: &Path, overrides: Overrides) -> Result<BuiltScene, SceneError> {
    let ctx = Ctx { file };
    let dir = file
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let sim = &scene.simulation;
    let mut radius = overrides.particle_radius.unwrap_or(sim.particle_radius);
    if let Some(s) = overrides.scale {
        if !(s.is_finite() && s > 0.0) {
            return Err(ctx.err(
                "--scale",
                format!("must be a positive factor on the particle count, got {s}"),
            ));
        }
        radius /= s.cbrt();
    }
    let radius = positive(&ctx, "simulation.particle_radius", "particle_radius", radius)?;
    let spacing = 2.0 * radius;
    positive_quantity(
        &ctx,
        "simulation.end_time",
        "end_time",
        "simulated time in s",
        sim.end_time,
    )?;
    positive_quantity(
        &ctx,
        "simulation.fps",
        "fps",
        "number of frames per simulated second",
        sim.fps,
    )?;
    let (dlo, dhi) = (v3(sim.domain.min), v3(sim.domain.max));
    if (0..3).any(|a| !ordered(dlo[a], dhi[a])) {
        return Err(ctx.err(
            "simulation.domain",
            format!(
                "`min` {:?} must be below `max` {:?} on every axis",
                sim.domain.min, sim.domain.max
            ),
        ));
    }
    scene.solver.validate().map_err(|e| ctx.err("solver", e.to_string()))?;

    let needs_water = scene.bodies.iter().any(|b| b.material == Material::Water) || !scene.emitters.is_empty();
    let water = match (&scene.water, needs_water) {
        (Some(w), _) => Some(WaterParams {
            particle_radius: radius,
            material: w.clone(),
        }),
        (None, true) => {
            return Err(ctx.err(
                "water",
                "the scene has water bodies or emitters but no [water] table; add one with `speed_of_sound`",
            ));
        }
        (None, false) => None,
    };
    let water_material = water
        .as_ref()
        .map(|w| w.validate().map_err(|e| ctx.err("water", e.to_string())))
        .transpose()?;
    let needs_soil = scene.bodies.iter().any(|b| b.material == Material::Soil);
    if needs_soil && scene.soil.is_none() {
        return Err(ctx.err(
            "soil",
            "the scene has soil bodies but no [soil] table; add one (all keys have defaults: `[soil]`)",
        ));
    }
    let soil_material = scene
        .soil
        .as_ref()
        .map(|s| s.validate().map_err(|e| ctx.err("soil", e.to_string())))
        .transpose()?;
    for (i, t) in scene.terms.iter().enumerate() {
        t.build(
            water_material.as_ref(),
            soil_material.as_ref(),
            scene.terms.iter().any(solver::TermConfig::is_projection),
        )
        .map_err(|e| ctx.err(format!("terms[{i}] (\"{}\")", t.id()), e.to_string()))?;
    }
    scene
        .coupling
        .validate()
        .map_err(|e| ctx.err("coupling", e.to_string()))?;

    // Shapes and domain checks first, then a memory check on an upper bound of the particle
    // count, then the sampling.
    let shapes = build_shapes(&ctx, scene, &dir, spacing, (dlo, dhi))?;

    let wall_fraction = sim.wall_spacing;
    if !(wall_fraction.is_finite() && (0.25..=1.0).contains(&wall_fraction)) {
        return Err(ctx.err(
            "simulation.wall_spacing",
            format!("`wall_spacing` must be in [0.25, 1] (a fraction of 2r), got {wall_fraction}"),
        ));
    }
    if wall_fraction != 1.0 && needs_water {
        return Err(ctx.err(
            "simulation.wall_spacing",
            "`wall_spacing` other than 1 is for soil-only scenes: Akinci boundaries must be sampled at the water spacing 2r",
        ));
    }
    let wall_spacing = wall_fraction * spacing;
    let sampled = sample_bodies(&ctx, scene, &shapes, spacing, wall_spacing)?;

    let emitters = scene
        .emitters
        .iter()
        .enumerate()
        .map(|(i, e)| plan_emitter(&ctx, i, e, sim.end_time, spacing, &sampled.boundary, (dlo, dhi)))
        .collect::<Result<Vec<_>, _>>()?;

    let mass = water_material.map_or(0.0, |w| w.particle_mass());
    let mut water_set = ParticleSet::at_rest(sampled.water_positions, mass, radius);
    water_set.velocity = sampled.water_velocities;
    // Soil grains have the scene's particle radius and the material's grain mass.
    let grain_mass = soil_material.as_ref().map_or(0.0, |s| s.grain_mass(radius));
    let mut soil_set = ParticleSet::at_rest(sampled.soil_positions, grain_mass, radius);
    soil_set.velocity = sampled.soil_velocities;
    let state = State {
        water: water_set,
        soil: soil_set,
        boundary: BoundarySet::new(sampled.boundary),
        ..State::default()
    };
    let name = scene.name.clone().unwrap_or_else(|| {
        file.file_stem()
            .map_or("scene".into(), |s| s.to_string_lossy().into_owned())
    });
    Ok(BuiltScene {
        name,
        config: SolverConfig {
            water,
            soil: scene.soil.clone(),
            terms: scene.terms.clone(),
            coupling: scene.coupling.clone(),
            soil_bodies: sampled.soil_bodies,
            settings: scene.solver.clone(),
        },
        state,
        bodies: sampled.counts,
        emitters,
        particle_radius: radius,
        end_time: sim.end_time,
        fps: sim.fps,
        domain: (dlo, dhi),
        walls: walls(scene, &shapes, wall_spacing),
    })
}

/// The boundary bodies of `scene` (their `shapes`) as walls sampled at `wall_spacing` (m).
fn walls(scene: &SceneFile, shapes: &[Shape], wall_spacing: Real) -> Vec<std::sync::Arc<dyn solver::watchdog::Wall>> {
    scene
        .bodies
        .iter()
        .zip(shapes)
        .filter(|(b, _)| b.material == Material::Boundary)
        .map(|(b, shape)| {
            std::sync::Arc::new(crate::walls::ShapeWall::new(
                &b.name,
                shape.clone(),
                b.water_side,
                wall_spacing,
            )) as std::sync::Arc<dyn solver::watchdog::Wall>
        })
        .collect()
}

/// The particles of every body, grouped by material.
struct Sampled {
    water_positions: Vec<Vec3>,
    water_velocities: Vec<Vec3>,
    soil_positions: Vec<Vec3>,
    soil_velocities: Vec<Vec3>,
    boundary: Vec<Vec3>,
    counts: Vec<BodyCount>,
    soil_bodies: Vec<loam_base::SoilBody>,
}

/// Samples every body's shape: water and soil filled at `spacing` (m), boundaries on their
/// surface at `wall_spacing` (m). A body that yields no particle is an error naming it.
fn sample_bodies(
    ctx: &Ctx<'_>,
    scene: &SceneFile,
    shapes: &[Shape],
    spacing: Real,
    wall_spacing: Real,
) -> Result<Sampled, SceneError> {
    let mut soil_positions = Vec::new();
    let mut soil_velocities = Vec::new();
    let mut water_positions = Vec::new();
    let mut water_velocities = Vec::new();
    let mut boundary = Vec::new();
    let mut counts = Vec::new();
    let mut soil_bodies = Vec::new();
    for (i, (b, shape)) in scene.bodies.iter().zip(shapes).enumerate() {
        let pts = match b.material {
            Material::Water => fill(shape, spacing),
            Material::Soil => fill_soil(shape, spacing, i as u64),
            Material::Boundary => sample_surface(shape, wall_spacing, b.water_side),
        };
        if pts.is_empty() {
            return Err(ctx.err(
                body_key(i, b),
                format!("the body produced no particles: it is thinner than the particle spacing 2r = {spacing} m; lower `particle_radius` or enlarge it"),
            ));
        }
        counts.push(BodyCount {
            name: b.name.clone(),
            material: b.material,
            particles: pts.len(),
        });
        match b.material {
            Material::Water => {
                water_velocities.extend(std::iter::repeat_n(v3(b.velocity), pts.len()));
                water_positions.extend(pts);
            }
            Material::Soil => {
                soil_bodies.push(loam_base::SoilBody {
                    name: b.name.clone(),
                    first: soil_positions.len(),
                    count: pts.len(),
                });
                soil_velocities.extend(std::iter::repeat_n(v3(b.velocity), pts.len()));
                soil_positions.extend(pts);
            }
            Material::Boundary => boundary.extend(pts),
        }
    }
    Ok(Sampled {
        water_positions,
        water_velocities,
        soil_positions,
        soil_velocities,
        boundary,
        counts,
        soil_bodies,
    })
}

/// Emitter `i`'s plan: its nozzle disc at the particle `spacing` (m), checked against the
/// walls' particles and the scene's `end_time` (s).
fn plan_emitter(
    ctx: &Ctx<'_>,
    i: usize,
    e: &crate::format::Emitter,
    end_time: Real,
    spacing: Real,
    boundary: &[Vec3],
    domain: (Vec3, Vec3),
) -> Result<EmitterPlan, SceneError> {
    let key = format!("emitters[{i}] (\"{}\")", e.name);
    let direction = unit(ctx, &key, "direction", e.direction)?;
    let r = positive(ctx, &key, "radius", e.radius)?;
    let speed = positive_quantity(ctx, &key, "speed", "speed in m/s", e.speed)?;
    let end = e.end.unwrap_or(end_time);
    if !(e.start >= 0.0 && end > e.start) {
        return Err(ctx.err(
            key,
            format!("needs 0 ≤ start < end, got start {} and end {end}", e.start),
        ));
    }
    let t1 = if direction.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() }
        .cross(&direction)
        .normalize();
    let t2 = direction.cross(&t1);
    let n = (r / spacing).ceil() as i64;
    let mut disc = Vec::new();
    for j in -n..=n {
        for k in -n..=n {
            let off = t1 * (j as Real * spacing) + t2 * (k as Real * spacing);
            if off.norm() <= r {
                disc.push(off);
            }
        }
    }
    if disc.is_empty() {
        return Err(ctx.err(
            key,
            format!("the nozzle radius {r} m holds no particle at spacing {spacing} m"),
        ));
    }
    let center = v3(e.center);
    let (lo, hi) = domain;
    if let Some(o) = disc
        .iter()
        .find(|o| (0..3).any(|a| (center + *o)[a] < lo[a] || (center + *o)[a] > hi[a]))
    {
        return Err(ctx.err(
            key,
            format!(
                "the nozzle reaches outside the domain (a nozzle point at {:?}, the domain is {:?} – {:?}); move `center` or enlarge [simulation.domain]",
                (center + o).as_slice(),
                lo.as_slice(),
                hi.as_slice()
            ),
        ));
    }
    // Water settles 1.1 spacings from a wall layer (see `WallSampling::offset`); closer
    // than that, the emitted water would be blasted off the wall.
    let clearance = (WALL_OFFSET + 0.5) * spacing;
    if let Some(b) = boundary
        .iter()
        .find(|b| disc.iter().any(|o| (center + o - *b).norm() < clearance))
    {
        return Err(ctx.err(
            key,
            format!(
                "the nozzle overlaps a wall (boundary particle at {:?}); move `center` so that the nozzle disc is at least {clearance:.3e} m from the wall's particles, i.e. one spacing off the wall surface",
                b.as_slice()
            ),
        ));
    }
    Ok(EmitterPlan {
        name: e.name.clone(),
        center,
        direction,
        disc,
        speed,
        start: e.start,
        end,
    })
}

/// Every body's shape, checked against the domain `(lo, hi)` (m), with a memory check on an
/// upper bound of the particle count at `spacing` (m).
fn build_shapes(
    ctx: &Ctx<'_>,
    scene: &SceneFile,
    dir: &Path,
    spacing: Real,
    (dlo, dhi): (Vec3, Vec3),
) -> Result<Vec<Shape>, SceneError> {
    let mut shapes = Vec::with_capacity(scene.bodies.len());
    let mut upper_bound = 0.0;
    for (i, b) in scene.bodies.iter().enumerate() {
        let key = body_key(i, b);
        let shape = build_shape(ctx, &format!("{key}.shape"), &b.shape, dir)?;
        let (lo, hi) = shape.bounds();
        let tol = spacing;
        if (0..3).any(|a| lo[a] < dlo[a] - tol || hi[a] > dhi[a] + tol) {
            return Err(ctx.err(
                key,
                format!(
                    "the body reaches outside the domain: its bounds are {:?} – {:?}, the domain is {:?} – {:?}; enlarge [simulation.domain] or move the body",
                    lo.as_slice(),
                    hi.as_slice(),
                    scene.simulation.domain.min,
                    scene.simulation.domain.max
                ),
            ));
        }
        let ext = hi - lo + Vec3::repeat(2.0 * spacing);
        upper_bound += match b.material {
            Material::Water | Material::Soil => ext.x * ext.y * ext.z / spacing.powi(3),
            Material::Boundary => 2.0 * (ext.x * ext.y + ext.y * ext.z + ext.x * ext.z) / spacing.powi(2) * 2.0,
        };
        if !b.velocity.iter().all(|v| v.is_finite()) {
            return Err(ctx.err(format!("{}.velocity", body_key(i, b)), "must be finite"));
        }
        shapes.push(shape);
    }
    if let Some(avail) = available_memory()
        && upper_bound * BYTES_PER_PARTICLE > avail
    {
        return Err(ctx.err(
            "simulation.particle_radius",
            format!(
                "the scene would need up to {:.0} particles (≈ {:.1} GiB) but {:.1} GiB are available; raise `particle_radius` or lower `--scale`",
                upper_bound,
                upper_bound * BYTES_PER_PARTICLE / 2f64.powi(30),
                avail / 2f64.powi(30)
            ),
        ));
    }
    Ok(shapes)
}
