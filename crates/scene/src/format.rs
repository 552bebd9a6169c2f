//! The scene file format (TOML, SI units). See `README.md` for a full example.

use crate::shape::ShapeSpec;
use loam_base::Real;
use solver::{SolverSettings, TermConfig};

/// A whole scene file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Short name (defaults to the file name).
    #[serde(default)]
    pub name: Option<String>,
    /// What the scene shows.
    #[serde(default)]
    pub description: Option<String>,
    /// Resolution, duration and domain.
    pub simulation: Simulation,
    /// Solver settings (time-step limits, gravity, …).
    #[serde(default)]
    pub solver: SolverSettings,
    /// The water material (required when a body is water); the particle radius comes from
    /// `[simulation]`.
    #[serde(default)]
    pub water: Option<sph_core::WaterMaterial>,
    /// The soil material (required when a body is soil); the grain radius is the particle radius.
    #[serde(default)]
    pub soil: Option<dem_core::SoilMaterial>,
    /// Active terms, applied in this order.
    #[serde(default)]
    pub terms: Vec<TermConfig>,
    /// How the water–soil coupling fields are computed (`min_porosity`, `remember_wetness`).
    #[serde(default)]
    pub coupling: seepage::CouplingParams,
    /// Bodies: water volumes and rigid boundaries.
    #[serde(default)]
    pub bodies: Vec<Body>,
    /// Emitters that add water over time.
    #[serde(default)]
    pub emitters: Vec<Emitter>,
}

/// `[simulation]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Particle radius `r`, m (spacing `2r`, kernel support `4r`). `--particle-radius` and
    /// `--scale` override it.
    pub particle_radius: Real,
    /// Simulated end time, s.
    pub end_time: Real,
    /// Output frames per simulated second.
    #[serde(default = "default_fps")]
    pub fps: Real,
    /// The domain every body must lie in, m.
    pub domain: Domain,
    /// Spacing of boundary particles as a fraction of `2r` (default 1). Water scenes need 1
    /// (Akinci boundaries are sampled like the fluid); soil-only scenes may sample walls finer
    /// (e.g. 0.5) so that grains, which see boundary particles as grains of radius `r`
    /// (paper §4.4), meet a smoother wall instead of an egg-crate of pockets.
    #[serde(default = "default_wall_spacing")]
    pub wall_spacing: Real,
}

fn default_wall_spacing() -> Real {
    1.0
}

fn default_fps() -> Real {
    30.0
}

/// An axis-aligned box, m.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Lower corner, m.
    pub min: [Real; 3],
    /// Upper corner, m.
    pub max: [Real; 3],
}

/// What a body is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    /// SPH water filling the shape.
    Water,
    /// DEM soil grains filling the shape (radius = the particle radius).
    Soil,
    /// A static rigid boundary sampled on the shape's surface.
    Boundary,
}

/// On which side of a boundary surface the water is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaterSide {
    /// Inside the shape (tanks, cups, funnels) — boundary particles go just outside.
    #[default]
    Inside,
    /// Outside the shape (obstacles, floors) — boundary particles go just inside.
    Outside,
}

/// `[[bodies]]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    /// Name used in messages and counts.
    pub name: String,
    /// Material.
    pub material: Material,
    /// Shape.
    pub shape: ShapeSpec,
    /// Initial velocity (water), m/s.
    #[serde(default)]
    pub velocity: [Real; 3],
    /// For boundaries: where the water is.
    #[serde(default)]
    pub water_side: WaterSide,
}

/// `[[emitters]]`: a nozzle that pours water: a disc of radius `radius` at `center` emitting
/// along `direction` at `speed`, between `start` and `end`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Emitter {
    /// Name used in messages.
    pub name: String,
    /// Centre of the nozzle, m.
    pub center: [Real; 3],
    /// Direction of the jet (normalised internally).
    pub direction: [Real; 3],
    /// Nozzle radius, m.
    pub radius: Real,
    /// Jet speed, m/s.
    pub speed: Real,
    /// First emission time, s.
    #[serde(default)]
    pub start: Real,
    /// Last emission time, s (default: the end of the run).
    #[serde(default)]
    pub end: Option<Real>,
}
