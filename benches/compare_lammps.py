#!/usr/bin/env python3
"""loam's DEM beside LAMMPS's own granular benchmark, in one run on one machine (issue 14).

    python3 benches/compare_lammps.py [--steps 2000] [--loam-steps 200] [--threads 1 2] [--warm 3000]

LAMMPS runs its bundled `bench/in.chute` (32 000 grains, `pair_style gran/hooke/history`, spring
history and rotation through `nve/sphere`, a chute at 26 degrees; from the wheel's
`share/lammps/bench`) lengthened from 100 to STEPS steps; loam runs its dense settled packing
(`loam-bench-dem`, `dem.contact` alone, LOAM_STEPS timed steps after WARM settling steps: 3000
leave the 32 000-grain block at rest with about 6 contacts a grain, which the table shows) at
the same grain count, and then with `capillary.bridge`. Each at 1 and 2 threads (`OMP_NUM_THREADS` with LAMMPS's
OPENMP styles, `-sf omp -pk omp N`; `RAYON_NUM_THREADS`). It prints a Markdown table: grain-steps
per second and per thread, and beside each timing what shows the run is sane — for LAMMPS the
atoms kept (none lost), its neighbours per atom and the kinetic energy at the start and end; for
loam the overlapping contacts per grain, the kinetic energy per grain and the top speed at the
end.

Install (Debian 12): `pip install lammps==2025.7.22.4.0` and `apt-get install libmpich12`; the
wheel's `lmp` links `libmpi.so.12`, which this script provides by a link to MPICH's library
in a temporary directory on `LD_LIBRARY_PATH` (benches/README.md).
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPICH = "/usr/lib/x86_64-linux-gnu/libmpich.so.12"
INSTALL = ("install LAMMPS with `pip install lammps==2025.7.22.4.0` and MPICH with "
           "`apt-get install libmpich12` (benches/README.md)")


def lammps_files():
    """The `lmp` executable and the bench directory of the installed wheel."""
    try:
        import lammps  # noqa: F401  (only to find the package's files)
    except ImportError:
        raise SystemExit(f"error: the Python package `lammps` is not installed: {INSTALL}")
    bench = os.path.join(os.path.dirname(lammps.__file__), "share", "lammps", "bench")
    lmp = shutil.which("lmp") or os.path.join(sys.prefix, "bin", "lmp")
    for path, what in ((lmp, "the `lmp` executable"), (os.path.join(bench, "in.chute"), "bench/in.chute")):
        if not os.path.exists(path):
            raise SystemExit(f"error: {what} not found at {path}: {INSTALL}")
    if not os.path.exists(MPICH):
        raise SystemExit(f"error: {MPICH} not found: {INSTALL}")
    return lmp, bench


def run_lammps(lmp, bench, steps, threads, workdir):
    """LAMMPS's in.chute for `steps` steps on `threads` OpenMP threads: its figures and sanity."""
    script = open(os.path.join(bench, "in.chute")).read()
    if not re.search(r"^run\s+100\s*$", script, re.M):
        raise SystemExit("error: bench/in.chute no longer ends with `run 100`; check the wheel's version")
    with open(os.path.join(workdir, "in.chute"), "w") as f:
        f.write(re.sub(r"^run\s+100\s*$", f"run             {steps}", script, flags=re.M))
    shutil.copy(os.path.join(bench, "data.chute"), workdir)
    libs = os.path.join(workdir, "lib")
    os.makedirs(libs, exist_ok=True)
    if not os.path.exists(os.path.join(libs, "libmpi.so.12")):
        os.symlink(MPICH, os.path.join(libs, "libmpi.so.12"))
    env = dict(os.environ, OMP_NUM_THREADS=str(threads),
               LD_LIBRARY_PATH=libs + os.pathsep + os.environ.get("LD_LIBRARY_PATH", ""))
    args = [lmp, "-in", "in.chute", "-log", "none"]
    if threads > 1:
        args += ["-sf", "omp", "-pk", "omp", str(threads)]
    out = subprocess.run(args, cwd=workdir, env=env, capture_output=True, text=True)
    text = out.stdout + out.stderr
    loop = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", text)
    if out.returncode != 0 or not loop:
        raise SystemExit(f"error: LAMMPS failed (rc {out.returncode}):\n{text[-3000:]}")
    wall, done, atoms = float(loop.group(1)), int(loop.group(3)), int(loop.group(4))
    omp = re.search(r"(\d+) OpenMP thread\(s\) per MPI task", text)
    thermo = re.findall(r"^\s*(\d+)\s+(\d+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s*$", text, re.M)
    neighs = re.search(r"Ave neighs/atom = ([0-9.eE+-]+)", text)
    return {
        "code": "LAMMPS 2025.7.22 in.chute" + (" (OPENMP styles)" if threads > 1 else ""),
        "threads": int(omp.group(1)) if omp else threads,
        "grains": atoms,
        "steps": done,
        "wall_s": wall,
        "grain_steps_per_s": atoms * done / wall,
        "sanity": (f"{atoms} atoms kept, {float(neighs.group(1)):.1f} neighbours/atom, "
                   f"KE {float(thermo[0][2]):.4g} → {float(thermo[-1][2]):.4g} (LJ units)"
                   if thermo and neighs else "thermo not found"),
    }


def run_loam(grains, steps, threads, warm, capillary):
    """loam-bench-dem on the settled packing: its figures and sanity."""
    exe = os.path.join(ROOT, "target", "release", "loam-bench-dem")
    args = [exe, str(grains), str(steps), f"--warm={warm}"] + ([] if capillary else ["--no-capillary"])
    out = subprocess.run(args, env=dict(os.environ, RAYON_NUM_THREADS=str(threads)),
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"error: loam-bench-dem failed (rc {out.returncode}): {out.stderr[-2000:]}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    end = r["at_end"]
    return {
        "code": "loam " + " + ".join(r["terms"]),
        "threads": r["threads"],
        "grains": r["grains"],
        "steps": r["steps"],
        "wall_s": r["wall_s"],
        "grain_steps_per_s": r["grain_steps_per_s"],
        "sanity": (f"{end['contacts_per_grain']:.2f} contacts/grain, KE {end['kinetic_energy_per_grain_j']:.3g} J/grain, "
                   f"top speed {end['top_speed_m_s']:.3g} m/s"),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--loam-steps", type=int, default=200, help="loam's timed steps (its rate is steady by then)")
    ap.add_argument("--warm", type=int, default=3000, help="loam's settling steps before timing")
    args = ap.parse_args()
    if min(args.steps, args.loam_steps) < 1 or args.warm < 0 or any(t < 1 for t in args.threads):
        raise SystemExit("error: --steps, --loam-steps and --threads must be at least 1, --warm at least 0")
    lmp, bench = lammps_files()
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "benches", "--bin", "loam-bench-dem"],
                   cwd=ROOT, check=True)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} cores; LAMMPS {args.steps} steps, loam {args.loam_steps} timed "
          f"steps after {args.warm} settling steps")
    print("| code | threads | grains | wall s | M grain-steps/s | per thread | vs LAMMPS, same threads | sane? |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as workdir:
        for threads in args.threads:
            peer = run_lammps(lmp, bench, args.steps, threads, workdir)
            runs = [peer,
                    run_loam(peer["grains"], args.loam_steps, threads, args.warm, capillary=False),
                    run_loam(peer["grains"], args.loam_steps, threads, args.warm, capillary=True)]
            for r in runs:
                rate = r["grain_steps_per_s"]
                print(f"| {r['code']} | {r['threads']} | {r['grains']} | {r['wall_s']:.2f} | {rate / 1e6:.2f} | "
                      f"{rate / 1e6 / r['threads']:.2f} | {rate / peer['grain_steps_per_s']:.2f}× | {r['sanity']} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
