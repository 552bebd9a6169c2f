//! loam's developer tasks (the xtask pattern: plain Rust, no extra tools).
//!
//! * `cargo xtask verify`: rustfmt check, clippy with warnings denied, all tests, the quick
//!   validation; one summary line at the end. This is the project's test command.
//! * `cargo xtask validate [--full]`: the validation cases; writes `target/validation/`.
//! * `cargo xtask bench [--quick]`: the criterion benchmarks (`BENCH_QUICK=1` with `--quick`).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf();
    let result = match args.first().map(String::as_str) {
        Some("verify") => verify(&root),
        Some("validate") => validate(&root, args.iter().any(|a| a == "--full")).map(|_| ()),
        Some("bench") => bench(&root, args.iter().any(|a| a == "--quick")),
        _ => {
            eprintln!("usage: cargo xtask <verify | validate [--full] | bench [--quick]>");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}

fn cargo(root: &Path) -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(root);
    c
}

fn run(step: &str, mut cmd: Command) -> Result<(), String> {
    eprintln!("xtask: {step}: {cmd:?}");
    let status = cmd
        .status()
        .map_err(|e| format!("{step}: could not start: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{step} failed ({status})"))
    }
}

fn verify(root: &Path) -> Result<(), String> {
    let start = Instant::now();
    let mut done: Vec<String> = Vec::new();
    let summary = |done: &[String], failed: Option<&str>| {
        let mins = start.elapsed().as_secs_f64() / 60.0;
        match failed {
            None => println!("verify: ok — {} ({mins:.1} min)", done.join(", ")),
            Some(f) => println!(
                "verify: FAILED at {f} — passed: {} ({mins:.1} min)",
                if done.is_empty() {
                    "nothing".into()
                } else {
                    done.join(", ")
                }
            ),
        }
    };
    let steps: Vec<(&str, Command)> = vec![
        ("fmt", {
            let mut c = cargo(root);
            c.args(["fmt", "--all", "--check"]);
            c
        }),
        ("clippy", {
            let mut c = cargo(root);
            c.args([
                "clippy",
                "--workspace",
                "--all-targets",
                "--release",
                "--",
                "-D",
                "warnings",
            ]);
            c
        }),
        ("tests", {
            let mut c = cargo(root);
            c.args(["test", "--workspace", "--release"]);
            c
        }),
    ];
    for (name, cmd) in steps {
        if let Err(e) = run(name, cmd) {
            summary(&done, Some(name));
            return Err(e);
        }
        done.push(name.to_owned());
    }
    match validate(root, false) {
        Ok(dir) => {
            done.push(format!(
                "quick validation (report: {})",
                dir.join("report.md").display()
            ));
            summary(&done, None);
            Ok(())
        }
        Err(e) => {
            summary(&done, Some("validation"));
            Err(e)
        }
    }
}

fn validate(root: &Path, full: bool) -> Result<PathBuf, String> {
    let out = root.join("target").join("validation");
    let mut c = cargo(root);
    c.args([
        "run",
        "--release",
        "--quiet",
        "-p",
        "validation",
        "--bin",
        "loam-validate",
        "--",
        "--out",
    ]);
    c.arg(&out);
    if full {
        c.arg("--full");
    }
    run(
        if full {
            "validation (full)"
        } else {
            "validation (quick)"
        },
        c,
    )?;
    Ok(out)
}

fn bench(root: &Path, quick: bool) -> Result<(), String> {
    let mut c = cargo(root);
    c.args(["bench", "-p", "benches"]);
    if quick {
        c.env("BENCH_QUICK", "1");
    }
    run("bench", c)
}
