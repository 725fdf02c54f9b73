#!/usr/bin/env python3
"""The cost of driving psys from Python: the octagon (9 particles, so that the
step itself is small and the overhead shows) stepped

  loop      for _ in range(N): sim.step()      one Python call per step
  step(N)   sim.step(N)                        one call, the loop in C++
  run       psys.run("octagon", steps=N)       summary's seconds_per_step
  cli       psys run octagon --steps N --out   summary.json's seconds_per_step
            (and the whole process, start-up and scene building included)

each the best of --repeat runs, per step. The call overhead is loop - step(N).
Run it on an idle machine (not while building):

    PYTHONPATH=build/release/python python3 bench/python_overhead.py [--steps 200000] [--threads 1] [--psys build/release/tools/psys]
"""
import argparse
import json
import os
import subprocess
import tempfile
import time

import psys


def best(fn, repeat):
    return min(fn() for _ in range(repeat))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="engine threads (0: all cores)")
    ap.add_argument("--integrator", default="symplectic-euler")
    ap.add_argument("--psys", default=None, help="the psys program (default: beside the module's build tree)")
    args = ap.parse_args()
    n, opts = args.steps, dict(integrator=args.integrator, threads=args.threads)

    def loop():
        sim = psys.Simulation(psys.preset("octagon"), **opts)
        sim.step(1000)  # warm up
        step = sim.step
        t = time.perf_counter()
        for _ in range(n):
            step()
        return (time.perf_counter() - t) / n

    def batched():
        sim = psys.Simulation(psys.preset("octagon"), **opts)
        sim.step(1000)
        t = time.perf_counter()
        sim.step(n)
        return (time.perf_counter() - t) / n

    def run():
        return psys.run("octagon", steps=n, energy_every=0, **opts)["seconds_per_step"]

    results = {"loop": best(loop, args.repeat), "step(N)": best(batched, args.repeat), "run": best(run, args.repeat)}

    exe = args.psys or os.path.join(os.path.dirname(psys.__file__), "..", "..", "tools", "psys")
    if os.path.exists(exe):
        def cli():
            with tempfile.TemporaryDirectory() as d:
                t = time.perf_counter()
                subprocess.run([exe, "run", "octagon", "--steps", str(n), "--energy-every", "0", "--integrator",
                                args.integrator, "--threads", str(args.threads), "--out", d, "-q"], check=True)
                whole = time.perf_counter() - t
                with open(os.path.join(d, "summary.json")) as f:
                    return json.load(f)["seconds_per_step"], whole / n
        timings = [cli() for _ in range(args.repeat)]
        results["cli"] = min(t[0] for t in timings)
        results["cli process"] = min(t[1] for t in timings)
    else:
        print(f"(no psys program at {exe}: --psys PATH to compare with the CLI)")

    print(f"octagon, {args.integrator}, threads={args.threads}, {n} steps, best of {args.repeat}:")
    for k, v in results.items():
        print(f"  {k:12s} {v * 1e9:9.1f} ns/step")
    print(f"  call overhead of sim.step() from Python: {(results['loop'] - results['step(N)']) * 1e9:.1f} ns per call")


if __name__ == "__main__":
    main()
