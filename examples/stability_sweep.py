#!/usr/bin/env python3
"""A stability study as a sweep: every integrator on the octagon at a range of
time steps, each run a task (on a Dask cluster if given one), and the largest
step at which each one did not blow up.

    PYTHONPATH=build/release/python python3 examples/stability_sweep.py [--duration 2] [--scheduler tcp://host:8786]

`psys stability` does this properly (a bisection, and energy drift as well as
blow-ups); this is the same question asked on a fixed grid of steps.
"""
import argparse

import numpy as np

import psys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--points", type=int, default=12)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args()

    steps = np.geomspace(1e-4, 0.05, args.points)
    tasks = [dict(scene="octagon", integrator=i, dt=float(h), duration=args.duration, energy_every=0, threads=1)
             for i in psys.integrators() for h in steps]
    client = None
    if args.scheduler:
        from distributed import Client
        client = Client(args.scheduler)
    results = psys.sweep(tasks, client=client)
    for i in psys.integrators():
        ok = [r["dt"] for r in results if r["integrator"] == i and not r["blew_up"]]
        print(f"{i:17s} stable up to h = {max(ok):.3g} s" if ok else f"{i:17s} blew up at every step tried")


if __name__ == "__main__":
    main()
