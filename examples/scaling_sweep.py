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
from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

import psys


def plain(value, _position=None):
    """A tick label as a plain number (to 3 significant digits): 20, 0.05 or
    16,000, never 2x10^1 or 1.6e+04."""
    value = float(f"{value:.3g}")
    return f"{value:,.0f}" if value == round(value) else np.format_float_positional(value, trim="-")


def figure(rows):
    """Time per particle-step against size from psys.scale rows; returns the
    matplotlib Figure. The size axis is logarithmic, ticked at the sizes run.
    The time axis is logarithmic only where the times span a factor of 10 or
    more, ticked at powers of 10 and, below a factor of 100, also at 2 and 5
    times them (at least two ticks in any such range); a narrower range is a
    linear axis, where a logarithmic one would show at most a tick or two,
    labelled in scientific notation."""
    n, ns = rows["particles"], rows["seconds_per_particle_step"] * 1e9
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, ns, "o-")
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(n))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _position: f"{value:,.0f}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if ns.max() >= 10 * ns.min():
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1,) if ns.max() >= 100 * ns.min() else (1, 2, 5)))
        ax.yaxis.set_major_formatter(FuncFormatter(plain))
        ax.yaxis.set_minor_formatter(NullFormatter())
    else:
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    ax.set_xlabel("particles")
    ax.set_ylabel("time per particle-step [ns]")
    threads = rows["threads"][0]
    ax.set_title(f"{rows['scene'][0]}, {rows['integrator'][0]}, {threads} thread{'' if threads == 1 else 's'}")
    fig.tight_layout()
    return fig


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

    figure(rows).savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
