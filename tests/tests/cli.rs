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
        surface_format: Default::default(),
        backend: Default::default(),
        overwrite: false,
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
    // 12 arrays, each with an 8-byte length: velocity, density, pressure, radius, saturation,
    // porosity, material, id, points, connectivity, offsets, types.
    let start = vtu.windows(2).position(|w| w == b"\n_").unwrap() + 2;
    let tail = b"\n</AppendedData>\n</VTKFile>\n".len();
    assert_eq!(
        vtu.len() - start - tail,
        12 * 8 + n * (12 + 5 * 4 + 1 + 4 + 12 + 8 + 8 + 1)
    );
    for name in ["radius", "saturation", "porosity"] {
        assert!(
            head.contains(&format!("Name=\"{name}\"")),
            "{name} missing from the VTU"
        );
    }
    // PLY: header + 11 floats, an id and a byte per particle.
    let ply = std::fs::read(d.join("frame_00002.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    assert_eq!(ply.len() - end, n * (11 * 4 + 4 + 1));
    // The walls once per run, listed beside every frame in the ParaView collection.
    let walls = std::fs::read(d.join("boundary.vtu")).unwrap();
    let walls_head = String::from_utf8_lossy(&walls[..2000]).into_owned();
    assert!(walls_head.contains(&format!("NumberOfPoints=\"{}\"", s.boundary_particles)));
    let pvd = std::fs::read_to_string(d.join("frames.pvd")).unwrap();
    assert_eq!(pvd.matches("file=\"boundary.vtu\"").count(), 3, "{pvd}");
    // Frame 0 counts among the frames written; the output's time is its own, not physics.
    assert_eq!(s.frames_written, 3);
    assert!(run["output_seconds"].as_f64().unwrap() > 0.0);
    assert!(
        run["stats"]["stage_seconds"].get("output").is_none(),
        "the physics stages hold no output"
    );
    // The surfaces are gzip-compressed binary PLY.
    let gz = std::fs::read(d.join("surface_00002.ply.gz")).unwrap();
    assert_eq!(&gz[..2], &[0x1f, 0x8b]);
    // A second run into the same directory is refused, says how to go on, and leaves every
    // file alone.
    let before: Vec<Vec<u8>> = ["frame_00001.csv", "run.json", "preview_00002.png"]
        .iter()
        .map(|f| std::fs::read(d.join(f)).unwrap())
        .collect();
    let e = loam::run_scene(&options(&d, 0.1), None, no_stop(), |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("never overwrites output") && e.contains("--overwrite") && e.contains("--until"),
        "{e}"
    );
    let after: Vec<Vec<u8>> = ["frame_00001.csv", "run.json", "preview_00002.png"]
        .iter()
        .map(|f| std::fs::read(d.join(f)).unwrap())
        .collect();
    assert!(before == after, "the refused run changed a file");
    // Any earlier output counts, not only frames: a folder with previews and run.json alone.
    let partial = tmp("outputs-partial");
    std::fs::create_dir_all(&partial).unwrap();
    for f in ["preview_00000.png", "run.json"] {
        std::fs::copy(d.join(f), partial.join(f)).unwrap();
    }
    let e = loam::run_scene(&options(&partial, 0.05), None, no_stop(), |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("1 preview(s), run.json") && e.contains("no checkpoint"),
        "{e}"
    );
    std::fs::remove_dir_all(&partial).ok();
    // With --overwrite the earlier run's output goes: a shorter run leaves none of its later
    // frames, previews, surfaces or checkpoints behind; the user's own files stay.
    std::fs::write(d.join("notes.txt"), b"mine").unwrap();
    let mut shorter = options(&d, 0.05);
    shorter.overwrite = true;
    loam::run_scene(&shorter, None, no_stop(), |_| {}).unwrap();
    for gone in [
        "frame_00002.csv",
        "preview_00002.png",
        "surface_00002.ply.gz",
        "checkpoint_00002.bin",
    ] {
        assert!(!d.join(gone).exists(), "{gone} of the earlier run is left");
    }
    assert!(d.join("frame_00001.csv").exists() && d.join("checkpoint_00001.bin").exists());
    assert_eq!(std::fs::read(d.join("notes.txt")).unwrap(), b"mine");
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

/// The options of a short run of a bundled scene at a coarse radius, CSV frames only, a
/// checkpoint at every frame.
fn coarse(scene: &str, out: &Path, radius: f64, until: f64) -> RunOptions {
    RunOptions {
        scene: SceneSource::resolve(Some(scene)).unwrap(),
        out: out.to_path_buf(),
        until: Some(until),
        fps: Some(20.0),
        formats: vec![Format::Csv],
        particle_radius: Some(radius),
        scale: None,
        checkpoint_every: Some(0.05),
        preview: false,
        surface: false,
        surface_format: Default::default(),
        backend: Default::default(),
        overwrite: false,
    }
}

/// A run interrupted in the middle of a frame (the flag set from another thread while frame 2
/// is being computed, as the signal thread of `loam` does) writes a checkpoint of the step it
/// reached, the frames so far and run.json; resumed from that checkpoint it gives the
/// uninterrupted run's frames and final state to the bit — soil (contact springs included)
/// and water with soil.
#[test]
fn an_interrupt_mid_frame_resumes_bit_for_bit() {
    for (scene, radius) in [("soil-pouring-sand", 0.002), ("dam-seepage-erosion", 0.006)] {
        let (a, b) = (tmp(&format!("{scene}-full")), tmp(&format!("{scene}-cut")));
        let until = 0.25;
        let full = loam::run_scene(&coarse(scene, &a, radius, until), None, no_stop(), |_| {}).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let cut = loam::run_scene(&coarse(scene, &b, radius, until), None, stop, move |p| {
            if p.frame == 1 {
                let flag = flag.clone();
                std::thread::spawn(move || {
                    std::thread::sleep(std::time::Duration::from_millis(30));
                    flag.store(true, std::sync::atomic::Ordering::SeqCst);
                });
            }
        })
        .unwrap();
        assert!(cut.interrupted, "{scene}: the run was interrupted");
        assert!(
            cut.last_frame < 5,
            "{scene}: it stopped early (frame {})",
            cut.last_frame
        );
        let checkpoint = cut.interrupt_checkpoint.clone().expect("an interrupt checkpoint");
        assert!(b.join(&checkpoint).is_file());
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(b.join("run.json")).unwrap()).unwrap();
        assert_eq!(run["interrupted"], serde_json::json!(true));
        assert!(!b.join(format!("frame_{:05}.csv", cut.last_frame + 1)).exists());
        let resumed = loam::resume(&b, None, no_stop(), |_| {}).unwrap();
        assert_eq!(resumed.resumed_from, Some(cut.sim_time_s));
        assert_eq!(resumed.last_frame, full.last_frame);
        for k in 0..=full.last_frame {
            let name = format!("frame_{k:05}.csv");
            let (x, y) = (
                std::fs::read(a.join(&name)).unwrap(),
                std::fs::read(b.join(&name)).unwrap(),
            );
            assert!(
                x == y,
                "{scene}: {name} differs between the uninterrupted and the resumed run"
            );
        }
        let last = format!("checkpoint_{:05}.bin", full.last_frame);
        let (ca, cb) = (
            std::fs::read(a.join(&last)).unwrap(),
            std::fs::read(b.join(&last)).unwrap(),
        );
        assert!(ca == cb, "{scene}: the final states differ");
        if scene == "soil-pouring-sand" {
            let c = loam::checkpoint::Checkpoint::read(&b.join(&last)).unwrap();
            assert!(!c.term_history.is_empty(), "the contact springs are in the checkpoint");
        }
        std::fs::remove_dir_all(&a).ok();
        std::fs::remove_dir_all(&b).ok();
    }
}

/// `resume` takes only a checkpoint the run wrote and listed, intact, and only towards a later
/// time; each refusal names the file or the time.
#[test]
fn resume_refuses_what_it_cannot_continue() {
    let d = tmp("resume-refusals");
    loam::run_scene(&coarse("soil-pouring-sand", &d, 0.004, 0.1), None, no_stop(), |_| {}).unwrap();
    let e = format!("{:#}", loam::resume(&d, None, no_stop(), |_| {}).unwrap_err());
    assert!(e.contains("at or past the end time") && e.contains("--until"), "{e}");
    let e = format!("{:#}", loam::resume(&d, Some(0.05), no_stop(), |_| {}).unwrap_err());
    assert!(e.contains("given by --until"), "{e}");
    // A stale checkpoint the run did not write is not taken.
    std::fs::copy(d.join("checkpoint_00001.bin"), d.join("checkpoint_00099.bin")).unwrap();
    // A changed byte in the run's own latest checkpoint is caught, the file named.
    let latest = d.join("checkpoint_00002.bin");
    let mut bytes = std::fs::read(&latest).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 1;
    std::fs::write(&latest, &bytes).unwrap();
    let e = format!("{:#}", loam::resume(&d, Some(0.2), no_stop(), |_| {}).unwrap_err());
    assert!(e.contains("checkpoint_00002.bin") && e.contains("checksum"), "{e}");
    // Cut short.
    std::fs::write(&latest, &bytes[..bytes.len() / 3]).unwrap();
    let e = format!("{:#}", loam::resume(&d, Some(0.2), no_stop(), |_| {}).unwrap_err());
    assert!(e.contains("checkpoint_00002.bin"), "{e}");
    // Without the index there is nothing to resume.
    std::fs::remove_file(d.join("checkpoints.json")).unwrap();
    let e = format!("{:#}", loam::resume(&d, Some(0.2), no_stop(), |_| {}).unwrap_err());
    assert!(e.contains("holds no checkpoint of its run"), "{e}");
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
