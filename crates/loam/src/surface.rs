//! Water surface meshes per frame with `splashsurf_lib` (SPH-kernel level set and marching
//! cubes): kernel support 4r as in the simulation, marching-cubes cells of r/2, iso level 0.6
//! of the rest density. Written as binary little-endian PLY, gzip-compressed by default
//! ([`SurfaceFormat`]), or Wavefront OBJ text.

use anyhow::{Result, anyhow};
use loam_base::Vec3;
use std::fmt::Write as _;

/// How surface meshes are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceFormat {
    /// Binary PLY, gzip-compressed (`.ply.gz`, ~5× smaller than OBJ; `gunzip` gives the PLY).
    #[default]
    #[value(name = "ply.gz")]
    #[serde(rename = "ply.gz")]
    PlyGz,
    /// Binary little-endian PLY (`.ply`, ~2× smaller than OBJ; Houdini, Blender, ParaView, MeshLab).
    Ply,
    /// Wavefront OBJ text (`.obj`).
    Obj,
}

impl SurfaceFormat {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            SurfaceFormat::PlyGz => "ply.gz",
            SurfaceFormat::Ply => "ply",
            SurfaceFormat::Obj => "obj",
        }
    }
}

/// A triangle mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceMesh {
    /// Vertices, m.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles (vertex indices).
    pub triangles: Vec<[usize; 3]>,
}

/// Reconstructs the surface of water particles of radius `particle_radius` (m).
pub fn reconstruct(positions: &[Vec3], particle_radius: f64) -> Result<SurfaceMesh> {
    if positions.is_empty() {
        return Ok(SurfaceMesh::default());
    }
    let r = particle_radius as f32;
    let pts: Vec<nalgebra::Vector3<f32>> = positions
        .iter()
        .map(|x| nalgebra::Vector3::new(x.x as f32, x.y as f32, x.z as f32))
        .collect();
    let params = splashsurf_lib::Parameters::new(r, 4.0 * r, 0.5 * r);
    let rec = splashsurf_lib::reconstruct_surface::<i64, f32>(&pts, &params)
        .map_err(|e| anyhow!("surface reconstruction failed: {e}"))?;
    let mesh = rec.mesh;
    Ok(SurfaceMesh {
        vertices: mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
        triangles: mesh.triangles,
    })
}

impl SurfaceMesh {
    /// The mesh's file in `format`.
    pub fn encode(&self, format: SurfaceFormat) -> Result<Vec<u8>> {
        Ok(match format {
            SurfaceFormat::Obj => self.to_obj(),
            SurfaceFormat::Ply => self.to_ply(),
            SurfaceFormat::PlyGz => {
                use std::io::Write as _;
                let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
                gz.write_all(&self.to_ply())?;
                gz.finish()?
            }
        })
    }

    /// Binary little-endian PLY: float vertices, faces as `uchar` counts and `uint` indices.
    pub fn to_ply(&self) -> Vec<u8> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment loam water surface (splashsurf_lib)\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
            self.vertices.len(),
            self.triangles.len()
        );
        let mut out = header.into_bytes();
        out.reserve(12 * self.vertices.len() + 13 * self.triangles.len());
        for c in self.vertices.iter().flatten() {
            out.extend_from_slice(&c.to_le_bytes());
        }
        for t in &self.triangles {
            out.push(3);
            for &i in t {
                out.extend_from_slice(&(i as u32).to_le_bytes());
            }
        }
        out
    }

    /// Wavefront OBJ text.
    pub fn to_obj(&self) -> Vec<u8> {
        let mut s = String::with_capacity(self.vertices.len() * 40 + self.triangles.len() * 24);
        s.push_str("# loam water surface (splashsurf_lib)\n");
        for v in &self.vertices {
            let _ = writeln!(s, "v {} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s.into_bytes()
    }

    /// Enclosed volume by the divergence theorem, m³ (for closed, consistently oriented meshes).
    pub fn volume(&self) -> f64 {
        let p = |i: usize| {
            Vec3::new(
                self.vertices[i][0] as f64,
                self.vertices[i][1] as f64,
                self.vertices[i][2] as f64,
            )
        };
        self.triangles
            .iter()
            .map(|t| p(t[0]).dot(&p(t[1]).cross(&p(t[2]))) / 6.0)
            .sum::<f64>()
            .abs()
    }

    /// Edges used by exactly one triangle (0 for a closed mesh).
    pub fn open_edges(&self) -> usize {
        let mut edges: std::collections::HashMap<(usize, usize), u32> = std::collections::HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        edges.values().filter(|n| **n == 1).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ball of water particles gives a closed surface enclosing the ball's volume.
    #[test]
    fn ball_of_particles_gives_a_closed_sphere() {
        let (radius, r) = (0.2, 0.005);
        let n = (radius / (2.0 * r)) as i64 + 1;
        let mut pts = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    let x = Vec3::new(i as f64, j as f64, k as f64) * (2.0 * r);
                    if x.norm() <= radius - r {
                        pts.push(x);
                    }
                }
            }
        }
        let mesh = reconstruct(&pts, r).unwrap();
        assert!(mesh.triangles.len() > 1000);
        assert_eq!(mesh.open_edges(), 0, "the surface is closed");
        let expected = 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        let v = mesh.volume();
        assert!((v / expected - 1.0).abs() < 0.1, "volume {v} vs {expected}");
        assert!(mesh.to_obj().starts_with(b"# loam"));
        // The PLY holds the same mesh: its header's counts, and every vertex and face to the byte.
        let ply = mesh.to_ply();
        let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let head = String::from_utf8_lossy(&ply[..end]).into_owned();
        assert!(
            head.contains(&format!("element vertex {}", mesh.vertices.len())),
            "{head}"
        );
        assert_eq!(ply.len() - end, 12 * mesh.vertices.len() + 13 * mesh.triangles.len());
        let t = mesh.triangles[7];
        let at = end + 12 * mesh.vertices.len() + 13 * 7;
        let index = |k: usize| u32::from_le_bytes(ply[at + 1 + 4 * k..at + 5 + 4 * k].try_into().unwrap()) as usize;
        assert_eq!((ply[at], index(0), index(1), index(2)), (3, t[0], t[1], t[2]));
        // The compressed file unpacks to the PLY, and is smaller than the OBJ.
        let gz = mesh.encode(SurfaceFormat::PlyGz).unwrap();
        let mut unpacked = Vec::new();
        std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&gz[..]), &mut unpacked).unwrap();
        assert!(unpacked == ply);
        assert!(
            gz.len() * 3 < mesh.to_obj().len(),
            "{} against {}",
            gz.len(),
            mesh.to_obj().len()
        );
    }
}
