//! `loam-validate [--full] [--ranks N] [--out DIR] [CASE …]`: runs the validation cases and writes
//! the report (default `target/validation`). Exits non-zero if a case misses its threshold.
//! `--ranks N` runs the paper's example scenes (funnels, bunny, chess flood, dams, valley) split
//! over N ranks (threads of this process) against the same gates.

use anyhow::{Result, bail};
use std::path::PathBuf;
use validation::{Mode, cases, report};

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

fn run() -> Result<()> {
    let mut full = false;
    let mut ranks = 1;
    let mut out = PathBuf::from("target/validation");
    let mut only = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--full" => full = true,
            "--ranks" => {
                ranks = args
                    .next()
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|&n| n >= 1)
                    .ok_or_else(|| anyhow::anyhow!("--ranks needs a whole number ≥ 1"))?
            }
            "--out" => {
                out = args
                    .next()
                    .map(PathBuf::from)
                    .ok_or_else(|| anyhow::anyhow!("--out needs a directory"))?
            }
            "-h" | "--help" => {
                println!(
                    "loam-validate [--full] [--ranks N] [--out DIR] [CASE ...]\ncases: {}",
                    cases::CASES.join(", ")
                );
                return Ok(());
            }
            c if cases::CASES.contains(&c) => only.push(c.to_owned()),
            other => bail!("unknown argument `{other}`; cases: {}", cases::CASES.join(", ")),
        }
    }
    let mode = Mode { full, ranks };
    let mut results = Vec::new();
    for &case in cases::CASES {
        if !only.is_empty() && !only.iter().any(|c| c == case) {
            continue;
        }
        if !full && only.is_empty() && cases::FULL_ONLY.contains(&case) {
            println!("{case:<36} skipped (runs with --full)");
            continue;
        }
        let t = std::time::Instant::now();
        let r = cases::run(case, mode)?;
        let gate = r
            .gated_level
            .and_then(|i| r.levels.get(i))
            .map_or(f64::NAN, |l| l.error);
        println!(
            "{:<36} {}  error {:.3e} (threshold {:.1e}), order {}, {:.1} s",
            case,
            if r.passed { "pass" } else { "FAIL" },
            gate,
            r.threshold,
            r.observed_order.map_or("-".into(), |o| format!("{o:.2}")),
            t.elapsed().as_secs_f64()
        );
        results.push(r);
    }
    report::write(&out, &report::Machine::detect(full), &results)?;
    let failed: Vec<&str> = results.iter().filter(|r| !r.passed).map(|r| r.case.as_str()).collect();
    println!("report: {}", out.join("report.md").display());
    if !failed.is_empty() {
        bail!("{} case(s) missed their threshold: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}
