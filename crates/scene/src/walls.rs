//! The scene's walls as the watchdog sees them ([`solver::watchdog::Wall`], the `inside_wall`
//! check): each boundary body's shape, the side its water is on, and where its boundary
//! particles lie ([`solver::geometry::WALL_OFFSET`] spacings behind the surface, on the side
//! away from the water).

use crate::format::WaterSide;
use crate::shape::Shape;
use loam_base::{Real, Vec3};
use solver::geometry::WALL_OFFSET;
use solver::watchdog::Wall;

/// How many triangles of a mesh wall one step may test per particle (a mesh's depth is a
/// brute-force distance): more spread the wall's check over more steps.
const MESH_TRIANGLES_PER_STEP: usize = 128;
/// The most steps a wall's check is spread over.
const MAX_STRIDE: usize = 64;

/// One boundary body as a wall.
#[derive(Debug, Clone)]
pub struct ShapeWall {
    name: String,
    shape: Shape,
    side: WaterSide,
    /// The boundary sampling's spacing, m.
    spacing: Real,
}

impl ShapeWall {
    /// The wall of the boundary body `name` of `shape`, its water on `side`, sampled at
    /// `spacing` (m).
    pub fn new(name: &str, shape: Shape, side: WaterSide, spacing: Real) -> Self {
        ShapeWall {
            name: name.to_string(),
            shape,
            side,
            spacing,
        }
    }

    fn offset(&self) -> Real {
        WALL_OFFSET * self.spacing
    }
}

/// The triangles of the meshes in `shape`.
fn mesh_triangles(shape: &Shape) -> usize {
    match shape {
        Shape::Mesh(m) => m.triangle_count(),
        Shape::Union(s) => s.iter().map(mesh_triangles).sum(),
        Shape::Difference(a, b) => mesh_triangles(a) + b.iter().map(mesh_triangles).sum::<usize>(),
        _ => 0,
    }
}

impl Wall for ShapeWall {
    fn name(&self) -> &str {
        &self.name
    }

    fn bounds(&self) -> (Vec3, Vec3) {
        let (lo, hi) = self.shape.bounds();
        let pad = Vec3::repeat(self.offset() + 2.0 * self.spacing);
        (lo - pad, hi + pad)
    }

    /// Past the boundary particles, m. A container's wall (water inside) is the band one
    /// spacing thick behind its particles: farther out is outside the container, not in its
    /// wall (the domain check sees particles that leave). A solid (water outside) is a wall
    /// all through; a finite plane is a sheet one spacing thick below its particles.
    fn depth(&self, x: &Vec3) -> Option<Real> {
        if self.shape.on_open_face(x) {
            return None;
        }
        let depth = match (&self.shape, self.side) {
            (Shape::Plane { point, normal, size }, _) => {
                let height = (x - point).dot(normal);
                let along = (x - point - normal * height).norm();
                if along > 0.5 * size * std::f64::consts::SQRT_2 {
                    return None;
                }
                -height - self.offset()
            }
            (shape, WaterSide::Inside) => shape.distance(x) - self.offset(),
            (shape, WaterSide::Outside) => return Some(-shape.distance(x) - self.offset()),
        };
        (depth <= self.spacing).then_some(depth)
    }

    fn stride(&self) -> usize {
        mesh_triangles(&self.shape)
            .div_ceil(MESH_TRIANGLES_PER_STEP)
            .clamp(1, MAX_STRIDE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tank() -> ShapeWall {
        let shape = Shape::Box {
            min: Vec3::zeros(),
            max: Vec3::new(1.0, 1.0, 1.0),
            open_top: true,
        };
        ShapeWall::new("tank", shape, WaterSide::Inside, 0.1)
    }

    #[test]
    fn a_container_wall_is_the_band_behind_its_particles() {
        let wall = tank();
        // In the water: negative; the particles lie 0.06 m behind the floor.
        assert!(wall.depth(&Vec3::new(0.5, 0.5, 0.05)).unwrap() < 0.0);
        let d = wall.depth(&Vec3::new(0.5, 0.5, -0.1)).unwrap();
        assert!((d - 0.04).abs() < 1e-12, "{d}");
        // Far below the floor: outside the tank, not in its wall.
        assert_eq!(wall.depth(&Vec3::new(0.5, 0.5, -0.5)), None);
        // Above the open top: not a wall.
        assert_eq!(wall.depth(&Vec3::new(-0.1, 0.5, 1.05)), None);
    }

    #[test]
    fn a_solid_is_a_wall_all_through() {
        let shape = Shape::Box {
            min: Vec3::zeros(),
            max: Vec3::new(1.0, 1.0, 1.0),
            open_top: false,
        };
        let wall = ShapeWall::new("block", shape, WaterSide::Outside, 0.1);
        assert!(wall.depth(&Vec3::new(0.5, 0.5, 1.1)).unwrap() < 0.0);
        let centre = wall.depth(&Vec3::new(0.5, 0.5, 0.5)).unwrap();
        assert!((centre - 0.44).abs() < 1e-12, "{centre}");
        assert_eq!(wall.stride(), 1);
    }
}
