//! loam's developer tasks (the xtask pattern: plain Rust, no extra tools).
//!
//! * `cargo xtask tidy`: every `ERRATA N`, reference key and `VALIDATION §N` cited in the code
//!   and the docs exists in `docs/` (`tidy.rs`); `verify` runs it first.
//! * `cargo xtask verify`: rustfmt check, clippy with warnings denied, one build of the tests
//!   and binaries (`VERIFY_FEATURES`), all tests, the quick validation (the binaries run from
//!   `target/release/`); a summary line and a closing `verify: N passed, M failed` line at the
//!   end. This is the project's test command.
//! * `cargo xtask validate [--full]`: the validation cases; writes `target/validation/`.
//! * `cargo xtask bench [--quick]`: the criterion benchmarks (`BENCH_QUICK=1` with `--quick`).
//! * `cargo xtask bench-gpu [--sizes N,N,…] [--reps K]`: the coupled step on the GPU, ms per
//!   stage (`loam-bench-gpu`; default sizes 100k, 500k, 1.8M particles). `verify` runs it at a small
//!   size so that it is tested (on lavapipe in CI: not performance figures), and the default
//!   scene on `loam run --backend gpu` for 0.05 s.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, ExitCode, Stdio};
use std::time::Instant;

mod tidy;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf();
    let ok = match args.first().map(String::as_str) {
        Some("verify") => verify(&root),
        Some("tidy") => run_tidy(&root),
        Some("validate") => {
            run(
                "validation",
                validate_command(&root, args.iter().any(|a| a == "--full")),
            )
            .ok
        }
        Some("bench") => {
            let mut c = cargo(&root);
            c.args(["bench", "-p", "benches"]);
            if args.iter().any(|a| a == "--quick") {
                c.env("BENCH_QUICK", "1");
            }
            run("bench", c).ok
        }
        Some("bench-gpu") => run("gpu bench", bench_gpu_command(&root, &args[1..])).ok,
        _ => {
            eprintln!(
                "usage: cargo xtask <verify | tidy | validate [--full] | bench [--quick] | bench-gpu [--sizes N,N,…] [--reps K]>"
            );
            return ExitCode::from(2);
        }
    };
    if ok { ExitCode::SUCCESS } else { ExitCode::FAILURE }
}

fn cargo(root: &Path) -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(root);
    c
}

/// What a step printed and how it ended.
struct Outcome {
    ok: bool,
    passed: u64,
    failed: u64,
}

/// Runs `cmd`, echoing its standard output, and adds up cargo's `test result: … N passed;
/// M failed` lines and the validation's `CASE pass|FAIL` lines.
fn run(step: &str, mut cmd: Command) -> Outcome {
    eprintln!("xtask: {step}: {cmd:?}");
    cmd.stdout(Stdio::piped());
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("xtask: {step}: could not start: {e}");
            return Outcome {
                ok: false,
                passed: 0,
                failed: 1,
            };
        }
    };
    let (mut passed, mut failed) = (0, 0);
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            println!("{line}");
            if let Some(rest) = line.strip_prefix("test result: ") {
                for part in rest.split(';') {
                    let words: Vec<&str> = part.split_whitespace().collect();
                    let n = |w: &str| {
                        words
                            .iter()
                            .position(|x| *x == w)
                            .and_then(|k| k.checked_sub(1))
                            .and_then(|k| words[k].parse::<u64>().ok())
                    };
                    passed += n("passed").unwrap_or(0);
                    failed += n("failed").unwrap_or(0);
                }
            } else {
                match line.split_whitespace().nth(1) {
                    Some("pass") => passed += 1,
                    Some("FAIL") => failed += 1,
                    _ => {}
                }
            }
        }
    }
    let ok = child.wait().map(|s| s.success()).unwrap_or(false);
    if !ok {
        eprintln!("xtask: {step} failed");
    }
    Outcome { ok, passed, failed }
}

fn validate_command(root: &Path, full: bool) -> Command {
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
    c.arg(root.join("target").join("validation"));
    if full {
        c.arg("--full");
    }
    c
}

/// The features of every `verify` step: the GPU backend's whole-scene tests, the CLI's
/// `--backend gpu` and the MPI check (`loam-mpi-check`).
const VERIFY_FEATURES: &str = "integration-tests/gpu,loam/gpu,loam/mpi";

/// A binary that `verify`'s build step made (`target/release/NAME`, or under
/// `CARGO_TARGET_DIR`).
fn release_binary(root: &Path, name: &str) -> std::path::PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), Into::into);
    target.join("release").join(name)
}

fn bench_gpu_command(root: &Path, args: &[String]) -> Command {
    let mut c = cargo(root);
    c.args([
        "run",
        "--release",
        "--quiet",
        "-p",
        "gpu",
        "--bin",
        "loam-bench-gpu",
        "--",
    ]);
    c.args(args);
    c
}

/// The `tidy` check; prints each missing citation target.
fn run_tidy(root: &Path) -> bool {
    eprintln!("xtask: tidy: citations in the code and the docs against docs/");
    match tidy::check(root, &root.join("docs")) {
        Ok(problems) if problems.is_empty() => true,
        Ok(problems) => {
            for p in &problems {
                eprintln!("tidy: {p}");
            }
            eprintln!(
                "xtask: tidy failed: {} citation(s) without a target in docs/",
                problems.len()
            );
            false
        }
        Err(e) => {
            eprintln!("xtask: tidy failed: {e}");
            false
        }
    }
}

/// Mesa's software Vulkan driver (lavapipe), which the GPU tests run on where there is no GPU.
const VULKAN_PACKAGES: [&str; 2] = ["mesa-vulkan-drivers", "libvulkan1"];

/// Open MPI and the libclang its Rust bindings are generated with: the MPI check
/// (`loam-mpi-check` under `mpirun`, feature `loam/mpi`).
const MPI_PACKAGES: [&str; 3] = ["openmpi-bin", "libopenmpi-dev", "libclang-dev"];

/// Whether one of the folders `dirs` holds a file whose name `matches`.
fn any_file_in<P: AsRef<Path>>(dirs: impl IntoIterator<Item = P>, matches: impl Fn(&str) -> bool) -> bool {
    dirs.into_iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(Result::ok)
        .any(|e| matches(&e.file_name().to_string_lossy()))
}

/// True when a Vulkan driver is installed (an ICD manifest in the loader's search path).
fn has_vulkan_driver() -> bool {
    any_file_in(
        [
            "/usr/share/vulkan/icd.d",
            "/etc/vulkan/icd.d",
            "/usr/local/share/vulkan/icd.d",
        ],
        |name| name.ends_with(".json"),
    )
}

/// True when `mpirun`, Open MPI's headers and a `libclang.so` are installed.
fn has_mpi() -> bool {
    let mpirun = Command::new("mpirun")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let headers = Command::new("mpicc")
        .arg("--showme:incdirs")
        .output()
        .is_ok_and(|o| o.status.success());
    // Debian's libclang-dev puts libclang.so under /usr/lib/llvm-N/lib.
    let llvm: Vec<std::path::PathBuf> = std::fs::read_dir("/usr/lib")
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("llvm-"))
        .map(|e| e.path().join("lib"))
        .collect();
    let libclang = any_file_in(llvm, |name| name.starts_with("libclang.so"));
    mpirun && headers && libclang
}

/// Installs `packages` with apt-get when `present` says they are missing and this is a root
/// shell with apt; otherwise an error that says which packages to install (`what` they are
/// for).
fn ensure_packages(packages: &[&str], present: fn() -> bool, what: &str) -> Result<(), String> {
    if present() {
        return Ok(());
    }
    let install = format!("apt-get install -y {}", packages.join(" "));
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.starts_with(b"0\n"));
    let apt = Path::new("/usr/bin/apt-get").exists();
    if !(root && apt) {
        return Err(format!("{what}: run `sudo {install}`"));
    }
    eprintln!("xtask: {what}: installing {} (apt-get)", packages.join(" "));
    let ok = Command::new("apt-get")
        .arg("update")
        .arg("-qq")
        .status()
        .is_ok_and(|s| s.success())
        && Command::new("apt-get")
            .args(["install", "-y", "-qq"])
            .args(packages)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .status()
            .is_ok_and(|s| s.success());
    if !ok || !present() {
        return Err(format!("{what}: installing failed: run `{install}`"));
    }
    Ok(())
}

/// Makes sure the GPU tests and the MPI check can run: installs Mesa's Vulkan driver and Open
/// MPI when they are missing and this is a root shell with apt, or says at once which packages
/// to install. Also returns the environment the GPU tests expect (`WGPU_BACKEND=vulkan`,
/// `LOAM_REQUIRE_GPU=1`) unless the caller set it.
fn prepare_tests() -> Result<Vec<(&'static str, &'static str)>, String> {
    ensure_packages(
        &VULKAN_PACKAGES,
        has_vulkan_driver,
        "the GPU tests need a Vulkan driver (Mesa's lavapipe on a machine without a GPU)",
    )?;
    ensure_packages(&MPI_PACKAGES, has_mpi, "the MPI check needs Open MPI and libclang")?;
    Ok([("WGPU_BACKEND", "vulkan"), ("LOAM_REQUIRE_GPU", "1")]
        .into_iter()
        .filter(|(key, _)| std::env::var_os(key).is_none())
        .collect())
}

fn verify(root: &Path) -> bool {
    let start = Instant::now();
    let gpu_env = match prepare_tests() {
        Ok(env) => env,
        Err(e) => {
            eprintln!("xtask: {e}");
            println!("verify: FAILED before the tests: {e}");
            println!("verify: 0 passed, 1 failed");
            return false;
        }
    };
    if !run_tidy(root) {
        println!("verify: FAILED at tidy");
        println!("verify: 0 passed, 1 failed");
        return false;
    }
    let mut steps: Vec<(&str, Command)> = Vec::new();
    let mut fmt = cargo(root);
    fmt.args(["fmt", "--all", "--check"]);
    steps.push(("fmt", fmt));
    let mut clippy = cargo(root);
    clippy.args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--release",
        "--features",
        VERIFY_FEATURES,
    ]);
    clippy.args(["--", "-D", "warnings"]);
    steps.push(("clippy", clippy));
    // One build for every later step: the test harnesses and the binaries with one feature set,
    // so no step compiles the workspace again (`cargo run -p X` would resolve X's features on its
    // own and rebuild wgpu and every crate above it; that cost a cold verify about 5 minutes).
    let mut build = cargo(root);
    build.args([
        "build",
        "--workspace",
        "--release",
        "--bins",
        "--tests",
        "--features",
        VERIFY_FEATURES,
    ]);
    steps.push(("build", build));
    let mut test = cargo(root);
    // Every crate's tests, and the GPU backend's whole-scene tests (`integration-tests/gpu`).
    test.args(["test", "--workspace", "--release", "--features", VERIFY_FEATURES]);
    steps.push(("tests", test));
    // The default dam break (DFSPH) on the GPU backend (lavapipe in CI), briefly: the backend
    // switch works.
    let smoke = root.join("target").join("gpu-smoke");
    let _ = std::fs::remove_dir_all(&smoke);
    let mut gpu_run = Command::new(release_binary(root, "loam"));
    gpu_run.current_dir(root);
    gpu_run.args([
        "run",
        "dam-break",
        "--backend",
        "gpu",
        "--until",
        "0.05",
        "--quiet",
        "--out",
    ]);
    gpu_run.arg(&smoke);
    steps.push(("gpu run (dam-break, 0.05 s)", gpu_run));
    // The README's main command picks the command line among the package's binaries (with
    // verify's features, so nothing is compiled again).
    let mut readme_run = cargo(root);
    readme_run.args([
        "run",
        "--release",
        "--quiet",
        "-p",
        "loam",
        "--features",
        "loam/gpu,loam/mpi",
        "--",
        "--version",
    ]);
    steps.push(("cargo run -p loam (the README's command)", readme_run));
    let mut bench = Command::new(release_binary(root, "loam-bench-gpu"));
    bench.current_dir(root);
    bench.args(["--sizes", "5000,20000", "--reps", "2"]);
    steps.push(("gpu bench (small)", bench));
    let mut dfsph_bench = Command::new(release_binary(root, "loam-bench-gpu"));
    dfsph_bench.current_dir(root);
    dfsph_bench.args(["--dfsph", "--sizes", "5000", "--reps", "1"]);
    steps.push(("gpu bench (DFSPH solves, small)", dfsph_bench));
    // A coupled scene run over 2 and 4 MPI ranks (own particles, ghosts and migrants sent
    // over MPI, the step reduced over ranks) against one process's run (issue 16; one thread a
    // rank: the ranks share the cores).
    for ranks in ["2", "4"] {
        let mut mpi = Command::new("mpirun");
        mpi.current_dir(root);
        mpi.env("RAYON_NUM_THREADS", "1");
        mpi.args(["--allow-run-as-root", "--oversubscribe", "-np", ranks]);
        mpi.arg(release_binary(root, "loam-mpi-check"));
        mpi.arg(root.join("tests").join("scenes").join("decomposition-mixture.toml"));
        mpi.arg("--adaptive");
        steps.push((
            if ranks == "2" {
                "mpi check (2 ranks)"
            } else {
                "mpi check (4 ranks)"
            },
            mpi,
        ));
    }
    // The DFSPH dam break over 2 ranks: the solves' sums over ranks and the ghosts' velocities
    // exchanged between iterations.
    let mut mpi = Command::new("mpirun");
    mpi.current_dir(root);
    mpi.env("RAYON_NUM_THREADS", "1");
    mpi.args(["--allow-run-as-root", "--oversubscribe", "-np", "2"]);
    mpi.arg(release_binary(root, "loam-mpi-check"));
    mpi.args(["dam-break", "--scale", "0.125", "--until", "0.04"]);
    steps.push(("mpi check (DFSPH dam break, 2 ranks)", mpi));
    // `loam run` and `loam resume` under mpirun, as a user runs them (parallel VTK frames, a
    // checkpoint per rank, the resumed run's last frame byte for byte the straight run's).
    let mut mpi_run = Command::new("sh");
    mpi_run.current_dir(root);
    mpi_run.arg(root.join("xtask").join("mpi-run-check.sh"));
    mpi_run.arg(release_binary(root, "loam"));
    steps.push(("mpi run and resume (2 ranks)", mpi_run));
    let mut validate = Command::new(release_binary(root, "loam-validate"));
    validate.current_dir(root);
    validate.arg("--out").arg(root.join("target").join("validation"));
    steps.push(("quick validation", validate));

    let (mut passed, mut failed) = (0, 0);
    let mut done = vec!["tidy".to_owned()];
    let mut failed_step = None;
    for (name, mut cmd) in steps {
        cmd.envs(gpu_env.iter().copied());
        let o = run(name, cmd);
        passed += o.passed;
        failed += o.failed;
        if !o.ok {
            failed_step = Some(name);
            failed = failed.max(1);
            break;
        }
        done.push(match name {
            "tests" => format!("tests ({} passed)", o.passed),
            "quick validation" => format!("quick validation ({} cases, target/validation/report.md)", o.passed),
            other => other.to_owned(),
        });
    }
    let minutes = start.elapsed().as_secs_f64() / 60.0;
    match failed_step {
        None => println!("verify: ok — {} in {minutes:.1} min", done.join(", ")),
        Some(step) => println!(
            "verify: FAILED at {step} after {minutes:.1} min (ok: {})",
            if done.is_empty() {
                "nothing".into()
            } else {
                done.join(", ")
            }
        ),
    }
    println!("verify: {passed} passed, {failed} failed");
    failed_step.is_none()
}
