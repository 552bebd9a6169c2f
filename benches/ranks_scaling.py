#!/usr/bin/env python3
"""Strong and weak scaling of a run over MPI ranks (issue 16), on this machine, in one run.

    cargo build --release -p loam --features mpi
    python3 benches/ranks_scaling.py [--steps 100] [--scenes dam-break-wcsph,dam-break,soil-pouring-clay]

For each scene, `loam-bench-ranks` (target/release) under `mpirun`:
  * strong scaling: the scene at `--scale S` in one process (the plain solver, 1 and 2
    threads), over 1 rank (1 thread: the rank machinery's overhead) and over 2 ranks (1 thread
    each);
  * weak scaling: `--scale S/2` over 1 rank against `--scale S` over 2 ranks.
Prints a markdown table: seconds per step, particle-steps per second, communication share of
the slowest rank, bytes sent per step and rank, ghosts per rank, and beside them that each run
is sane: the largest water compression ρ/ρ0 − 1 after the last step and the particles lost. Times are this machine's;
compare them only within one run.
"""

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "target", "release", "loam-bench-ranks")


def bench(scene, scale, ranks, threads, steps):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    # `--bind-to none`: Open MPI binds a run of one or two ranks to one core each by default,
    # which would put a 2-thread process on one core.
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "--bind-to", "none", "-np", str(ranks), BENCH, scene,
           "--scale", str(scale), "--steps", str(steps)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{out.stderr[-2000:]}")
    line = [l for l in out.stdout.splitlines() if l.startswith("{")][-1]
    return json.loads(line)


def row(label, r):
    slowest = max(r["per_rank"], key=lambda p: p["seconds_per_step"])
    ghosts = "/".join(str(p["ghosts"]) for p in r["per_rank"])
    sent = "/".join(f"{p['bytes_sent_per_step'] / 1e3:.0f}" for p in r["per_rank"])
    return (f"| {label} | {r['water'] + r['soil']} | {r['ranks']} × {r['threads_per_rank']} | "
            f"{r['seconds_per_step'] * 1e3:.2f} | {r['particle_steps_per_second'] / 1e6:.3f} | "
            f"{slowest['communication_share'] * 100:.0f} % | {sent} | {ghosts} | "
            f"{r['density_deviation'] * 100:.2f} % | {r['particles_lost']} |")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--scale", type=float, default=4.0)
    p.add_argument("--scenes", default="dam-break-wcsph,dam-break,soil-pouring-clay")
    a = p.parse_args()
    if not os.path.exists(BENCH):
        sys.exit("build it first: cargo build --release -p loam --features mpi")
    print(f"machine: {os.cpu_count()} cores; {a.steps} steps from each scene's start\n")
    print("| run | particles | ranks × threads | ms/step | M particle-steps/s | communication (slowest rank) | kB sent/step, per rank | ghosts per rank | max compression ρ/ρ0 − 1 | particles lost |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for scene in a.scenes.split(","):
        one_2 = bench(scene, a.scale, 1, 2, a.steps)
        one_1 = bench(scene, a.scale, 1, 1, a.steps)
        two = bench(scene, a.scale, 2, 1, a.steps)
        half = bench(scene, a.scale / 2, 1, 1, a.steps)
        n = one_2["water"] + one_2["soil"]
        for label, r in (("2 threads", one_2), ("1 thread", one_1)):
            o = r["one_process"]
            print(f"| {scene}, one process, {label} | {n} | 1 × {r['threads_per_rank']} | {o['seconds_per_step'] * 1e3:.2f} | "
                  f"{n / o['seconds_per_step'] / 1e6:.3f} | – | – | – | {o['density_deviation'] * 100:.2f} % | {o['particles_lost']} |")
        print(row(f"{scene}, 1 rank (strong)", one_1))
        print(row(f"{scene}, 2 ranks (strong)", two))
        print(row(f"{scene} at half size, 1 rank (weak)", half))
        print(row(f"{scene}, 2 ranks (weak)", two))
        strong = one_1["seconds_per_step"] / two["seconds_per_step"]
        weak = half["seconds_per_step"] / two["seconds_per_step"]
        base = one_1["one_process"]["seconds_per_step"] / two["seconds_per_step"]
        print(f"|  ↳ {scene}: strong speed-up over 1 rank {strong:.2f}× (over one process on 1 thread {base:.2f}×); "
              f"weak efficiency {weak * 100:.0f} % | | | | | | | | | |")


if __name__ == "__main__":
    main()
