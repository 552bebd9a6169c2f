#!/usr/bin/env python3
"""loam vs SPlisHSPlasH, WCSPH dam break, one script, same machine, same settings.

Corrected in issue 13: SPlisHSPlasH 2.19 reads the WCSPH stiffness and exponent from
`Configuration.WCSPH` and the viscosity from `Materials[].{"Standard viscosity"}`; placed in
`Materials` (as before) they were ignored without a word and it ran with its default stiffness.
The settings are now set there and read back after start-up (printed with the results), its
fluid block starts 2 r from its walls (it blows up water placed on them), and each run reports
its mean density deviation at the end beside its timing, so that both are seen to be sane.

Both codes run the same 3D dam break (benches/src/lib.rs: column a × a × 2a in an open tank
4a × a × 2.5a, a sized for the requested particle count), particle radius 0.025 m, fixed step
5e-4 s, WCSPH with exponent 7 and Akinci 2012 boundaries, the same thread count. Each code is
timed over the same number of steps after the same warm-up; the figure is water particles ×
steps / wall time.

Usage: python3 benches/compare_splishsplash.py [--threads 2] [--steps 100] [SIZES ...]
Needs: pip install pysplishsplash==2.19.0; on Debian 12 the wheel needs
LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0 (package libglvnd0), which this script sets
for its SPlisHSPlasH child process.
"""
import argparse, json, os, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RADIUS, DT = 0.025, 5e-4
GLDISPATCH = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0"

BOX_OBJ = """v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8
"""

def geometry(particles):
    spacing = 2 * RADIUS
    a = (particles / 2.0) ** (1.0 / 3.0) * spacing
    return a

def splishsplash_child(particles, steps, warm, workdir):
    """Runs inside a child process (so LD_PRELOAD applies): prints one JSON line."""
    import pysplishsplash as sph
    a = geometry(particles)
    with open(os.path.join(workdir, "box.obj"), "w") as f:
        f.write(BOX_OBJ)
    speed_of_sound = 20.0 * (9.81 * 2 * a) ** 0.5
    stiffness = 1000.0 * speed_of_sound ** 2 / 7.0  # Tait B = rho0 c^2 / gamma, as loam's
    wcsph = {"stiffness": stiffness, "exponent": 7}
    scene = {
        "Configuration": {
            "particleRadius": RADIUS, "timeStepSize": DT, "cflMethod": 0, "simulationMethod": 0,
            "gravitation": [0, 0, -9.81], "boundaryHandlingMethod": 0, "stopAt": (warm + steps + 0.5) * DT,
            "enableVTKExport": False, "enablePartioExport": False, "enableStateExport": False,
            "enableRigidBodyExport": False, "dataExportFPS": 0, "numberOfStepsPerRenderUpdate": 1,
            "WCSPH": wcsph, **wcsph,
        },
        "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "viscosity": 0.01,
                        "Standard viscosity": {"viscosity": 0.01}}],
        "RigidBodies": [{"geometryFile": "box.obj", "translation": [0, 0, 0], "scale": [4 * a, a, 2.5 * a],
                          "isDynamic": False, "isWall": True, "inverted": True, "mapInvert": True,
                          "color": [0.1, 0.4, 0.6, 1.0], "samplingMode": 0}],
        "FluidBlocks": [{"denseMode": 0, "start": [2 * RADIUS, 2 * RADIUS, 2 * RADIUS],
                         "end": [a, a - 2 * RADIUS, 2 * a], "id": "Fluid"}],
    }
    path = os.path.join(workdir, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f)
    base = sph.Exec.SimulatorBase()
    base.init(["SPlisHSPlasH", "--no-gui", "--no-cache", "--output-dir", workdir, path], "bench")
    stamps, count, read_back = [], [], {}
    def on_step():
        stamps.append(time.perf_counter())
        sim = sph.Simulation.getCurrent()
        if not count:
            count.append(sim.getFluidModel(0).numActiveParticles())
            ts = sim.getTimeStep()
            read_back.update(method=sim.getValueInt(sph.Simulation.SIMULATION_METHOD),
                             stiffness=ts.getValueFloat(sph.TimeStepWCSPH.STIFFNESS),
                             exponent=ts.getValueFloat(sph.TimeStepWCSPH.EXPONENT))
        if len(stamps) == warm + steps + 1:
            fm = sim.getFluidModel(0)
            n = fm.numActiveParticles()
            read_back["mean_density_deviation"] = float(
                sum(max(float(fm.getDensity(i)) / 1000.0 - 1.0, 0.0) for i in range(n)) / n)
    base.setTimeStepCB(on_step)
    base.run()  # headless: runs to the scene's stopAt with the fixed step
    timed = stamps[warm:warm + steps + 1]
    wall = timed[-1] - timed[0]
    n_steps = len(timed) - 1
    n = count[0]
    print(json.dumps({"code": "SPlisHSPlasH 2.19 (pysplishsplash)", "water_particles": n, "steps": n_steps,
                      "wall_s": wall, "ms_per_step": wall / n_steps * 1e3,
                      "particle_steps_per_s": n * n_steps / wall, "read_back": read_back}, default=float))

def run_splishsplash(particles, steps, warm, threads):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), LD_PRELOAD=GLDISPATCH)
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([sys.executable, __file__, "--child", str(particles), str(steps), str(warm), d],
                             env=env, capture_output=True, text=True)
    lines = [l for l in out.stdout.splitlines() if l.startswith("{")]
    if out.returncode != 0 or not lines:
        raise SystemExit(f"SPlisHSPlasH run failed (rc {out.returncode}):\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    return json.loads(lines[-1])

def run_loam(particles, steps, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    exe = os.path.join(ROOT, "target", "release", "loam-bench-step")
    out = subprocess.run([exe, str(particles), str(steps)], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])

def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        splishsplash_child(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("sizes", nargs="*", type=int, default=[30000, 120000])
    args = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "benches", "--bin", "loam-bench-step"], cwd=ROOT, check=True)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"machine: {cpu}, {os.cpu_count()} cores; threads {args.threads}; radius {RADIUS} m; dt {DT} s; {args.steps} steps after 10 warm-up steps")
    print("| code | water particles | ms/step | M particle-steps/s | loam/SPlisHSPlasH | mean density deviation |")
    print("|---|---|---|---|---|---|")
    for size in args.sizes:
        s = run_splishsplash(size, args.steps, 10, args.threads)
        l = run_loam(size, args.steps, args.threads)
        print(f"| {s['code']} | {s['water_particles']} | {s['ms_per_step']:.1f} | {s['particle_steps_per_s']/1e6:.3f} | | "
              f"{100 * s['read_back'].get('mean_density_deviation', float('nan')):.3f} % |")
        ratio = l['particle_steps_per_s'] / s['particle_steps_per_s']
        print(f"| loam | {l['water_particles']} | {l['ms_per_step']:.1f} | {l['particle_steps_per_s']/1e6:.3f} | {ratio:.2f}× | "
              f"{100 * l.get('mean_density_deviation', float('nan')):.3f} % |")
        print(f"|   SPlisHSPlasH read back: {json.dumps(s['read_back'], default=float)} | | | | | |")
        sys.stdout.flush()

if __name__ == "__main__":
    main()
