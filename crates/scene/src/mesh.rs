//! Triangle meshes from OBJ files, with a generalized-winding-number inside test
//! ([Jacobson 2013]): `w(x) = Σ_t Ω_t(x) / 4π`, the solid angles of the
//! triangles seen from `x` ([Oosterom 1983]). `w` is 1 inside and 0 outside a
//! closed mesh and degrades gracefully (≈ ½ across a hole) where the mesh has small holes.

use loam_base::{Real, Vec3};

/// A triangle soup with its bounding box.
#[derive(Debug, Clone)]
pub struct TriangleMesh {
    vertices: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    lo: Vec3,
    hi: Vec3,
    /// Edges used by one triangle only (0 for a closed mesh).
    pub boundary_edges: usize,
    /// Total length of those edges, m.
    pub boundary_length: Real,
}

/// Why a mesh cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// The file has no triangle.
    #[error("the mesh has no triangles (an OBJ needs `v x y z` and `f i j k` lines)")]
    Empty,
    /// A face refers to a vertex that does not exist.
    #[error("line {line}: face index {index} is out of range (the file has {vertices} vertices)")]
    BadIndex {
        /// Line in the OBJ file.
        line: usize,
        /// The index written.
        index: i64,
        /// Vertices defined so far.
        vertices: usize,
    },
    /// A line could not be read.
    #[error("line {line}: cannot read `{text}`")]
    Syntax {
        /// Line in the OBJ file.
        line: usize,
        /// The line.
        text: String,
    },
    /// The mesh has holes too large for the inside test.
    #[error(
        "the mesh is not closed: {edges} edges belong to one triangle only ({length:.3e} m of open edges, \
         {percent:.1} % of the mesh size); close the holes (e.g. MeshLab \"Close Holes\") or use a watertight mesh"
    )]
    NotClosed {
        /// Open edges.
        edges: usize,
        /// Their total length, m.
        length: Real,
        /// That length relative to the bounding-box diagonal, %.
        percent: Real,
    },
}

impl TriangleMesh {
    /// Parses OBJ text (`v` and `f` lines; polygons are fanned into triangles; other lines ignored),
    /// scales by `scale` and translates by `translate`.
    pub fn from_obj(text: &str, scale: Real, translate: Vec3) -> Result<Self, MeshError> {
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = raw.trim();
            let mut it = line.split_whitespace();
            match it.next() {
                Some("v") => {
                    let c: Vec<Real> = it.take(3).filter_map(|v| v.parse().ok()).collect();
                    if c.len() != 3 || !c.iter().all(|v| v.is_finite()) {
                        return Err(MeshError::Syntax {
                            line: k + 1,
                            text: line.to_owned(),
                        });
                    }
                    vertices.push(Vec3::new(c[0], c[1], c[2]) * scale + translate);
                }
                Some("f") => {
                    let mut idx = Vec::new();
                    for tok in it {
                        let first = tok.split('/').next().unwrap_or("");
                        let i: i64 = first.parse().map_err(|_| MeshError::Syntax {
                            line: k + 1,
                            text: line.to_owned(),
                        })?;
                        let resolved = if i < 0 { vertices.len() as i64 + i } else { i - 1 };
                        if resolved < 0 || resolved as usize >= vertices.len() {
                            return Err(MeshError::BadIndex {
                                line: k + 1,
                                index: i,
                                vertices: vertices.len(),
                            });
                        }
                        idx.push(resolved as u32);
                    }
                    for j in 1..idx.len().saturating_sub(1) {
                        triangles.push([idx[0], idx[j], idx[j + 1]]);
                    }
                }
                _ => {}
            }
        }
        Self::new(vertices, triangles)
    }

    /// A mesh from vertices and triangles; checks that it is not empty and nearly closed.
    pub fn new(vertices: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        if triangles.is_empty() {
            return Err(MeshError::Empty);
        }
        let (lo, hi) = vertices
            .iter()
            .fold((Vec3::repeat(Real::MAX), Vec3::repeat(Real::MIN)), |(a, b), v| {
                (a.inf(v), b.sup(v))
            });
        let mut edges: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        for t in &triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        let open: Vec<(u32, u32)> = edges.iter().filter(|(_, n)| **n == 1).map(|(e, _)| *e).collect();
        let length: Real = open
            .iter()
            .map(|(a, b)| (vertices[*a as usize] - vertices[*b as usize]).norm())
            .sum();
        let diagonal = (hi - lo).norm();
        let mesh = TriangleMesh {
            vertices,
            triangles,
            lo,
            hi,
            boundary_edges: open.len(),
            boundary_length: length,
        };
        // Small holes (open edges adding up to less than 5 % of the size) are bridged by the
        // winding number; larger openings make "inside" meaningless.
        if length > 0.05 * diagonal {
            return Err(MeshError::NotClosed {
                edges: open.len(),
                length,
                percent: 100.0 * length / diagonal,
            });
        }
        Ok(mesh)
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Bounding box, m.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (self.lo, self.hi)
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// True without triangles (never, after `new`).
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    fn corners(&self, t: &[u32; 3]) -> [Vec3; 3] {
        t.map(|i| self.vertices[i as usize])
    }

    /// Generalized winding number at `x` (1 inside, 0 outside).
    pub fn winding_number(&self, x: &Vec3) -> Real {
        let mut sum = 0.0;
        for t in &self.triangles {
            let [a, b, c] = self.corners(t).map(|v| v - x);
            let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
            let num = a.dot(&b.cross(&c));
            let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
            sum += 2.0 * num.atan2(den);
        }
        sum / (4.0 * std::f64::consts::PI)
    }

    /// Distance to the nearest triangle, negative where the winding number exceeds ½, m.
    pub fn signed_distance(&self, x: &Vec3) -> Real {
        let d = self
            .triangles
            .iter()
            .map(|t| point_triangle_distance(x, &self.corners(t)))
            .fold(Real::INFINITY, Real::min);
        if self.winding_number(x) > 0.5 { -d } else { d }
    }
}

/// Distance from `p` to the triangle `t` (Ericson, Real-Time Collision Detection §5.1.5), m.
fn point_triangle_distance(p: &Vec3, t: &[Vec3; 3]) -> Real {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (p - (a + ab * v)).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (p - (a + ac * w)).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (p - (a + ab * v + ac * w)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    const CUBE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
        f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";

    #[test]
    fn cube_inside_outside_and_distance() {
        let m = TriangleMesh::from_obj(CUBE, 1.0, Vec3::zeros()).unwrap();
        assert_eq!(m.boundary_edges, 0);
        assert!((m.winding_number(&Vec3::repeat(0.5)).abs() - 1.0).abs() < 1e-9);
        assert!(m.winding_number(&Vec3::new(2.0, 0.5, 0.5)).abs() < 1e-9);
        assert!((m.signed_distance(&Vec3::new(1.5, 0.5, 0.5)) - 0.5).abs() < 1e-12);
    }

    /// A UV sphere of radius 1 with `n` segments around and `n/2` rings, as OBJ text.
    fn uv_sphere(n: usize, skip_triangle: Option<usize>) -> String {
        let rings = n / 2;
        let mut s = String::from("v 0 0 1\nv 0 0 -1\n");
        for i in 1..rings {
            let th = std::f64::consts::PI * i as f64 / rings as f64;
            for j in 0..n {
                let ph = 2.0 * std::f64::consts::PI * j as f64 / n as f64;
                s.push_str(&format!(
                    "v {} {} {}\n",
                    th.sin() * ph.cos(),
                    th.sin() * ph.sin(),
                    th.cos()
                ));
            }
        }
        let v = |i: usize, j: usize| 3 + (i - 1) * n + (j % n); // 1-based, ring i ≥ 1
        let mut faces = Vec::new();
        for j in 0..n {
            faces.push(format!("f 1 {} {}", v(1, j), v(1, j + 1)));
            faces.push(format!("f 2 {} {}", v(rings - 1, j + 1), v(rings - 1, j)));
        }
        for i in 1..rings - 1 {
            for j in 0..n {
                faces.push(format!("f {} {} {}", v(i, j), v(i + 1, j), v(i + 1, j + 1)));
                faces.push(format!("f {} {} {}", v(i, j), v(i + 1, j + 1), v(i, j + 1)));
            }
        }
        for (k, f) in faces.iter().enumerate() {
            if Some(k) != skip_triangle {
                s.push_str(f);
                s.push('\n');
            }
        }
        s
    }

    #[test]
    fn small_hole_is_tolerated_by_the_winding_number() {
        let closed = TriangleMesh::from_obj(&uv_sphere(160, None), 1.0, Vec3::zeros()).unwrap();
        assert_eq!(closed.boundary_edges, 0);
        // One triangle near the equator removed: a hole 0.12 m around against a 3.5 m diagonal.
        let holed = TriangleMesh::from_obj(&uv_sphere(160, Some(160 * 40)), 1.0, Vec3::zeros()).unwrap();
        assert_eq!(holed.boundary_edges, 3);
        for x in [
            Vec3::zeros(),
            Vec3::new(0.9, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.95),
            Vec3::new(0.6, 0.6, 0.1),
        ] {
            assert!(
                holed.winding_number(&x) > 0.99,
                "inside at {x:?}: {}",
                holed.winding_number(&x)
            );
            assert!(holed.signed_distance(&x) < 0.0);
        }
        for x in [
            Vec3::new(1.1, 0.0, 0.0),
            Vec3::new(0.0, 0.0, -1.2),
            Vec3::new(2.0, 2.0, 2.0),
        ] {
            assert!(holed.winding_number(&x) < 0.01, "outside at {x:?}");
        }
    }

    #[test]
    fn small_hole_is_bridged_large_hole_is_an_error() {
        // Drop one triangle of a finely split face? The cube's triangles are large: removing one
        // opens 3 edges of total length 2 + √2 ≈ 3.4 m against a 1.7 m diagonal: an error.
        let open: String = CUBE
            .lines()
            .filter(|l| *l != "f 5 6 7")
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(matches!(
            TriangleMesh::from_obj(&open, 1.0, Vec3::zeros()),
            Err(MeshError::NotClosed { .. })
        ));
        assert_eq!(
            TriangleMesh::from_obj("v 0 0 0\n", 1.0, Vec3::zeros()).unwrap_err(),
            MeshError::Empty
        );
        assert!(matches!(
            TriangleMesh::from_obj("v 0 0 0\nf 1 2 3\n", 1.0, Vec3::zeros()),
            Err(MeshError::BadIndex { .. })
        ));
    }
}
