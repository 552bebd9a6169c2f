//! Particle groups as structure-of-arrays.
//!
//! The paper (§4.4) keeps water, soil and boundary particles in separate groups so that a
//! neighbour query never mixes them by accident; loam does the same: each group has its own
//! arrays and its own [`crate::NeighborGrid`].

use crate::{Real, Vec3};

/// The particle groups of a simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// SPH water particles.
    Water,
    /// DEM soil grains.
    Soil,
    /// Static rigid-boundary particles ([Akinci 2012]).
    Boundary,
}

impl Group {
    /// Lower-case name used in messages and output files.
    pub fn name(self) -> &'static str {
        match self {
            Group::Water => "water",
            Group::Soil => "soil",
            Group::Boundary => "boundary",
        }
    }
}

impl std::fmt::Display for Group {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Moving particles (water or soil): position (m), velocity (m/s), mass (kg), radius (m) and a
/// stable id.
///
/// The arrays are reordered for memory locality from time to time; `id` follows the particle
/// so that messages and output frames can name it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParticleSet {
    /// Positions, m.
    pub position: Vec<Vec3>,
    /// Velocities, m/s.
    pub velocity: Vec<Vec3>,
    /// Angular velocities, rad/s (soil grains; zero for water, which does not rotate).
    pub angular_velocity: Vec<Vec3>,
    /// Masses, kg.
    pub mass: Vec<Real>,
    /// Radii, m (water: the particle radius; soil: the grain radius).
    pub radius: Vec<Real>,
    /// Stable particle ids (unique within the group).
    pub id: Vec<u32>,
}

impl ParticleSet {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when the group holds no particle.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Builds a group of equal particles (mass kg, radius m) at rest, with ids 0..n.
    pub fn at_rest(positions: Vec<Vec3>, mass: Real, radius: Real) -> Self {
        let n = positions.len();
        ParticleSet {
            velocity: vec![Vec3::zeros(); n],
            angular_velocity: vec![Vec3::zeros(); n],
            mass: vec![mass; n],
            radius: vec![radius; n],
            id: (0..n as u32).collect(),
            position: positions,
        }
    }

    /// Applies a permutation: afterwards `new[i] = old[permutation[i]]`.
    pub fn permute(&mut self, permutation: &[u32]) {
        *self = self.select(permutation);
    }

    /// The particles `indices` of the group, in that order (a permutation, or a subset).
    pub fn select(&self, indices: &[u32]) -> ParticleSet {
        fn pick<T: Copy>(v: &[T], indices: &[u32]) -> Vec<T> {
            indices.iter().map(|&i| v[i as usize]).collect()
        }
        ParticleSet {
            position: pick(&self.position, indices),
            velocity: pick(&self.velocity, indices),
            angular_velocity: pick(&self.angular_velocity, indices),
            mass: pick(&self.mass, indices),
            radius: pick(&self.radius, indices),
            id: pick(&self.id, indices),
        }
    }

    /// Checks that all arrays have the same length.
    pub fn is_consistent(&self) -> bool {
        let n = self.position.len();
        self.velocity.len() == n
            && self.angular_velocity.len() == n
            && self.mass.len() == n
            && self.radius.len() == n
            && self.id.len() == n
    }
}

/// Static boundary particles sampled on rigid surfaces ([Akinci 2012]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BoundarySet {
    /// Positions, m.
    pub position: Vec<Vec3>,
    /// Boundary volume `V_b = 1 / Σ_b' W_bb'` (m³), from the boundary neighbours of each
    /// boundary particle ([Akinci 2012], eq. 4). Filled by the solver.
    pub volume: Vec<Real>,
}

impl BoundarySet {
    /// Boundary particles at the given positions; volumes are computed by the solver.
    pub fn new(position: Vec<Vec3>) -> Self {
        let n = position.len();
        BoundarySet {
            position,
            volume: vec![0.0; n],
        }
    }

    /// Number of boundary particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when there is no boundary particle.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

/// The whole simulated state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct State {
    /// Simulated time, s.
    pub time: Real,
    /// Number of steps taken.
    pub step: u64,
    /// SPH water particles.
    pub water: ParticleSet,
    /// DEM soil grains.
    pub soil: ParticleSet,
    /// Static boundary particles.
    pub boundary: BoundarySet,
}

/// Force accumulators (N) for the moving groups, one entry per particle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Forces {
    /// Force on each water particle, N.
    pub water: Vec<Vec3>,
    /// Force on each soil grain, N.
    pub soil: Vec<Vec3>,
    /// Torque on each soil grain about its centre, N m.
    pub soil_torque: Vec<Vec3>,
}

impl Forces {
    /// Resizes to the state's groups and sets every force to zero.
    pub fn reset(&mut self, state: &State) {
        self.water.clear();
        self.water.resize(state.water.len(), Vec3::zeros());
        self.soil.clear();
        self.soil.resize(state.soil.len(), Vec3::zeros());
        self.soil_torque.clear();
        self.soil_torque.resize(state.soil.len(), Vec3::zeros());
    }
}
