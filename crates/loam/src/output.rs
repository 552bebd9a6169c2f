//! Frame files: VTK XML unstructured grid (`.vtu`, ParaView), binary PLY (Houdini, Blender),
//! CSV; a ParaView collection (`frames.pvd`) and a JSON index (`frames.json`). Every file is
//! written to a temporary name and renamed, so a frame is complete or absent.

use anyhow::{Context, Result};
use loam_base::term::{CouplingFields, FluidFields};
use loam_base::{BoundarySet, State};
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// VTK XML unstructured grid (`.vtu`), binary appended data.
    Vtk,
    /// Binary little-endian PLY.
    Ply,
    /// Comma-separated values.
    Csv,
}

impl Format {
    fn extension(self) -> &'static str {
        match self {
            Format::Vtk => "vtu",
            Format::Ply => "ply",
            Format::Csv => "csv",
        }
    }
}

/// Material ids written per particle.
pub const MATERIAL_WATER: u8 = 0;
/// Material id of soil grains.
pub const MATERIAL_SOIL: u8 = 1;
/// Material id of boundary particles.
pub const MATERIAL_BOUNDARY: u8 = 2;

/// Added to a grain's id in the frames, so that ids are unique across water and soil (water
/// ids are below it; a grain's own id is `id − SOIL_ID_OFFSET`).
pub const SOIL_ID_OFFSET: u32 = 1 << 31;

/// The per-particle columns of a frame (water first, then soil).
pub struct FrameData {
    /// Positions, m.
    pub position: Vec<[f32; 3]>,
    /// Velocities, m/s.
    pub velocity: Vec<[f32; 3]>,
    /// Densities, kg/m³ (water; a grain's is its material's, `mass / (4/3 π r³)`).
    pub density: Vec<f32>,
    /// Pressures, Pa (water; 0 for grains).
    pub pressure: Vec<f32>,
    /// Radii, m.
    pub radius: Vec<f32>,
    /// Saturation `S` of a grain in `[0, 1]` (ERRATA 8, with wetness memory); 1 for water.
    pub saturation: Vec<f32>,
    /// Porosity: around a grain `n_k` (eq. 11), at a water particle `n_i` (eq. 10; 1 in open
    /// water); 1 without water–soil coupling.
    pub porosity: Vec<f32>,
    /// Material ids.
    pub material: Vec<u8>,
    /// Particle ids, unique across materials (grains: their id plus [`SOIL_ID_OFFSET`]).
    pub id: Vec<u32>,
}

impl FrameData {
    /// The water particles of `state`, then its soil grains, with the step's water fields and
    /// water–soil coupling fields (either may be empty).
    pub fn new(state: &State, fields: &FluidFields, coupling: &CouplingFields) -> Self {
        let f32v = |v: &loam_base::Vec3| [v.x as f32, v.y as f32, v.z as f32];
        let (w, s) = (&state.water, &state.soil);
        let field = |values: &[f64], i: usize, default: f64| values.get(i).copied().unwrap_or(default) as f32;
        let grain_density = |k: usize| s.mass[k] / (4.0 / 3.0 * std::f64::consts::PI * s.radius[k].powi(3));
        let mut d = FrameData {
            position: w.position.iter().chain(&s.position).map(f32v).collect(),
            velocity: w.velocity.iter().chain(&s.velocity).map(f32v).collect(),
            density: (0..w.len()).map(|i| field(&fields.density, i, 0.0)).collect(),
            pressure: (0..w.len()).map(|i| field(&fields.pressure, i, 0.0)).collect(),
            radius: w.radius.iter().chain(&s.radius).map(|r| *r as f32).collect(),
            saturation: vec![1.0; w.len()],
            porosity: (0..w.len()).map(|i| field(&coupling.water_porosity, i, 1.0)).collect(),
            material: vec![MATERIAL_WATER; w.len()],
            id: w.id.clone(),
        };
        for k in 0..s.len() {
            d.density.push(grain_density(k) as f32);
            d.pressure.push(0.0);
            d.saturation.push(field(&coupling.soil_saturation, k, 0.0));
            d.porosity.push(field(&coupling.soil_porosity, k, 1.0));
            d.material.push(MATERIAL_SOIL);
            d.id.push(s.id[k].wrapping_add(SOIL_ID_OFFSET));
        }
        d
    }

    /// The static boundary particles of radius `radius` (m; velocity 0, material
    /// [`MATERIAL_BOUNDARY`], ids their indices), written once per run (`boundary.vtu`).
    pub fn boundary(boundary: &BoundarySet, radius: f64) -> Self {
        let n = boundary.len();
        FrameData {
            position: boundary
                .position
                .iter()
                .map(|x| [x.x as f32, x.y as f32, x.z as f32])
                .collect(),
            velocity: vec![[0.0; 3]; n],
            density: vec![0.0; n],
            pressure: vec![0.0; n],
            radius: vec![radius as f32; n],
            saturation: vec![0.0; n],
            porosity: vec![0.0; n],
            material: vec![MATERIAL_BOUNDARY; n],
            id: (0..n as u32).collect(),
        }
    }

    fn len(&self) -> usize {
        self.position.len()
    }

    /// The scalar float columns, by name, in the order every format writes them.
    fn scalars(&self) -> [(&'static str, &[f32]); 5] {
        [
            ("density", &self.density),
            ("pressure", &self.pressure),
            ("radius", &self.radius),
            ("saturation", &self.saturation),
            ("porosity", &self.porosity),
        ]
    }
}

/// The walls' file, written once per run and listed in `frames.pvd` beside every frame.
pub const BOUNDARY_FILE: &str = "boundary.vtu";

/// Writes the static boundary, particles of radius `radius` (m), as [`BOUNDARY_FILE`] (nothing
/// when there is none).
pub fn write_boundary(dir: &Path, boundary: &BoundarySet, radius: f64) -> Result<()> {
    if boundary.is_empty() {
        return Ok(());
    }
    write_atomic(&dir.join(BOUNDARY_FILE), &vtu(&FrameData::boundary(boundary, radius)))
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.partial",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes)
        .with_context(|| format!("writing {}", tmp.display()))?;
    f.sync_all().ok();
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Writes frame `k` in every format; returns the file names.
pub fn write_frame(dir: &Path, k: usize, data: &FrameData, formats: &[Format]) -> Result<Vec<String>> {
    let mut names = Vec::new();
    for &f in formats {
        let name = format!("frame_{k:05}.{}", f.extension());
        let bytes = match f {
            Format::Vtk => vtu(data),
            Format::Ply => ply(data),
            Format::Csv => csv(data),
        };
        write_atomic(&dir.join(&name), &bytes)?;
        names.push(name);
    }
    Ok(names)
}

/// VTK XML unstructured grid with one vertex cell per particle, appended raw binary data.
pub fn vtu(d: &FrameData) -> Vec<u8> {
    let n = d.len();
    let mut blocks: Vec<(String, Vec<u8>)> = Vec::new();
    let floats = |values: &mut dyn Iterator<Item = &f32>| -> Vec<u8> { values.flat_map(|x| x.to_le_bytes()).collect() };
    blocks.push((
        "<DataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\"".into(),
        floats(&mut d.velocity.iter().flatten()),
    ));
    for (name, values) in d.scalars() {
        blocks.push((
            format!("<DataArray type=\"Float32\" Name=\"{name}\""),
            floats(&mut values.iter()),
        ));
    }
    blocks.push(("<DataArray type=\"UInt8\" Name=\"material\"".into(), d.material.clone()));
    blocks.push((
        "<DataArray type=\"UInt32\" Name=\"id\"".into(),
        d.id.iter().flat_map(|x| x.to_le_bytes()).collect(),
    ));
    let point_data = blocks.len();
    blocks.push((
        "<DataArray type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\"".into(),
        floats(&mut d.position.iter().flatten()),
    ));
    let mut conn = Vec::with_capacity(n * 8);
    let mut offs = Vec::with_capacity(n * 8);
    for i in 0..n as i64 {
        conn.extend_from_slice(&i.to_le_bytes());
        offs.extend_from_slice(&(i + 1).to_le_bytes());
    }
    let types = vec![1u8; n]; // VTK_VERTEX
    blocks.push(("<DataArray type=\"Int64\" Name=\"connectivity\"".into(), conn));
    blocks.push(("<DataArray type=\"Int64\" Name=\"offsets\"".into(), offs));
    blocks.push(("<DataArray type=\"UInt8\" Name=\"types\"".into(), types));
    let mut offset = 0usize;
    let tags: Vec<String> = blocks
        .iter()
        .map(|(tag, data)| {
            let t = format!("{tag} format=\"appended\" offset=\"{offset}\"/>");
            offset += 8 + data.len();
            t
        })
        .collect();
    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n");
    xml.push_str(&format!(
        "<UnstructuredGrid>\n<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n"
    ));
    xml.push_str("<PointData Scalars=\"pressure\" Vectors=\"velocity\">\n");
    for t in &tags[..point_data] {
        xml.push_str(t);
        xml.push('\n');
    }
    xml.push_str("</PointData>\n<Points>\n");
    xml.push_str(&tags[point_data]);
    xml.push_str("\n</Points>\n<Cells>\n");
    for t in &tags[point_data + 1..] {
        xml.push_str(t);
        xml.push('\n');
    }
    xml.push_str("</Cells>\n</Piece>\n</UnstructuredGrid>\n<AppendedData encoding=\"raw\">\n_");
    let mut out = xml.into_bytes();
    for (_, data) in &blocks {
        out.extend_from_slice(&(data.len() as u64).to_le_bytes());
        out.extend_from_slice(data);
    }
    out.extend_from_slice(b"\n</AppendedData>\n</VTKFile>\n");
    out
}

/// The name of rank `rank`'s piece of frame `k` in a run over ranks (`frame_00012_piece_0003.vtu`).
pub fn piece_name(k: usize, rank: usize) -> String {
    format!("frame_{k:05}_piece_{rank:04}.vtu")
}

/// The parallel VTK file (`.pvtu`) of a frame written as `pieces` (the files [`vtu`] writes,
/// one per rank, beside it): ParaView reads it as one dataset.
pub fn pvtu(pieces: &[String]) -> Vec<u8> {
    let empty = FrameData::new(&State::default(), &FluidFields::default(), &CouplingFields::default());
    let mut xml = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"PUnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<PUnstructuredGrid GhostLevel=\"0\">\n<PPointData Scalars=\"pressure\" Vectors=\"velocity\">\n<PDataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\"/>\n",
    );
    for (name, _) in empty.scalars() {
        xml.push_str(&format!("<PDataArray type=\"Float32\" Name=\"{name}\"/>\n"));
    }
    xml.push_str("<PDataArray type=\"UInt8\" Name=\"material\"/>\n<PDataArray type=\"UInt32\" Name=\"id\"/>\n");
    xml.push_str("</PPointData>\n<PPoints>\n<PDataArray type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\"/>\n</PPoints>\n");
    for p in pieces {
        xml.push_str(&format!("<Piece Source=\"{p}\"/>\n"));
    }
    xml.push_str("</PUnstructuredGrid>\n</VTKFile>\n");
    xml.into_bytes()
}

/// Binary little-endian PLY: x y z vx vy vz density pressure radius saturation porosity
/// (float), id (uint), material (uchar).
pub fn ply(d: &FrameData) -> Vec<u8> {
    let n = d.len();
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment loam frame\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\nproperty float vx\nproperty float vy\nproperty float vz\n"
    );
    for (name, _) in d.scalars() {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("property uint id\nproperty uchar material\nend_header\n");
    let mut out = header.into_bytes();
    let scalars = d.scalars();
    out.reserve(n * (4 * (6 + scalars.len()) + 5));
    for i in 0..n {
        for x in d.position[i].iter().chain(&d.velocity[i]) {
            out.extend_from_slice(&x.to_le_bytes());
        }
        for (_, values) in &scalars {
            out.extend_from_slice(&values[i].to_le_bytes());
        }
        out.extend_from_slice(&d.id[i].to_le_bytes());
        out.push(d.material[i]);
    }
    out
}

/// CSV with a header line.
pub fn csv(d: &FrameData) -> Vec<u8> {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(d.len() * 120);
    s.push_str("id,x,y,z,vx,vy,vz,density,pressure,radius,saturation,porosity,material\n");
    for i in 0..d.len() {
        let (x, v) = (d.position[i], d.velocity[i]);
        let _ = write!(s, "{},{},{},{},{},{},{}", d.id[i], x[0], x[1], x[2], v[0], v[1], v[2]);
        for (_, values) in d.scalars() {
            let _ = write!(s, ",{}", values[i]);
        }
        let _ = writeln!(s, ",{}", d.material[i]);
    }
    s.into_bytes()
}

/// One entry of the frame index.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameEntry {
    /// Frame number.
    pub frame: usize,
    /// Simulated time, s.
    pub time: f64,
    /// Files of this frame.
    pub files: Vec<String>,
}

/// Rewrites `frames.json` and, when VTK frames exist, the ParaView collection `frames.pvd`.
pub fn write_index(dir: &Path, frames: &[FrameEntry]) -> Result<()> {
    write_atomic(
        &dir.join("frames.json"),
        serde_json::to_string_pretty(frames)?.as_bytes(),
    )?;
    let vtus: Vec<(f64, &String)> = frames
        .iter()
        .filter_map(|f| {
            let frame = f.files.iter().find(|n| n.ends_with(".pvtu"));
            frame
                .or_else(|| f.files.iter().find(|n| n.ends_with(".vtu")))
                .map(|n| (f.time, n))
        })
        .collect();
    if !vtus.is_empty() {
        let mut s =
            String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\">\n<Collection>\n");
        let walls = dir.join(BOUNDARY_FILE).is_file();
        for (t, name) in vtus {
            s.push_str(&format!("<DataSet timestep=\"{t}\" part=\"0\" file=\"{name}\"/>\n"));
            if walls {
                s.push_str(&format!(
                    "<DataSet timestep=\"{t}\" part=\"1\" file=\"{BOUNDARY_FILE}\"/>\n"
                ));
            }
        }
        s.push_str("</Collection>\n</VTKFile>\n");
        write_atomic(&dir.join("frames.pvd"), s.as_bytes())?;
    }
    Ok(())
}

/// The per-frame outputs loam writes, by the start of their names.
const FRAME_PREFIXES: [&str; 3] = ["frame_", "preview_", "surface_"];

/// The run-wide files loam writes into an output folder.
const RUN_FILES: [&str; 7] = [
    "run.json",
    "run-config.json",
    "frames.json",
    "frames.pvd",
    "checkpoints.json",
    "rank-checkpoints.json",
    "boundary.vtu",
];

/// The frame index of a per-frame output's name (`frame_00012.vtu` → 12).
pub fn frame_number(name: &str) -> Option<usize> {
    let rest = FRAME_PREFIXES.iter().find_map(|p| name.strip_prefix(p))?;
    rest.get(..5)?.parse().ok()
}

/// Whether `name` is a file loam writes into an output folder (frames, previews, surfaces,
/// checkpoints, the run files, and their `.partial` leftovers).
fn is_loam_output(name: &str) -> bool {
    let name = name.strip_suffix(".partial").unwrap_or(name);
    frame_number(name).is_some()
        || (name.starts_with("checkpoint_") && name.contains(".bin"))
        || RUN_FILES.contains(&name)
}

/// The output of an earlier run in `dir` (what a new run refuses to overwrite), sorted.
pub fn earlier_output(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| is_loam_output(&n.to_string_lossy())))
        .collect();
    found.sort();
    Ok(found)
}

/// A short description of output files: how many of each kind (`3 frames, 3 previews, run.json`).
pub fn describe_files(files: &[PathBuf]) -> String {
    let names: Vec<String> = files
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let count = |prefix: &str| names.iter().filter(|n| n.starts_with(prefix)).count();
    let mut parts = Vec::new();
    for (prefix, what) in [
        ("frame_", "frame file(s)"),
        ("preview_", "preview(s)"),
        ("surface_", "surface(s)"),
        ("checkpoint_", "checkpoint(s)"),
    ] {
        let n = count(prefix);
        if n > 0 {
            parts.push(format!("{n} {what}"));
        }
    }
    parts.extend(names.iter().filter(|n| RUN_FILES.contains(&n.as_str())).cloned());
    parts.join(", ")
}

/// Frames, previews and surfaces already in `dir`.
pub fn existing_frames(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .is_some_and(|n| frame_number(&n.to_string_lossy()).is_some())
                })
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names and types of the data arrays in a VTK XML header, in order.
    fn arrays(xml: &str, tag: &str) -> Vec<String> {
        xml.split(tag)
            .skip(1)
            .map(|a| {
                let attr = |key: &str| {
                    a.split(key)
                        .nth(1)
                        .and_then(|r| r.split('"').nth(1))
                        .unwrap_or("")
                        .to_owned()
                };
                format!("{} {} {}", attr("type="), attr("Name="), attr("NumberOfComponents="))
            })
            .collect()
    }

    /// A `.pvtu` names every piece and declares exactly the arrays a piece holds, in order, so
    /// that ParaView joins the pieces.
    #[test]
    fn a_parallel_frame_lists_its_pieces_and_their_arrays() {
        let state = State {
            water: loam_base::ParticleSet::at_rest(vec![loam_base::Vec3::zeros(); 3], 1.0, 0.01),
            ..State::default()
        };
        let piece = vtu(&FrameData::new(
            &state,
            &FluidFields::default(),
            &CouplingFields::default(),
        ));
        let piece = String::from_utf8_lossy(&piece);
        let header = &piece[..piece.find("<Cells>").unwrap()];
        let names = [piece_name(7, 0), piece_name(7, 1)];
        let parallel = String::from_utf8(pvtu(&names)).unwrap();
        assert_eq!(arrays(&parallel, "<PDataArray "), arrays(header, "<DataArray "));
        for n in &names {
            assert!(parallel.contains(&format!("<Piece Source=\"{n}\"/>")), "{parallel}");
        }
        assert_eq!(frame_number(&names[1]), Some(7), "a piece counts as its frame's output");
    }
}
