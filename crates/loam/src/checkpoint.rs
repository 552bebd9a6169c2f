//! Checkpoints: the full dynamic state in a small binary file (little endian, f64 bits as
//! they are), so that a resumed run continues bit for bit, ending in a CRC-32 of everything
//! before it (a file changed on disk or cut short is refused, naming it).

use anyhow::{Context, Result, bail};
use loam_base::{ParticleSet, Vec3};
use std::path::Path;

const MAGIC: &[u8; 8] = b"LOAMCKP6";
/// Version 5 (before the terms' history and the checksum): read with no contact history.
const MAGIC_V5: &[u8; 8] = b"LOAMCKP5";
/// Version 4 (before the solver's step memory): read with none (a projection starts cold).
const MAGIC_V4: &[u8; 8] = b"LOAMCKP4";
/// Version 3 (before the remembered saturation): read with no saturation memory.
const MAGIC_V3: &[u8; 8] = b"LOAMCKP3";
/// Version 2 (before grain rotation): read with zero angular velocities.
const MAGIC_V2: &[u8; 8] = b"LOAMCKP2";

/// What a checkpoint holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// Simulated time, s.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Last frame written.
    pub frame: u64,
    /// Next free water id.
    pub next_id: u32,
    /// Next emission time of each emitter, s.
    pub next_emission: Vec<f64>,
    /// Water particles.
    pub water: ParticleSet,
    /// Soil grains.
    pub soil: ParticleSet,
    /// The saturation each grain remembers (wetness memory; empty without water–soil coupling).
    pub saturation: Vec<f64>,
    /// The solver's step memory (`Solver::step_memory`: the pressure projection's warm start;
    /// empty without one).
    pub solver_memory: Vec<f64>,
    /// What the terms carry from step to step (`Solver::term_history`: the soil's tangential
    /// and rolling springs; empty without).
    pub term_history: Vec<f64>,
}

fn put_set(out: &mut Vec<u8>, s: &ParticleSet) {
    out.extend_from_slice(&(s.len() as u64).to_le_bytes());
    for v in s.position.iter().chain(&s.velocity).chain(&s.angular_velocity) {
        for c in v.iter() {
            out.extend_from_slice(&c.to_bits().to_le_bytes());
        }
    }
    for m in s.mass.iter().chain(&s.radius) {
        out.extend_from_slice(&m.to_bits().to_le_bytes());
    }
    for id in &s.id {
        out.extend_from_slice(&id.to_le_bytes());
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    /// The file stores angular velocities (version 3).
    rotation: bool,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8]> {
        if self.at + n > self.bytes.len() {
            bail!("the file is truncated");
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into()?))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into()?))
    }
    /// A count, then that many f64 (`what` names it in the error).
    fn list(&mut self, what: &str, total: usize) -> Result<Vec<f64>> {
        let n = self.u64()? as usize;
        if n > total / 8 {
            bail!("the file is corrupt ({what} count {n})");
        }
        (0..n).map(|_| self.f64()).collect()
    }

    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn set(&mut self) -> Result<ParticleSet> {
        let n = self.u64()? as usize;
        if n > self.bytes.len() / 8 {
            bail!("the file is corrupt (particle count {n})");
        }
        let rotation = self.rotation;
        let mut vec = |k: usize| -> Result<Vec<Vec3>> {
            (0..k)
                .map(|_| Ok(Vec3::new(self.f64()?, self.f64()?, self.f64()?)))
                .collect()
        };
        let position = vec(n)?;
        let velocity = vec(n)?;
        let angular_velocity = if rotation { vec(n)? } else { vec![Vec3::zeros(); n] };
        let mass = (0..n).map(|_| self.f64()).collect::<Result<_>>()?;
        let radius = (0..n).map(|_| self.f64()).collect::<Result<_>>()?;
        let id = (0..n).map(|_| self.u32()).collect::<Result<_>>()?;
        Ok(ParticleSet {
            position,
            velocity,
            angular_velocity,
            mass,
            radius,
            id,
        })
    }
}

impl Checkpoint {
    /// Serialises the checkpoint.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&self.time.to_bits().to_le_bytes());
        out.extend_from_slice(&self.step.to_le_bytes());
        out.extend_from_slice(&self.frame.to_le_bytes());
        out.extend_from_slice(&self.next_id.to_le_bytes());
        out.extend_from_slice(&(self.next_emission.len() as u32).to_le_bytes());
        for t in &self.next_emission {
            out.extend_from_slice(&t.to_bits().to_le_bytes());
        }
        put_set(&mut out, &self.water);
        put_set(&mut out, &self.soil);
        for list in [&self.saturation, &self.solver_memory, &self.term_history] {
            out.extend_from_slice(&(list.len() as u64).to_le_bytes());
            for s in list {
                out.extend_from_slice(&s.to_bits().to_le_bytes());
            }
        }
        let checksum = crc32fast::hash(&out);
        out.extend_from_slice(&checksum.to_le_bytes());
        out
    }

    /// Reads a checkpoint file; every error names it.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&bytes).with_context(|| format!("checkpoint {}", path.display()))
    }

    fn parse(bytes: &[u8]) -> Result<Self> {
        let known = [MAGIC, MAGIC_V5, MAGIC_V4, MAGIC_V3, MAGIC_V2];
        let Some(version) = bytes
            .get(..8)
            .and_then(|v| known.into_iter().find(|m| m.as_slice() == v))
        else {
            bail!("not a loam checkpoint (or one of an unknown version)");
        };
        let bytes = if version == MAGIC {
            let Some(body_len) = bytes.len().checked_sub(4).filter(|&n| n >= 8) else {
                bail!("the file is truncated");
            };
            let (body, stored) = bytes.split_at(body_len);
            let stored = u32::from_le_bytes(stored.try_into()?);
            if crc32fast::hash(body) != stored {
                bail!(
                    "its checksum does not match: the file is corrupt or truncated (loam resumes only from intact checkpoints)"
                );
            }
            body
        } else {
            bytes
        };
        let mut r = Reader {
            bytes,
            at: 8,
            rotation: version != MAGIC_V2,
        };
        let time = r.f64()?;
        let step = r.u64()?;
        let frame = r.u64()?;
        let next_id = r.u32()?;
        let n = r.u32()? as usize;
        if n > bytes.len() / 8 {
            bail!("the file is corrupt (emitter count {n})");
        }
        let next_emission = (0..n).map(|_| r.f64()).collect::<Result<_>>()?;
        let water = r.set()?;
        let soil = r.set()?;
        let list = |r: &mut Reader, what: &str, since: &[&[u8; 8]]| -> Result<Vec<f64>> {
            if since.contains(&version) {
                r.list(what, bytes.len())
            } else {
                Ok(Vec::new())
            }
        };
        let saturation = list(&mut r, "saturation", &[MAGIC, MAGIC_V5, MAGIC_V4])?;
        let solver_memory = list(&mut r, "solver memory", &[MAGIC, MAGIC_V5])?;
        let term_history = list(&mut r, "contact history", &[MAGIC])?;
        if r.at != bytes.len() {
            bail!("the file is corrupt ({} bytes after its end)", bytes.len() - r.at);
        }
        Ok(Checkpoint {
            time,
            step,
            frame,
            next_id,
            next_emission,
            water,
            soil,
            saturation,
            solver_memory,
            term_history,
        })
    }
}

/// One checkpoint a run wrote, as listed in its folder's `checkpoints.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IndexEntry {
    /// The file's name in the output folder.
    pub file: String,
    /// Its simulated time, s.
    pub time: f64,
    /// The last frame written before it.
    pub frame: u64,
    /// Its step.
    pub step: u64,
}

/// The checkpoint index of an output folder.
pub const INDEX: &str = "checkpoints.json";

/// The checkpoints the run in `dir` wrote, oldest first (none without an index).
pub fn read_index(dir: &Path) -> Result<Vec<IndexEntry>> {
    let path = dir.join(INDEX);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).with_context(|| format!("reading {}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// Writes the checkpoint index of `dir` (atomically).
pub fn write_index(dir: &Path, index: &[IndexEntry]) -> Result<()> {
    crate::output::write_atomic(&dir.join(INDEX), serde_json::to_string_pretty(index)?.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let mut water = ParticleSet::at_rest(
            vec![
                Vec3::new(0.1, 1.0 / 3.0, -2.5),
                Vec3::new(f64::MIN_POSITIVE, 0.0, 1e300),
            ],
            0.7,
            0.01,
        );
        water.velocity[1] = Vec3::new(-0.0, 1e-310, 3.0);
        let c = Checkpoint {
            time: 0.123456789,
            step: 77,
            frame: 3,
            next_id: 9,
            next_emission: vec![0.5, 1.0 / 7.0],
            water,
            soil: ParticleSet::default(),
            saturation: vec![0.25, 1.0],
            solver_memory: vec![1e-3, 2.0, 0.5, 0.25, 0.0, 1.0],
            term_history: vec![3.0, 7.0, 1.0, 2.5e-7],
        };
        let dir = std::env::temp_dir().join(format!("loam-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.bin");
        std::fs::write(&p, c.to_bytes()).unwrap();
        let back = Checkpoint::read(&p).unwrap();
        assert_eq!(back.to_bytes(), c.to_bytes());
        std::fs::write(&p, &c.to_bytes()[..20]).unwrap();
        let e = format!("{:#}", Checkpoint::read(&p).unwrap_err());
        assert!(e.contains(&p.display().to_string()) && e.contains("checksum"), "{e}");
        // Any changed byte is caught by the checksum, the file named.
        let bytes = c.to_bytes();
        for at in [8, bytes.len() / 2, bytes.len() - 5, bytes.len() - 1] {
            let mut bad = bytes.clone();
            bad[at] ^= 0x40;
            std::fs::write(&p, &bad).unwrap();
            let e = format!("{:#}", Checkpoint::read(&p).unwrap_err());
            assert!(e.contains("c.bin") && e.contains("checksum"), "byte {at}: {e}");
        }
        std::fs::write(&p, b"LOAMCKP6").unwrap();
        let e = format!("{:#}", Checkpoint::read(&p).unwrap_err());
        assert!(e.contains("c.bin") && e.contains("truncated"), "{e}");
        std::fs::write(&p, b"not a checkpoint at all").unwrap();
        let e = format!("{:#}", Checkpoint::read(&p).unwrap_err());
        assert!(e.contains("c.bin") && e.contains("not a loam checkpoint"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
