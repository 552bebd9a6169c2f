#!/usr/bin/env python3
"""loam's DEM step next to NVIDIA Warp's DEM example (warp/examples/core/example_dem.py) on
the CPU, on the same machine in one run.

Warp's example: 32 x 64 x 32 = 65 536 grains thrown at the ground, linear contact with damping,
viscous friction capped by Coulomb, 64 substeps per frame; on the CPU Warp runs one thread.
loam: `loam-bench-dem` on its settling soil block at the same grain count, dem.contact (linear
spring, restitution dashpot, tangential spring with Coulomb cap, boundary grains) with and
without capillary.bridge, RAYON_NUM_THREADS threads.

    pip install warp-lang==1.19.0
    cargo build --release -p benches
    python3 benches/compare_warp.py --frames 5 --threads 2
"""
import argparse, json, os, subprocess, sys, time


def warp_run(frames):
    import warp as wp
    from warp.examples.core import example_dem as ex

    wp.config.quiet = True
    wp.init()
    with wp.ScopedDevice("cpu"):
        cls = ex.Example
        try:
            e = cls(stage_path=None)
        except Exception:  # graph capture is CUDA only on some versions: run the substeps directly
            orig = cls.__init__

            def init(self, stage_path=None):
                self.__dict__["use_graph_capture"] = False
                orig(self, stage_path)

            cls.use_graph_capture = False
            e = cls(stage_path=None)
        e.step()  # compile + warm
        wp.synchronize()
        t = time.perf_counter()
        for _ in range(frames):
            e.step()
        wp.synchronize()
        wall = time.perf_counter() - t
        n = len(e.points)
        steps = frames * e.sim_substeps
        return {"code": f"warp {wp.config.version} (cpu)", "grains": n, "steps": steps, "threads": 1,
                "wall_s": wall, "ms_per_step": wall / steps * 1e3, "grain_steps_per_s": n * steps / wall}


def loam_run(grains, steps, threads, capillary):
    exe = os.path.join(os.path.dirname(__file__), "..", "target", "release", "loam-bench-dem")
    args = [exe, str(grains), str(steps)] + ([] if capillary else ["--no-capillary"])
    out = subprocess.run(args, env={**os.environ, "RAYON_NUM_THREADS": str(threads)}, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=5, help="Warp frames (64 substeps each)")
    p.add_argument("--steps", type=int, default=200, help="loam steps")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    w = warp_run(a.frames)
    rows = [w]
    for threads in sorted({1, a.threads}):
        for cap in (False, True):
            r = loam_run(w["grains"], a.steps, threads, cap)
            r["code"] = "loam " + ("dem.contact + capillary.bridge" if cap else "dem.contact")
            rows.append(r)
    print("| code | grains | threads | ms/step | M grain-steps/s | vs Warp |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ratio = r["grain_steps_per_s"] / w["grain_steps_per_s"]
        print(f"| {r['code']} | {r['grains']} | {r['threads']} | {r['ms_per_step']:.2f} | "
              f"{r['grain_steps_per_s'] / 1e6:.3f} | {ratio:.2f}x |")
    for r in rows[1:]:
        print(json.dumps(r), file=sys.stderr)


if __name__ == "__main__":
    main()
