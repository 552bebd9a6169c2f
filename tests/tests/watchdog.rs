//! The physical watchdog on the absurd runs a new user makes (issue 15, "Found" 1): each stops
//! with an error naming the check and what to change, or warns once in `run.json`, and the
//! frames written before are kept. The scenes are the bundled WCSPH dam break, coarse, changed
//! one key at a time.

use loam::output::Format;
use loam::{RunOptions, SceneSource};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("loam-watchdog-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The WCSPH dam break at 5 cm particles (~100 water particles) with `edit` applied to its text.
fn scene(dir: &Path, edit: impl Fn(String) -> String) -> SceneSource {
    // The bundled scene removes its splash drops; these runs keep the default (stop).
    let base = include_str!("../../scenes/dam-break-wcsph.toml");
    let base: String = base
        .lines()
        .filter(|l| !l.starts_with("escaped = "))
        .collect::<Vec<_>>()
        .join("\n");
    assert!(!base.contains("escaped"), "the base scene keeps the default");
    let text = edit(base + "\n");
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    SceneSource::resolve(Some(path.to_str().unwrap())).unwrap()
}

fn run(dir: &Path, source: SceneSource, until: f64) -> (Result<loam::RunSummary, String>, PathBuf) {
    let out = dir.join("out");
    let opts = RunOptions {
        scene: source,
        out: out.clone(),
        until: Some(until),
        fps: Some(20.0),
        formats: vec![Format::Csv],
        particle_radius: Some(0.05),
        scale: None,
        checkpoint_every: None,
        preview: false,
        surface: false,
        surface_format: Default::default(),
        backend: Default::default(),
        overwrite: false,
    };
    let result = loam::run_scene(&opts, None, Arc::new(AtomicBool::new(false)), |_| {}).map_err(|e| format!("{e:#}"));
    (result, out)
}

/// The run stops with the watchdog's `check`, and its message has every one of `words`.
fn stops(result: &Result<loam::RunSummary, String>, check: &str, words: &[&str]) {
    let e = match result {
        Ok(s) => panic!("the run went to t = {} s without stopping", s.sim_time_s),
        Err(e) => e,
    };
    assert!(e.contains(&format!("watchdog `{check}`")), "{e}");
    for w in words {
        assert!(e.contains(w), "`{w}` missing from: {e}");
    }
}

#[test]
fn a_speed_of_sound_far_too_low_stops_the_run() {
    let dir = tmp("slow-sound");
    let source = scene(&dir, |t| t.replace("speed_of_sound = 90.0", "speed_of_sound = 0.5"));
    let (result, out) = run(&dir, source, 1.0);
    stops(&result, "mach", &["Mach", "raise `speed_of_sound`", "sph.dfsph"]);
    // The frame before the stop is kept, and run.json says why it stopped.
    assert!(out.join("frame_00000.csv").is_file());
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert!(run["error"].as_str().unwrap().contains("watchdog `mach`"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_fixed_step_far_above_its_bound_warns_then_stops_when_the_water_flies_off() {
    let dir = tmp("fixed-step");
    let source = scene(&dir, |t| {
        t.replace("speed_of_sound = 90.0", "speed_of_sound = 1e6")
            .replace("max_dt = 0.002", "fixed_dt = 0.01\nbound_violation = \"record\"")
    });
    let (result, _) = run(&dir, source, 1.0);
    stops(
        &result,
        "escaped",
        &["left the domain", "first id", "escaped = \"remove\""],
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn water_without_its_solver_falls_out_and_is_stopped() {
    for (name, edit, check, words) in [
        // Only the walls' term: no pressure, the column is thrown through the tank's walls.
        (
            "walls-only",
            Box::new(|t: String| t.replacen("[[terms]]\nkind = \"sph.wcsph\"\nviscosity = 0.02\n", "", 1))
                as Box<dyn Fn(String) -> String>,
            "inside_wall",
            &["inside wall `tank`", "the wall leaks"][..],
        ),
        // No term at all: the water falls through the tank's floor.
        (
            "no-term",
            Box::new(|t: String| {
                t.replacen("[[terms]]\nkind = \"sph.wcsph\"\nviscosity = 0.02\n", "", 1)
                    .replacen("[[terms]]\nkind = \"sph.akinci_boundary\"\nfriction = 0.0\n", "", 1)
            }),
            "inside_wall",
            &[
                "inside wall `tank`",
                "the wall leaks",
                "past the wall's boundary particles",
            ][..],
        ),
    ] {
        let dir = tmp(name);
        let source = scene(&dir, &edit);
        let (result, _) = run(&dir, source, 2.0);
        stops(&result, check, words);
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// A solid block under the falling column, and no term to hold the water: the water enters
/// the block, and the watchdog names the block.
#[test]
fn water_inside_a_solid_wall_is_stopped_naming_the_wall() {
    let dir = tmp("into-block");
    let source = scene(&dir, |t| {
        t.replacen("[[terms]]\nkind = \"sph.wcsph\"\nviscosity = 0.02\n", "", 1)
            .replacen("[[terms]]\nkind = \"sph.akinci_boundary\"\nfriction = 0.0\n", "", 1)
            .replace("max = [0.4, 0.4, 0.6] }", "max = [0.4, 0.4, 1.0] }")
            .replace(
                "min = [0.0, 0.0, 0.0], max = [0.4, 0.4, 1.0]",
                "min = [0.0, 0.0, 0.6], max = [0.4, 0.4, 1.0]",
            )
            + "\n[[bodies]]\nname = \"block\"\nmaterial = \"boundary\"\nwater_side = \"outside\"\n\
               shape.box = { min = [0.0, 0.0, 0.0], max = [0.6, 0.4, 0.3] }\n"
    });
    let (result, _) = run(&dir, source, 1.0);
    stops(&result, "inside_wall", &["inside wall `block`", "the wall leaks"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_emitter_faster_than_sound_stops_the_run() {
    let dir = tmp("fast-emitter");
    let source = scene(&dir, |t| {
        t + "\n[[emitters]]\nname = \"jet\"\ncenter = [0.8, 0.2, 1.0]\ndirection = [0.0, 0.0, -1.0]\n\
             radius = 0.1\nspeed = 100.0\nend = 1.0\n"
    });
    let (result, _) = run(&dir, source, 0.5);
    stops(&result, "mach", &["100", "Mach"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// With `escaped = "remove"` the particles that leave are dropped and counted, and the run
/// goes on to its end with the rest (the column falls from the domain: no term, no tank).
#[test]
fn escaped_particles_are_removed_and_counted_when_asked() {
    let dir = tmp("remove");
    let source = scene(&dir, |t| {
        let tank = t.find("[[bodies]]\nname = \"tank\"").expect("the scene's tank");
        t[..tank]
            .replacen("[[terms]]\nkind = \"sph.wcsph\"\nviscosity = 0.02\n", "", 1)
            .replacen("[[terms]]\nkind = \"sph.akinci_boundary\"\nfriction = 0.0\n", "", 1)
            .replace("max_dt = 0.002", "max_dt = 0.002\nescaped = \"remove\"")
    });
    let (result, out) = run(&dir, source, 1.0);
    let s = result.unwrap();
    assert!(s.stats.escaped_removed > 0);
    let column = s.bodies.iter().find(|b| b.name == "column").unwrap().particles as u64;
    assert!(column > 20);
    assert_eq!(
        s.water_particles as u64 + s.stats.escaped_removed,
        column,
        "every particle kept or counted"
    );
    assert!(s.stats.warnings.iter().any(|w| w.check == "escaped"));
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert!(run["stats"]["escaped_removed"].as_u64().unwrap() > 0);
    std::fs::remove_dir_all(&dir).ok();
}
