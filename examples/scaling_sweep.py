#!/usr/bin/env python3
"""A scaling study as a sweep: the gas preset at several sizes, one task per size
(each a psys.scale run), on a Dask cluster if given one, and a plot of the time
per particle-step from the returned rows.

    PYTHONPATH=build/release/python python3 examples/scaling_sweep.py [--n 1000,4000,16000] [--scheduler tcp://host:8786]

With --scheduler the tasks go to that dask.distributed scheduler (its workers
need psys on their PYTHONPATH); without, they run here one after another.
Timings measured on a shared cluster are only as good as its workers are idle.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import psys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="gas")
    ap.add_argument("--n", default="1000,4000,16000")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--scheduler", default=None, help="a dask.distributed scheduler address")
    ap.add_argument("--out", default="scaling.png")
    args = ap.parse_args()

    tasks = [dict(command="scale", scene=args.scene, n=int(float(n)), steps=args.steps, threads=args.threads)
             for n in args.n.split(",")]
    client = None
    if args.scheduler:
        from distributed import Client
        client = Client(args.scheduler)
    rows = np.concatenate(psys.sweep(tasks, client=client))
    for r in rows:
        print(f"{r['particles']:8d} particles  {r['seconds_per_step'] * 1e3:9.3f} ms/step  "
              f"{r['seconds_per_particle_step'] * 1e9:7.2f} ns/particle-step  {r['status']}")

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(rows["particles"], rows["seconds_per_particle_step"] * 1e9, "o-")
    ax.set_xlabel("particles")
    ax.set_ylabel("time per particle-step [ns]")
    ax.set_title(f"{args.scene}, {rows['integrator'][0]}, {rows['threads'][0]} threads")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
