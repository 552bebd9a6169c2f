//! Particle sampling of simple shapes: lattice fill of boxes and sampling of tank walls.
//! (Scene files with more shapes build on these; see the `scene` crate, `shape.rs` and `build.rs`.)

use loam_base::{Real, Vec3};

/// Lattice points `lo + (i + ½) spacing` inside the box `[lo, hi]` (m): a block of water whose
/// particles sit half a spacing from each face, as a fluid filled against a wall does.
pub fn fill_box(lo: Vec3, hi: Vec3, spacing: Real) -> Vec<Vec3> {
    let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / spacing) + 1e-9).floor().max(0.0) as usize);
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                out.push(lo + Vec3::new(i as Real + 0.5, j as Real + 0.5, k as Real + 0.5) * spacing);
            }
        }
    }
    out
}

/// Default distance of the boundary layer behind a wall surface, in fluid spacings (see
/// [`WallSampling::offset`]).
pub const WALL_OFFSET: Real = 0.6;

/// How the walls of a tank are sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallSampling {
    /// Target spacing of the boundary particles on the wall, m (adjusted per axis so that the
    /// faces are lattice planes).
    pub spacing: Real,
    /// Number of particle layers (1 = the wall surface only; more layers outwards).
    pub layers: usize,
    /// Leave the top face open.
    pub open_top: bool,
    /// Random displacement of each wall particle within its wall plane, as a fraction of the
    /// spacing (0 = regular). Used to test that Akinci volumes make the walls insensitive to
    /// irregular sampling.
    pub jitter: Real,
    /// Seed of the jitter.
    pub seed: u64,
    /// Distance (m) of the first particle layer behind the geometric wall surface.
    ///
    /// With Akinci boundaries and the cubic spline (support 2Δx), a lattice of water reaches its
    /// rest density ρ0 when its first layer is 1.1 Δx from a regular wall layer: the water
    /// half-space sums to Σ V W = 0.850 and the wall (with `V_b = 1/Σ W_bb'`) adds 0.149 at
    /// 1.1 Δx, but 0.214 (6.4 % over-dense, p ≈ 0.55 B) at 1.0 Δx. A lattice fill puts the first
    /// layer Δx/2 from the wall, so the wall layer sits 0.6 Δx behind the surface; the initial
    /// state is then at rest instead of blasting off the walls.
    pub offset: Real,
}

impl WallSampling {
    /// One regular layer at the fluid `spacing`, [`WALL_OFFSET`] spacings behind the walls, open top.
    pub fn open_tank(spacing: Real) -> Self {
        WallSampling {
            spacing,
            layers: 1,
            open_top: true,
            jitter: 0.0,
            seed: 1,
            offset: WALL_OFFSET * spacing,
        }
    }
}

/// Boundary particles on the faces of the box `[lo, hi]` (the inside of a tank, m) moved out by
/// `sampling.offset`, and `layers − 1` further layers outside. With an open top, the side walls
/// end below `hi.z`.
pub fn box_walls(lo: Vec3, hi: Vec3, sampling: WallSampling) -> Vec<Vec3> {
    let lo = lo - Vec3::repeat(sampling.offset);
    let hi = hi
        + Vec3::new(
            sampling.offset,
            sampling.offset,
            if sampling.open_top { 0.0 } else { sampling.offset },
        );
    let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / sampling.spacing).round() as i64).max(1));
    let step = [0, 1, 2].map(|a| (hi[a] - lo[a]) / n[a] as Real);
    let extra = sampling.layers.max(1) as i64 - 1;
    let mut rng = SplitMix64(sampling.seed);
    let mut out = Vec::new();
    for k in -extra..=n[2] + extra {
        if sampling.open_top && k >= n[2] {
            continue;
        }
        for j in -extra..=n[1] + extra {
            for i in -extra..=n[0] + extra {
                let idx = [i, j, k];
                let inside = (0..3).all(|a| idx[a] > 0 && idx[a] < n[a]);
                if inside {
                    continue;
                }
                let mut x = Vec3::new(
                    lo.x + i as Real * step[0],
                    lo.y + j as Real * step[1],
                    lo.z + k as Real * step[2],
                );
                if sampling.jitter > 0.0 {
                    // Move only along axes in which the particle is strictly inside the face,
                    // so that it stays on its wall plane.
                    for a in 0..3 {
                        if idx[a] > 0 && idx[a] < n[a] {
                            x[a] += (rng.next_f64() - 0.5) * 2.0 * sampling.jitter * step[a];
                        }
                    }
                }
                out.push(x);
            }
        }
    }
    out
}

/// Small deterministic generator (SplitMix64) for reproducible sampling.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next value in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Next vector with components in `[-½, ½)` (drawn x, y, z in that order).
    pub fn next_centred(&mut self) -> Vec3 {
        let x = self.next_f64() - 0.5;
        let y = self.next_f64() - 0.5;
        let z = self.next_f64() - 0.5;
        Vec3::new(x, y, z)
    }
}

/// Moves every point by up to `±width/2` per axis (deterministic from `seed`): breaks the
/// symmetry of a lattice of grains, which otherwise holds up arches no real packing would.
pub fn jitter(points: &mut [Vec3], width: Real, seed: u64) {
    let mut rng = SplitMix64(seed);
    for p in points {
        *p += rng.next_centred() * width;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_counts_and_offsets() {
        let p = fill_box(Vec3::zeros(), Vec3::new(1.0, 0.5, 0.25), 0.05);
        assert_eq!(p.len(), 20 * 10 * 5);
        assert!((p[0] - Vec3::repeat(0.025)).norm() < 1e-12);
    }

    #[test]
    fn walls_cover_the_faces_without_duplicates() {
        let s = WallSampling {
            open_top: false,
            offset: 0.0,
            ..WallSampling::open_tank(0.1)
        };
        let w = box_walls(Vec3::zeros(), Vec3::repeat(1.0), s);
        // 11³ lattice minus 9³ interior points
        assert_eq!(w.len(), 11 * 11 * 11 - 9 * 9 * 9);
        let open = box_walls(
            Vec3::zeros(),
            Vec3::repeat(1.0),
            WallSampling {
                offset: 0.0,
                ..WallSampling::open_tank(0.1)
            },
        );
        assert_eq!(open.len(), 11 * 11 * 11 - 9 * 9 * 9 - 11 * 11);
        assert!(open.iter().all(|x| x.z < 1.0 - 1e-9));
    }
}
