#!/usr/bin/env bash
# One-command check on a machine with a real GPU (about 3–5 minutes from a cold build):
# builds the GPU crate, runs its kernel parity tests and the whole-scene parity tests against
# the CPU with a missing adapter counted as a failure, and the GPU benchmark of the coupled
# step at the issue's sizes, and the DFSPH solves. Usage: xtask/gpu-check.sh [SIZES]
# (SIZES like 100000,500000,1800000). Prints the adapter, every test and the stage timings.
set -euo pipefail
cd "$(dirname "$0")/.."
sizes="${1:-100000,500000,1800000}"
export LOAM_REQUIRE_GPU=1
command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
cargo test --release -p gpu -- --nocapture 2>&1 | grep -Ev "XDG_RUNTIME_DIR"
cargo test --release -p integration-tests gpu_backend -- --nocapture 2>&1 | grep -Ev "XDG_RUNTIME_DIR"
cargo run --release --quiet -p gpu --bin loam-bench-gpu -- --sizes "$sizes" --reps 5 2>&1 | grep -Ev "XDG_RUNTIME_DIR"
# The DFSPH pressure solves per convergence-check interval (1, 2, 4, 8 iterations per read-back).
cargo run --release --quiet -p gpu --bin loam-bench-gpu -- --dfsph --sizes 200000,800000 --reps 5 2>&1 | grep -Ev "XDG_RUNTIME_DIR"
