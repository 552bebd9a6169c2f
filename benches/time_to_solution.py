#!/usr/bin/env python3
"""Time to solution: loam (sph.wcsph, sph.dfsph) against SPlisHSPlasH's DFSPH on one dam break,
in one run on one machine, with the physical sanity of every run beside its wall time.

The dam break of issue 13: a 0.4 x 0.4 x 0.6 m water column against the wall of an open
1.6 x 0.4 x 1.3 m tank, Akinci 2012 boundary particles in both codes, simulated to 0.3 s, at the
particle radii given (about 20k, 100k and 400k water particles: 8.33, 4.87 and 3.07 mm). For each
run: water particles, steps, wall time (loam: its physics loop; SPlisHSPlasH: the time-step
callbacks' time stamps, so the volume sampling at start-up is not counted), the front (largest x
of the water plus half a spacing; the same rule for both codes) and its error against Martin & Moyce 1952 (n^2 = 2, a = 2.25 in,
the nearest measured column; this one has n^2 = 1.5) at T = t sqrt(2 g / a), and the mean positive
density deviation <max(rho/rho0 - 1, 0)> at the end.

SPlisHSPlasH's settings are set where version 2.19 reads them and **read back after start-up**
(printed with the results), so a misplaced key cannot pass unnoticed: DFSPH with maxError 0.05 %,
maxErrorV 0.1 %, CFL factor 0.5 (its CFL is 0.4 x factor x diameter / vmax, i.e. loam's
cfl_number 0.2), max step 5 ms, standard viscosity 1e-3 m^2/s (loam's default). Its fluid block
starts 2 r from the walls (SPlisHSPlasH blows up water placed on its walls), so its column is
slightly smaller than loam's; loam also runs that inset block (`--inset`) for equal columns:
SPlisHSPlasH's own particles (its walls on the tank's faces, its water from 4 r = 2 spacings off
them: the positions it creates, read back from its start-up), particle for particle.

With --example4 [COMMIT]: Example 4 instead (the bundled `dam-seepage-erosion` at preview size,
to its end time 1.2 s) with this checkout's loam and with loam at COMMIT (default ec1736f, the
WCSPH-only loam, built once in the git worktree target/tts-COMMIT), one after the other: steps,
wall time, and beside them each commit's own validation case `example_4_dam_breaking` (quick),
whose eroded fraction, water past the dam and seepage-front times show both runs are sane.

With --funnel [COMMIT]: the three Example 1 scenes (`soil-pouring-sand`, `-low-cohesion`,
`-clay`: grains through a funnel, no water) to `--until` (default 0.1 s) with both builds in the
same way (issue 14: the funnel scenes ≥ 3x faster than at ec1736f), and beside them each
commit's validation case `soil_pouring_example_1` (quick: the fractions through the funnel).

Usage: python3 benches/time_to_solution.py [--threads 2] [--t-end 0.3] [--skip-wcsph-above N]
       [RADIUS ...]
       python3 benches/time_to_solution.py --example4 [COMMIT] [--threads 2]
       python3 benches/time_to_solution.py --funnel [COMMIT] [--threads 2] [--until 0.1]
Needs: pip install pysplishsplash==2.19.0; on Debian 12 the wheel needs
LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0 (package libglvnd0), which this script
sets for its SPlisHSPlasH child process.
"""
import argparse, json, os, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GLDISPATCH = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0"
TANK, COLUMN = (1.6, 0.4, 1.3), (0.4, 0.4, 0.6)
NU, MAX_ERROR, MAX_ERROR_V, CFL, MAX_DT = 1e-3, 0.05, 0.1, 0.5, 0.005

BOX_OBJ = """v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8
"""

# Martin & Moyce 1952, n^2 = 2, a = 2.25 in (tests/data/dambreak2d_martin_moyce_1952_n2_a2.25in_front.csv)
def martin_moyce_front(t):
    path = os.path.join(ROOT, "tests", "data", "dambreak2d_martin_moyce_1952_n2_a2.25in_front.csv")
    rows = [tuple(map(float, l.split(","))) for l in open(path).read().splitlines()[1:] if l.strip()]
    big_t = t * (2 * 9.81 / COLUMN[0]) ** 0.5
    for (t0, z0), (t1, z1) in zip(rows, rows[1:]):
        if t0 <= big_t <= t1:
            return (z0 + (z1 - z0) * (big_t - t0) / (t1 - t0)) * COLUMN[0]
    return None

def splishsplash_child(radius, t_end, workdir):
    """Runs inside a child process (so LD_PRELOAD applies): prints one JSON line."""
    import pysplishsplash as sph
    with open(os.path.join(workdir, "box.obj"), "w") as f:
        f.write(BOX_OBJ)
    gap = 2 * radius
    dfsph = {"minIterations": 2, "maxIterations": 100, "maxError": MAX_ERROR,
             "maxIterationsV": 100, "maxErrorV": MAX_ERROR_V, "enableDivergenceSolver": True}
    config = {
        "particleRadius": radius, "timeStepSize": 0.001, "simulationMethod": 4,
        "cflMethod": 1, "cflFactor": CFL, "cflMaxTimeStepSize": MAX_DT,
        "gravitation": [0, 0, -9.81], "boundaryHandlingMethod": 0, "stopAt": t_end,
        "enableVTKExport": False, "enablePartioExport": False, "enableStateExport": False,
        "enableRigidBodyExport": False, "dataExportFPS": 0, "numberOfStepsPerRenderUpdate": 1,
        "DFSPH": dfsph, **dfsph,
    }
    scene = {
        "Configuration": config,
        "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "viscosity": NU,
                       "Standard viscosity": {"viscosity": NU}}],
        "RigidBodies": [{"geometryFile": "box.obj", "translation": [0, 0, 0], "scale": list(TANK),
                         "isDynamic": False, "isWall": True, "inverted": True, "mapInvert": True,
                         "color": [0.1, 0.4, 0.6, 1.0], "samplingMode": 0}],
        "FluidBlocks": [{"denseMode": 0, "start": [gap, gap, gap],
                         "end": [COLUMN[0], COLUMN[1] - gap, COLUMN[2]], "id": "Fluid"}],
    }
    path = os.path.join(workdir, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f)
    base = sph.Exec.SimulatorBase()
    base.init(["SPlisHSPlasH", "--no-gui", "--no-cache", "--output-dir", workdir, path], "tts")
    stamps, result = [], {}
    def on_step():
        stamps.append(time.perf_counter())
        sim = sph.Simulation.getCurrent()
        if len(stamps) == 1:
            ts = sim.getTimeStep()
            result["settings_read_back"] = {
                "simulation_method": sim.getValueInt(sph.Simulation.SIMULATION_METHOD),
                "max_error_percent": ts.getValueFloat(sph.TimeStepDFSPH.MAX_ERROR),
                "max_error_v_percent": ts.getValueFloat(sph.TimeStepDFSPH.MAX_ERROR_V),
                "divergence_solver": ts.getValueBool(sph.TimeStepDFSPH.USE_DIVERGENCE_SOLVER),
                "cfl_factor": sim.getValueFloat(sph.Simulation.CFL_FACTOR),
                "cfl_max_dt": sim.getValueFloat(sph.Simulation.CFL_MAX_TIMESTEPSIZE),
                "boundary_method": sim.getValueInt(sph.Simulation.BOUNDARY_HANDLING_METHOD),
                "viscosity_method": sim.getFluidModel(0).getValueInt(sph.FluidModel.VISCOSITY_METHOD),
            }
            try:
                visc = sim.getFluidModel(0).getViscosityBase()
                result["settings_read_back"]["viscosity"] = visc.getValueFloat(sph.Viscosity_Standard.VISCOSITY_COEFFICIENT)
            except Exception as e:  # the binding may not expose it; say so rather than guess
                result["settings_read_back"]["viscosity"] = f"not readable: {e}"
        tm = sph.TimeManager.getCurrent()
        if tm.getTime() >= t_end - 1e-9 and "front_m" not in result:
            fm = sim.getFluidModel(0)
            n = fm.numActiveParticles()
            ps = [[float(c) for c in fm.getPosition(i)] for i in range(n)]
            xs = [p[0] for p in ps]
            rho = [fm.getDensity(i) for i in range(n)]
            speeds = [float(sum(float(c) ** 2 for c in fm.getVelocity(i)) ** 0.5) for i in range(n)]
            result.update(front_sanity(ps, speeds, radius))
            result.update(front_m=float(max(xs)) + radius, water_particles=int(n),
                          mean_density_deviation=float(sum(max(float(r) / 1000.0 - 1.0, 0.0) for r in rho) / n),
                          wall_s=stamps[-1] - stamps[0], steps=len(stamps) - 1, t_end=float(tm.getTime()))
            print(json.dumps(result, default=float))
            sys.stdout.flush()
            os._exit(0)  # its teardown can crash; the result is out
    base.setTimeStepCB(on_step)
    base.run()

def front_sanity(ps, speeds, radius):
    """loam-bench-tts's `FrontSanity` (benches/src/lib.rs), the same definitions: the bulk front
    (99.9th percentile of x plus a radius), particles more than two spacings ahead of it,
    particles more than a radius outside the tank's box, the top speed."""
    xs = sorted(p[0] for p in ps)
    bulk = xs[int((len(xs) - 1) * 0.999)] + radius if xs else 0.0
    outside = sum(1 for p in ps if any(c < -radius or c > l + radius for c, l in zip(p, TANK)))
    return {"front_bulk_m": bulk, "ahead_of_bulk_front": sum(1 for x in xs if x > bulk + 4 * radius),
            "outside_tank": outside, "top_speed_m_s": max(speeds, default=0.0)}

def run_splishsplash(radius, t_end, threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), LD_PRELOAD=GLDISPATCH)
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([sys.executable, __file__, "--child", str(radius), str(t_end), d],
                             env=env, capture_output=True, text=True)
    lines = [l for l in out.stdout.splitlines() if l.startswith("{")]
    if not lines:
        raise SystemExit(f"SPlisHSPlasH run failed (rc {out.returncode}):\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    r = json.loads(lines[-1])
    r["code"] = "SPlisHSPlasH 2.19 DFSPH"
    ref = martin_moyce_front(t_end)
    r["front_error"] = (r["front_m"] - ref) / ref if ref else None
    return r

def run_loam(solver, radius, t_end, threads, inset=False):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    exe = os.path.join(ROOT, "target", "release", "loam-bench-tts")
    args = [exe, solver, str(radius), str(t_end)] + (["--inset"] if inset else [])
    out = subprocess.run(args, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"loam {solver} failed: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])

def row(r):
    err = r.get("front_error")
    return (f"| {r['code']} | {r['water_particles']} | {r['steps']} | {0.3 / max(r['steps'], 1):.1e} | "
            f"{r['wall_s']:.1f} | {r['front_m']:.3f} ({'–' if err is None else f'{100 * err:+.1f} %'}) | "
            f"{r['front_bulk_m']:.3f} | {r['ahead_of_bulk_front']} | {r['outside_tank']} | {r['top_speed_m_s']:.2f} | "
            f"{100 * r['mean_density_deviation']:.3f} % |")

def build_at(commit):
    """This checkout's target/release, or loam at `commit` built in a worktree of its own."""
    if commit is None:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "loam", "-p", "validation"], cwd=ROOT, check=True)
        return ROOT, os.path.join(ROOT, "target", "release")
    tree = os.path.join(ROOT, "target", f"tts-{commit}")
    if not os.path.isdir(tree):
        subprocess.run(["git", "worktree", "add", "--detach", tree, commit], cwd=ROOT, check=True)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "loam", "-p", "validation"], cwd=tree, check=True)
    return tree, os.path.join(tree, "target", "release")

def run_scene(label, tree, bin_dir, threads, scene, until=None):
    """`loam run` of a bundled scene (to `until` s, or its end) with the build in `bin_dir`: run.json."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    with tempfile.TemporaryDirectory() as tmp:
        args = [os.path.join(bin_dir, "loam"), "run", os.path.join(tree, "scenes", f"{scene}.toml"),
                "--quiet", "--threads", str(threads), "--out", os.path.join(tmp, "run")]
        out = subprocess.run(args + (["--until", str(until)] if until else []), env=env, capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"{label}: loam run {scene} failed: {out.stderr[-2000:]}")
        return json.load(open(os.path.join(tmp, "run", "run.json")))

def validation_case(label, tree, bin_dir, threads, case):
    """That build's own quick validation case `case`: its report entry."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    with tempfile.TemporaryDirectory() as tmp:
        val = subprocess.run([os.path.join(bin_dir, "loam-validate"), "--out", os.path.join(tmp, "val"), case],
                             cwd=tree, env=env, capture_output=True, text=True)
        if val.returncode != 0:
            raise SystemExit(f"{label}: validation failed: {val.stdout[-2000:]} {val.stderr[-2000:]}")
        return json.load(open(os.path.join(tmp, "val", "report.json")))["cases"][0]

def run_example4(label, tree, bin_dir, threads):
    run = run_scene(label, tree, bin_dir, threads, "dam-seepage-erosion")
    case = validation_case(label, tree, bin_dir, threads, "example_4_dam_breaking")
    stats = run["stats"]
    physics = sum(stats["stage_seconds"].values())
    sanity = "; ".join(f"{l['label']}: eroded {l['details']['eroded_fraction_at_end']:.2f}, past the dam "
                       f"{l['details']['water_past_the_dam_at_end']:.3f}, front at toe {l['details']['seepage_front_reaches_toe_s']:.2f} s"
                       for l in case["levels"])
    print(f"| {label} | {', '.join(run['terms'][:1])} | {run['water_particles']} | {stats['steps']} | "
          f"{stats.get('soil_substeps', 0) or stats['steps']} | {run['wall_time_s']:.1f} | {physics:.1f} | "
          f"{'pass' if case['passed'] else 'FAIL'} {case['levels'][0]['error']:.3f}; {sanity} |")
    sys.stdout.flush()
    return run["wall_time_s"]

def example4(commit, threads):
    here, then = build_at(None), build_at(commit)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} cores; {threads} threads each; dam-seepage-erosion at preview size to 1.2 s")
    print("| loam | water solver | water particles at end | water steps | soil steps | wall s | physics s | "
          "example_4_dam_breaking (quick): gate (permeable/tight front time < 0.9) and both dams |")
    print("|---|---|---|---|---|---|---|---|")
    new = run_example4("this checkout", *here, threads)
    old = run_example4(commit, *then, threads)
    print(f"this checkout reaches 1.2 s {old / new:.1f}x sooner than {commit}")

FUNNEL_SCENES = ("soil-pouring-sand", "soil-pouring-low-cohesion", "soil-pouring-clay")

def funnel(commit, threads, until):
    here, then = build_at(None), build_at(commit)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} cores; {threads} threads each; Example 1 funnel scenes to {until} s")
    print("| scene | loam | grains | boundary particles | steps | wall s | physics s | grains removed (watchdog) | this checkout's speed-up |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene in FUNNEL_SCENES:
        runs = [(label, run_scene(label, *build, threads, scene, until)) for label, build in
                (("this checkout", here), (commit, then))]
        new, old = runs[0][1]["wall_time_s"], runs[1][1]["wall_time_s"]
        for label, run in runs:
            stats = run["stats"]
            speed_up = f"{old / new:.2f}x" if label == "this checkout" else ""
            # Builds before the watchdog (issue 15) neither check nor remove escaped grains: "–".
            removed = stats.get("escaped_removed", 0) if "warnings" in stats else "–"
            print(f"| {scene} | {label} | {run['soil_grains']} | {run['boundary_particles']} | {stats['steps']} | "
                  f"{run['wall_time_s']:.1f} | {sum(stats['stage_seconds'].values()):.1f} | {removed} | {speed_up} |")
        sys.stdout.flush()
    for label, build in (("this checkout", here), (commit, then)):
        case = validation_case(label, *build, threads, "soil_pouring_example_1")
        through = ", ".join(f"{l['label']} {l['details']['fraction_through_at_end']:.2f}" for l in case["levels"])
        print(f"|   {label}: soil_pouring_example_1 (quick) {'pass' if case['passed'] else 'FAIL'}, "
              f"fraction through the funnel at the end: {through} | | | | | | | | |")

def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--funnel":
        rest = sys.argv[2:]
        commit = rest[0] if rest and not rest[0].startswith("--") else "ec1736f"
        threads = int(rest[rest.index("--threads") + 1]) if "--threads" in rest else 2
        until = float(rest[rest.index("--until") + 1]) if "--until" in rest else 0.1
        funnel(commit, threads, until)
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--example4":
        rest = sys.argv[2:]
        commit = rest[0] if rest and not rest[0].startswith("--") else "ec1736f"
        threads = int(rest[rest.index("--threads") + 1]) if "--threads" in rest else 2
        example4(commit, threads)
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        splishsplash_child(float(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--skip-wcsph-below", type=float, default=0.006,
                    help="no loam WCSPH run at radii below this (m): it needs hours there")
    ap.add_argument("radii", nargs="*", type=float, default=[0.00833, 0.00487, 0.00307])
    args = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "benches", "--bin", "loam-bench-tts"], cwd=ROOT, check=True)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} cores; {args.threads} threads each; to t = {args.t_end} s; "
          f"Martin & Moyce front there: {martin_moyce_front(args.t_end):.3f} m")
    print("| code | water particles | steps | mean dt s | wall s | front m (vs M&M) | bulk front m (99.9 %) "
          "| ahead of it | outside the tank | top speed m/s | mean density deviation |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for radius in args.radii:
        runs = [run_splishsplash(radius, args.t_end, args.threads), run_loam("dfsph", radius, args.t_end, args.threads),
                run_loam("dfsph", radius, args.t_end, args.threads, inset=True)]
        if radius >= args.skip_wcsph_below:
            runs.append(run_loam("wcsph", radius, args.t_end, args.threads))
        for r in runs:
            print(row(r))
        s, d, inset = runs[0], runs[1], runs[2]
        print(f"|   r = {radius} m: loam DFSPH / SPlisHSPlasH DFSPH wall time = {d['wall_s'] / s['wall_s']:.2f} "
              f"(SPlisHSPlasH's particles: {inset['wall_s'] / s['wall_s']:.2f}); "
              f"SPlisHSPlasH settings read back: {json.dumps(s.get('settings_read_back'))} | | | | | | |")
        sys.stdout.flush()

if __name__ == "__main__":
    main()
