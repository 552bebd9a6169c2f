//! The `loam` binary's flags and messages (issue 15, "Found" 6–8): negative numbers reach
//! loam's own checks, zero and absurd values are errors that say why, `RUST_LOG` works, and
//! `loam check` says how long a stiff scene would take in words a person reads.

use std::process::Command;

fn loam(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("loam-flags-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_loam"))
        .args(args)
        .envs(env.iter().copied())
        .current_dir(std::env::temp_dir())
        .env("LOAM_TEST_DIR", &dir)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_flags_are_errors_that_say_why_and_touch_nothing() {
    let out = std::env::temp_dir().join(format!("loam-flags-out-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["run", "--particle-radius", "-1", "--out", o],
            "--particle-radius must be a positive number of metres, got -1",
        ),
        (&["run", "--fps", "-5", "--out", o], "--fps must be a positive number"),
        (
            &["run", "--until", "0", "--out", o],
            "--until must be a positive number of seconds, got 0",
        ),
        (
            &["run", "--checkpoint-every", "0", "--out", o],
            "--checkpoint-every must be a positive simulated time",
        ),
        (&["--threads", "0", "run", "--out", o], "--threads must be at least 1"),
        (&["--threads", "100000", "run", "--out", o], "more than 4× the"),
        (
            &["run", "--fps", "1e9", "--out", o],
            "are more than 100000: lower --fps",
        ),
        (
            &["check", "dam-break", "--scale", "-2"],
            "--scale must be a positive number, got -2",
        ),
        (
            &["resume", o, "--until", "-1"],
            "--until must be a positive number of seconds, got -1",
        ),
    ];
    for (args, expected) in cases {
        let (code, _, err) = loam(args, &[]);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.contains(expected), "{args:?}: `{expected}` missing from: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!out.exists(), "a refused run created its output folder");
}

#[test]
fn rust_log_says_what_the_run_does() {
    let out = std::env::temp_dir().join(format!("loam-flags-log-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (code, _, err) = loam(
        &[
            "--quiet",
            "run",
            "--until",
            "0.05",
            "--checkpoint-every",
            "0.05",
            "--out",
            out.to_str().unwrap(),
        ],
        &[("RUST_LOG", "info")],
    );
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("run starts") && err.contains("scene=dam-break"), "{err}");
    assert!(err.contains("checkpoint written"), "{err}");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn check_says_how_long_a_stiff_scene_would_take() {
    let dir = std::env::temp_dir().join(format!("loam-flags-stiff-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("stiff.toml");
    let text =
        include_str!("../../../scenes/soil-pouring-sand.toml").replace("youngs_modulus = 1e5", "youngs_modulus = 1e12");
    std::fs::write(&scene, text).unwrap();
    let (code, said, err) = loam(&["check", scene.to_str().unwrap()], &[]);
    assert_eq!(code, 0, "{err}");
    let line = said
        .lines()
        .find(|l| l.contains("estimated wall time"))
        .expect("an estimate");
    // Hours or days on any machine this runs on (1e8 steps of ~1 ms).
    assert!(
        line.contains(" h per simulated second") || line.contains(" days per simulated second"),
        "{line}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
