//! Shapes of scene bodies, each with a signed distance (negative inside, m).
//!
//! The distance is exact for boxes, spheres and surfaces of revolution (cylinders, cone
//! frusta, cups, chess pieces), a bound-preserving approximation for height fields and
//! booleans, and for triangle meshes the distance to the nearest triangle signed by the
//! generalized winding number ([Jacobson 2013]), which stays right next to small holes.

use crate::mesh::TriangleMesh;
use loam_base::{Real, Vec3};

/// A shape as written in scene files (`shape.box = { … }`, `shape.sphere = { … }`, …).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// Axis-aligned box `[min, max]` (m). `open_top`: as a boundary, no wall on the top face.
    Box {
        /// Lower corner, m.
        min: [Real; 3],
        /// Upper corner, m.
        max: [Real; 3],
        /// Leave the top face open (tanks).
        #[serde(default)]
        open_top: bool,
    },
    /// Sphere (m).
    Sphere {
        /// Centre, m.
        center: [Real; 3],
        /// Radius, m.
        radius: Real,
    },
    /// Capped cylinder from `base` along `axis` (its length is the height), m.
    Cylinder {
        /// Centre of the bottom cap, m.
        base: [Real; 3],
        /// Axis vector from the bottom to the top cap, m.
        axis: [Real; 3],
        /// Radius, m.
        radius: Real,
    },
    /// Cone frustum (a funnel when used as a boundary with `open_ends`), m.
    ConeFrustum {
        /// Centre of the bottom end, m.
        base: [Real; 3],
        /// Axis vector from the bottom to the top end, m.
        axis: [Real; 3],
        /// Radius at the bottom, m.
        bottom_radius: Real,
        /// Radius at the top, m.
        top_radius: Real,
        /// As a boundary, leave the bottom / top ends open (a funnel: `[true, true]`).
        #[serde(default)]
        open_ends: [bool; 2],
    },
    /// A cup: a cylinder with a bottom and an open top (as a boundary), m.
    Cup {
        /// Centre of the bottom, m.
        base: [Real; 3],
        /// Axis vector from the bottom to the rim, m.
        axis: [Real; 3],
        /// Inner radius, m.
        radius: Real,
    },
    /// A finite plane (square `size × size` centred at `point`, normal `normal`), for floors.
    Plane {
        /// A point on the plane (the centre of the square), m.
        point: [Real; 3],
        /// Normal, pointing to the side where the water is.
        normal: [Real; 3],
        /// Side of the square, m.
        size: Real,
    },
    /// Height field: solid between `base_z` and `z = h(x, y)`, heights on a regular grid
    /// (`heights[j][i]` at `origin + (i dx, j dy)`), bilinear in between (valleys).
    Heightfield {
        /// (x, y) of the first sample, m.
        origin: [Real; 2],
        /// Extent in x and y, m.
        size: [Real; 2],
        /// Heights (m), rows along y, each row along x; at least 2 × 2.
        heights: Vec<Vec<Real>>,
        /// Bottom of the solid, m.
        base_z: Real,
    },
    /// Surface of revolution of a 2D profile `[[radius, height], …]` (m, radius ≥ 0) about
    /// `axis` through `base` (chess pieces). The profile is closed along the axis.
    Revolution {
        /// Point on the axis at height 0, m.
        base: [Real; 3],
        /// Axis direction (normalised internally).
        axis: [Real; 3],
        /// Profile points `[radius, height]`, m, in order.
        profile: Vec<[Real; 2]>,
    },
    /// Closed triangle mesh from an OBJ file (path relative to the scene file).
    Mesh {
        /// OBJ file.
        path: String,
        /// Uniform scale applied first.
        #[serde(default = "one")]
        scale: Real,
        /// Translation applied after scaling, m.
        #[serde(default)]
        translate: [Real; 3],
    },
    /// Union of shapes.
    Union {
        /// The shapes.
        shapes: Vec<ShapeSpec>,
    },
    /// `base` minus every shape of `subtract`.
    Difference {
        /// The shape to cut from.
        base: Box<ShapeSpec>,
        /// The shapes removed.
        subtract: Vec<ShapeSpec>,
    },
}

fn one() -> Real {
    1.0
}

/// A built shape.
#[derive(Debug, Clone)]
pub enum Shape {
    /// Box.
    Box {
        /// Lower corner.
        min: Vec3,
        /// Upper corner.
        max: Vec3,
        /// Open top.
        open_top: bool,
    },
    /// Sphere.
    Sphere {
        /// Centre.
        center: Vec3,
        /// Radius.
        radius: Real,
    },
    /// Surface of revolution (cylinders, frusta, cups, profiles).
    Revolution {
        /// Axis origin.
        base: Vec3,
        /// Unit axis.
        axis: Vec3,
        /// Closed profile polygon in (radius, height).
        polygon: Vec<[Real; 2]>,
        /// Open bottom / top as a boundary (heights below 0 / above `height`).
        open_ends: [bool; 2],
        /// Largest height of the profile.
        height: Real,
    },
    /// Finite plane.
    Plane {
        /// Centre.
        point: Vec3,
        /// Unit normal.
        normal: Vec3,
        /// Side.
        size: Real,
    },
    /// Height field.
    Heightfield {
        /// Origin (x, y).
        origin: [Real; 2],
        /// Extent.
        size: [Real; 2],
        /// Heights.
        heights: Vec<Vec<Real>>,
        /// Bottom.
        base_z: Real,
    },
    /// Triangle mesh.
    Mesh(Box<TriangleMesh>),
    /// Union.
    Union(Vec<Shape>),
    /// Difference.
    Difference(Box<Shape>, Vec<Shape>),
}

impl Shape {
    /// Signed distance, m (negative inside).
    pub fn distance(&self, x: &Vec3) -> Real {
        match self {
            Shape::Box { min, max, .. } => {
                let c = (min + max) * 0.5;
                let half_extent = (max - min) * 0.5;
                let q = (x - c).abs() - half_extent;
                let outside = q.sup(&Vec3::zeros()).norm();
                outside + q.max().min(0.0)
            }
            Shape::Sphere { center, radius } => (x - center).norm() - radius,
            Shape::Revolution {
                base, axis, polygon, ..
            } => {
                let d = x - base;
                let along_axis = d.dot(axis);
                let r = (d - axis * along_axis).norm();
                polygon_distance(polygon, [r, along_axis])
            }
            Shape::Plane { point, normal, size } => {
                // A thin square slab: distance to the square.
                let d = x - point;
                let n = d.dot(normal);
                let t = d - normal * n;
                let excess = (t.norm() - 0.5 * size * std::f64::consts::SQRT_2).max(0.0);
                (n * n + excess * excess).sqrt()
            }
            Shape::Heightfield {
                origin,
                size,
                heights,
                base_z,
            } => {
                let top = heightfield_height(origin, size, heights, x.x, x.y);
                let vertical = (x.z - top).max(base_z - x.z);
                let dx = (origin[0] - x.x).max(x.x - origin[0] - size[0]);
                let dy = (origin[1] - x.y).max(x.y - origin[1] - size[1]);
                let q = [vertical, dx, dy];
                let outside: Real = q.iter().map(|v| v.max(0.0).powi(2)).sum::<Real>().sqrt();
                outside + q.iter().copied().fold(Real::MIN, Real::max).min(0.0)
            }
            Shape::Mesh(m) => m.signed_distance(x),
            Shape::Union(s) => s.iter().map(|s| s.distance(x)).fold(Real::INFINITY, Real::min),
            Shape::Difference(a, b) => b.iter().map(|s| -s.distance(x)).fold(a.distance(x), Real::max),
        }
    }

    /// Gradient of the distance (outward normal) by central differences with step `eps` (m).
    pub fn normal(&self, x: &Vec3, eps: Real) -> Vec3 {
        let mut g = Vec3::zeros();
        for a in 0..3 {
            let mut e = Vec3::zeros();
            e[a] = eps;
            g[a] = (self.distance(&(x + e)) - self.distance(&(x - e))) / (2.0 * eps);
        }
        let n = g.norm();
        if n > 0.0 { g / n } else { Vec3::z() }
    }

    /// Axis-aligned bounding box `(min, max)`, m.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        match self {
            Shape::Box { min, max, .. } => (*min, *max),
            Shape::Sphere { center, radius } => (center - Vec3::repeat(*radius), center + Vec3::repeat(*radius)),
            Shape::Revolution {
                base, axis, polygon, ..
            } => {
                let rmax = polygon.iter().map(|p| p[0]).fold(0.0, Real::max);
                let (hmin, hmax) = polygon
                    .iter()
                    .fold((Real::MAX, Real::MIN), |(a, b), p| (a.min(p[1]), b.max(p[1])));
                let (p0, p1) = (base + axis * hmin, base + axis * hmax);
                // the disc of radius rmax around each end bounds the solid
                let ext = Vec3::from_fn(|a, _| rmax * (1.0 - axis[a] * axis[a]).max(0.0).sqrt());
                (p0.inf(&p1) - ext, p0.sup(&p1) + ext)
            }
            Shape::Plane { point, normal, size } => {
                // The square's extent along each axis: ½ size (|t1_a| + |t2_a|) = ½ size √(2 (1 − n_a²)) at most.
                let e = Vec3::from_fn(|a, _| 0.5 * size * (2.0 * (1.0 - normal[a] * normal[a])).max(0.0).sqrt());
                (point - e, point + e)
            }
            Shape::Heightfield {
                origin,
                size,
                heights,
                base_z,
            } => {
                let top = heights.iter().flatten().copied().fold(*base_z, Real::max);
                (
                    Vec3::new(origin[0], origin[1], *base_z),
                    Vec3::new(origin[0] + size[0], origin[1] + size[1], top),
                )
            }
            Shape::Mesh(m) => m.bounds(),
            Shape::Union(s) => s
                .iter()
                .map(Shape::bounds)
                .fold((Vec3::repeat(Real::MAX), Vec3::repeat(Real::MIN)), |(a, b), (c, d)| {
                    (a.inf(&c), b.sup(&d))
                }),
            Shape::Difference(a, _) => a.bounds(),
        }
    }

    /// Whether a boundary particle at `x` (on the sampled surface) belongs to an open face
    /// and is dropped.
    pub fn on_open_face(&self, x: &Vec3) -> bool {
        match self {
            Shape::Box { max, open_top, .. } => *open_top && x.z > max.z,
            Shape::Revolution {
                base,
                axis,
                open_ends,
                height,
                ..
            } => {
                let along_axis = (x - base).dot(axis);
                (open_ends[0] && along_axis < 0.0) || (open_ends[1] && along_axis > *height)
            }
            _ => false,
        }
    }
}

/// Signed distance from `p` to a closed polygon (negative inside), in the (radius, height)
/// half plane: the polygon is closed through the axis.
fn polygon_distance(polygon: &[[Real; 2]], p: [Real; 2]) -> Real {
    let n = polygon.len();
    let mut best = Real::INFINITY;
    let mut inside = false;
    for i in 0..n {
        let a = polygon[i];
        let b = polygon[(i + 1) % n];
        // Edges on the axis close the polygon but are not surfaces.
        if !(a[0] == 0.0 && b[0] == 0.0) {
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let (wx, wy) = (p[0] - a[0], p[1] - a[1]);
            let len2 = ex * ex + ey * ey;
            let t = if len2 > 0.0 {
                ((wx * ex + wy * ey) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (dx, dy) = (wx - ex * t, wy - ey * t);
            best = best.min(dx * dx + dy * dy);
        }
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let xc = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < xc {
                inside = !inside;
            }
        }
    }
    let d = best.sqrt();
    if inside { -d } else { d }
}

/// Bilinear height at (x, y), clamped to the grid.
fn heightfield_height(origin: &[Real; 2], size: &[Real; 2], heights: &[Vec<Real>], x: Real, y: Real) -> Real {
    let (ny, nx) = (heights.len(), heights[0].len());
    let fx = ((x - origin[0]) / size[0] * (nx - 1) as Real).clamp(0.0, (nx - 1) as Real);
    let fy = ((y - origin[1]) / size[1] * (ny - 1) as Real).clamp(0.0, (ny - 1) as Real);
    let (i, j) = ((fx.floor() as usize).min(nx - 2), (fy.floor() as usize).min(ny - 2));
    let (tx, ty) = (fx - i as Real, fy - j as Real);
    let a = heights[j][i] * (1.0 - tx) + heights[j][i + 1] * tx;
    let b = heights[j + 1][i] * (1.0 - tx) + heights[j + 1][i + 1] * tx;
    a * (1.0 - ty) + b * ty
}

/// Closed profile of a revolution from an open `[radius, height]` polyline: adds the points on
/// the axis at both ends.
pub fn close_profile(profile: &[[Real; 2]]) -> Vec<[Real; 2]> {
    let mut p = Vec::with_capacity(profile.len() + 2);
    if let Some(first) = profile.first()
        && first[0] > 0.0
    {
        p.push([0.0, first[1]]);
    }
    p.extend_from_slice(profile);
    if let Some(last) = profile.last()
        && last[0] > 0.0
    {
        p.push([0.0, last[1]]);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cylinder() -> Shape {
        Shape::Revolution {
            base: Vec3::zeros(),
            axis: Vec3::z(),
            polygon: close_profile(&[[1.0, 0.0], [1.0, 2.0]]),
            open_ends: [false, false],
            height: 2.0,
        }
    }

    #[test]
    fn distances_are_signed_and_exact_where_they_should_be() {
        let b = Shape::Box {
            min: Vec3::zeros(),
            max: Vec3::repeat(1.0),
            open_top: false,
        };
        assert!((b.distance(&Vec3::repeat(0.5)) + 0.5).abs() < 1e-12);
        assert!((b.distance(&Vec3::new(2.0, 0.5, 0.5)) - 1.0).abs() < 1e-12);
        let s = Shape::Sphere {
            center: Vec3::zeros(),
            radius: 2.0,
        };
        assert!((s.distance(&Vec3::new(3.0, 0.0, 0.0)) - 1.0).abs() < 1e-12);
        let c = cylinder();
        assert!((c.distance(&Vec3::new(0.0, 0.0, 1.0)) + 1.0).abs() < 1e-12);
        assert!((c.distance(&Vec3::new(3.0, 0.0, 1.0)) - 2.0).abs() < 1e-12);
        assert!((c.distance(&Vec3::new(0.5, 0.0, 3.0)) - 1.0).abs() < 1e-12);
        let d = Shape::Difference(
            Box::new(b.clone()),
            vec![Shape::Sphere {
                center: Vec3::repeat(0.5),
                radius: 0.25,
            }],
        );
        assert!(d.distance(&Vec3::repeat(0.5)) > 0.0);
        assert!(d.distance(&Vec3::new(0.1, 0.1, 0.1)) < 0.0);
    }

    #[test]
    fn normals_point_outwards() {
        let s = Shape::Sphere {
            center: Vec3::zeros(),
            radius: 1.0,
        };
        let n = s.normal(&Vec3::new(0.0, 1.2, 0.0), 1e-4);
        assert!((n - Vec3::y()).norm() < 1e-6);
    }
}
