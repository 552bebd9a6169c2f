//! Runs through the `loam` library: resume equals the uninterrupted run bit for bit, outputs
//! are complete and atomic, finished frames are never overwritten.

use loam::output::Format;
use loam::{RunOptions, SceneSource};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("loam-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn options(out: &Path, until: f64) -> RunOptions {
    RunOptions {
        scene: SceneSource::resolve(Some("dam-break")).unwrap(),
        out: out.to_path_buf(),
        until: Some(until),
        fps: Some(20.0),
        formats: vec![Format::Csv, Format::Vtk, Format::Ply],
        particle_radius: Some(0.025),
        scale: None,
        checkpoint_every: Some(0.05),
        preview: true,
        surface: true,
        backend: Default::default(),
    }
}

fn no_stop() -> Arc<AtomicBool> {
    Arc::new(AtomicBool::new(false))
}

#[test]
fn resume_reproduces_the_uninterrupted_run_bit_for_bit() {
    let (a, b) = (tmp("full"), tmp("resumed"));
    loam::run_scene(&options(&a, 0.15), None, no_stop(), |_| {}).unwrap();
    // The same run stopped at 0.05 s (a checkpoint at frame 1), then resumed to 0.15 s.
    loam::run_scene(&options(&b, 0.05), None, no_stop(), |_| {}).unwrap();
    let s = loam::resume(&b, Some(0.15), no_stop(), |_| {}).unwrap();
    assert_eq!(s.resumed_from, Some(0.05));
    for k in 0..=3 {
        for ext in ["csv", "vtu", "ply", "png"] {
            let name = if ext == "png" {
                format!("preview_{k:05}.png")
            } else {
                format!("frame_{k:05}.{ext}")
            };
            let (x, y) = (
                std::fs::read(a.join(&name)).unwrap(),
                std::fs::read(b.join(&name)).unwrap(),
            );
            assert!(x == y, "{name} differs between the uninterrupted and the resumed run");
        }
    }
    let ca = std::fs::read(a.join("checkpoint_00003.bin")).unwrap();
    let cb = std::fs::read(b.join("checkpoint_00003.bin")).unwrap();
    assert_eq!(ca, cb, "the final states are identical to the bit");
    std::fs::remove_dir_all(&a).ok();
    std::fs::remove_dir_all(&b).ok();
}

#[test]
fn outputs_are_complete_indexed_and_never_overwritten() {
    let d = tmp("outputs");
    let s = loam::run_scene(&options(&d, 0.1), None, no_stop(), |_| {}).unwrap();
    assert_eq!(s.last_frame, 2);
    assert!(s.stats.steps > 0 && s.stats.stage_seconds.contains_key("density"));
    let names: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !names.iter().any(|n| n.contains(".partial")),
        "no temporary file is left: {names:?}"
    );
    for f in [
        "run.json",
        "frames.json",
        "frames.pvd",
        "run-config.json",
        "frame_00002.vtu",
        "preview_00002.png",
    ] {
        assert!(names.iter().any(|n| n == f), "{f} missing: {names:?}");
    }
    // run.json has the figures users look for.
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("run.json")).unwrap()).unwrap();
    for key in [
        "sim_time_s",
        "wall_time_s",
        "water_particles",
        "boundary_particles",
        "bodies",
        "terms",
        "stats",
        "dt_mean_s",
    ] {
        assert!(run.get(key).is_some(), "run.json lacks {key}");
    }
    // Every step is counted under the bound that set it; the default scene's incompressible
    // water reports its solves (iterations, convergence).
    let counted: u64 = run["stats"]["active_bound_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(counted, run["stats"]["steps"].as_u64().unwrap());
    assert!(run["stats"]["term_seconds"]["sph.dfsph"].as_f64().unwrap() > 0.0);
    let density_solve = &run["stats"]["projection"]["density"];
    assert!(density_solve["iterations"].as_u64().unwrap() >= 2 * density_solve["solves"].as_u64().unwrap());
    assert_eq!(density_solve["unconverged"].as_u64(), Some(0));
    // The VTU header declares the particle count and its appended data has the right length.
    let vtu = std::fs::read(d.join("frame_00002.vtu")).unwrap();
    let head = String::from_utf8_lossy(&vtu[..vtu.len().min(2000)]).into_owned();
    let n = s.water_particles;
    assert!(head.contains(&format!("NumberOfPoints=\"{n}\"")));
    // 9 arrays, each with an 8-byte length: 3×4 + 4 + 4 + 1 + 4 + 3×4 + 8 + 8 + 1 bytes per particle.
    let start = vtu.windows(2).position(|w| w == b"\n_").unwrap() + 2;
    let tail = b"\n</AppendedData>\n</VTKFile>\n".len();
    assert_eq!(
        vtu.len() - start - tail,
        9 * 8 + n * (12 + 4 + 4 + 1 + 4 + 12 + 8 + 8 + 1)
    );
    // PLY: header + 8 floats, an int and a byte per particle.
    let ply = std::fs::read(d.join("frame_00002.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    assert_eq!(ply.len() - end, n * (8 * 4 + 4 + 1));
    // A second run into the same directory is refused and leaves the frames alone.
    let before = std::fs::read(d.join("frame_00001.csv")).unwrap();
    let e = loam::run_scene(&options(&d, 0.1), None, no_stop(), |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("never overwrites a finished frame"), "{e}");
    assert_eq!(std::fs::read(d.join("frame_00001.csv")).unwrap(), before);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn atomic_write_replaces_whole_files_and_leaves_no_partial_on_failure() {
    let d = tmp("atomic");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("frame_00000.csv");
    loam::output::write_atomic(&p, b"old").unwrap();
    loam::output::write_atomic(&p, b"new content").unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), b"new content");
    let missing = d.join("no-such-dir").join("x.csv");
    assert!(loam::output::write_atomic(&missing, b"x").is_err());
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn ctrl_c_stops_after_the_current_frame_with_valid_output() {
    let d = tmp("interrupt");
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let s = loam::run_scene(&options(&d, 0.2), None, stop, move |p| {
        if p.frame == 1 {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    })
    .unwrap();
    assert!(s.interrupted);
    assert_eq!(s.last_frame, 1);
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["interrupted"], serde_json::json!(true));
    assert!(d.join("frame_00001.vtu").exists() && !d.join("frame_00002.vtu").exists());
    std::fs::remove_dir_all(&d).ok();
}
