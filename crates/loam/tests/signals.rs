//! The `loam` binary under SIGINT and SIGTERM: a run whose frames take minutes stops within the
//! current step, writes a checkpoint, the frames so far and run.json, exits 130 (143 for TERM),
//! and resumes from that checkpoint; a second signal exits at once.
#![cfg(unix)]

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("loam-signals-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The sand funnel with grains ten million times stiffer (E = 1e12 Pa, as in issue 15): a step of ~5e-8 s, so a
/// frame of 1/30 s is ~10⁵ steps, far more than the test waits.
fn stiff_scene(dir: &Path) -> PathBuf {
    let text = include_str!("../../../scenes/soil-pouring-sand.toml")
        .replace("youngs_modulus = 1e5", "youngs_modulus = 1e12")
        .replace("particle_radius = 0.001 ", "particle_radius = 0.004 ");
    let path = dir.join("stiff.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_loam"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for the child, at most `limit`; its exit status and how long it took.
fn wait(child: &mut Child, limit: Duration) -> (i32, Duration) {
    let t = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return (status.code().expect("an exit code"), t.elapsed());
        }
        if t.elapsed() > limit {
            child.kill().ok();
            panic!("loam did not exit within {limit:?} of the signal");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until `path` exists (the run has started stepping), at most 60 s.
fn wait_for(path: &Path) {
    let t = Instant::now();
    while !path.exists() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap()
}

#[test]
fn sigint_and_sigterm_stop_within_a_step_and_the_run_resumes() {
    let dir = tmp("stop");
    let scene = stiff_scene(&dir);
    let out = dir.join("out");
    let (scene_arg, out_arg) = (scene.to_str().unwrap(), out.to_str().unwrap());
    let mut child = start(&["--quiet", "--threads", "1", "run", scene_arg, "--out", out_arg]);
    wait_for(&out.join("frame_00000.vtu"));
    std::thread::sleep(Duration::from_millis(1500));
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let (code, took) = wait(&mut child, Duration::from_secs(30));
    assert_eq!(code, 130, "SIGINT exits 130");
    assert!(took < Duration::from_secs(5), "stopped {took:?} after the signal");
    let run = run_json(&out);
    assert_eq!(run["interrupted"], serde_json::json!(true));
    assert!(
        run["stats"]["steps"].as_u64().unwrap() > 100,
        "it was stepping: {}",
        run["stats"]["steps"]
    );
    let first = run["sim_time_s"].as_f64().unwrap();
    assert!(
        first > 0.0 && first < 1.0 / 30.0,
        "stopped inside frame 1, at t = {first}"
    );
    let checkpoint = run["interrupt_checkpoint"].as_str().unwrap().to_owned();
    assert!(out.join(&checkpoint).is_file());
    // A new run into that folder is refused, and told it can resume.
    let refused = Command::new(env!("CARGO_BIN_EXE_loam"))
        .args(["--quiet", "run", scene_arg, "--out", out_arg])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1));
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(said.contains("loam resume") && said.contains("--overwrite"), "{said}");
    // Resumed from the interrupt's checkpoint, then stopped by SIGTERM: exit 143, later in time.
    let mut child = start(&["--quiet", "--threads", "1", "resume", out_arg]);
    std::thread::sleep(Duration::from_millis(2500));
    kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
    let (code, took) = wait(&mut child, Duration::from_secs(30));
    assert_eq!(code, 143, "SIGTERM exits 143");
    assert!(took < Duration::from_secs(5), "stopped {took:?} after the signal");
    let run = run_json(&out);
    assert_eq!(run["interrupted"], serde_json::json!(true));
    assert_eq!(run["resumed_from"].as_f64(), Some(first));
    assert!(run["sim_time_s"].as_f64().unwrap() > first, "the resumed run went on");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_second_signal_exits_at_once() {
    let dir = tmp("twice");
    let scene = stiff_scene(&dir);
    let out = dir.join("out");
    let mut child = start(&[
        "--quiet",
        "run",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_for(&out.join("frame_00000.vtu"));
    let pid = Pid::from_raw(child.id() as i32);
    kill(pid, Signal::SIGINT).unwrap();
    kill(pid, Signal::SIGINT).unwrap();
    let (code, took) = wait(&mut child, Duration::from_secs(30));
    assert_eq!(code, 130);
    assert!(took < Duration::from_secs(5), "{took:?}");
    // What was written before is whole: frame 0 is the complete VTU file it was.
    let vtu = std::fs::read(out.join("frame_00000.vtu")).unwrap();
    assert!(
        vtu.starts_with(b"<?xml") && vtu.ends_with(b"</VTKFile>\n"),
        "frame 0 is intact"
    );
    std::fs::remove_dir_all(&dir).ok();
}
