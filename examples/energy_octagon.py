#!/usr/bin/env python3
"""The octagon with every integrator: total energy against time, one plot.

    PYTHONPATH=build/release/python python3 examples/energy_octagon.py [--duration 5] [--out energy.png]
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import psys


def runs(duration=5.0, dt=None):
    """The octagon for `duration` simulated seconds with each integrator: psys.run's results."""
    return [psys.run("octagon", integrator=i, duration=duration, dt=dt, energy_every=10) for i in psys.integrators()]


def figure(results):
    """Total energy against time, a curve per run; returns the matplotlib Figure."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for r in results:
        e = r["energies"]
        time, total = e["time"], e["total"]
        label = r["integrator"]
        if r["blew_up"]:
            # A run that blows up gains energy without bound (explicit Euler ends
            # near 1e11 J). The damped octagon never holds more than it starts
            # with, so its curve is drawn up to the initial energy and ends in a
            # cross: the axis then spans the curves of the runs that did not blow up.
            above = np.flatnonzero(total > r["initial_energy"]["total"])
            if above.size:
                time, total = time[:above[0]], total[:above[0]]
            label += f" (blew up at step {r['blow_up']['step']}; drawn up to the initial energy)"
        (line,) = ax.plot(time, total, label=label)
        if r["blew_up"] and time.size:
            ax.plot(time[-1], total[-1], "x", color=line.get_color())
    ax.set_xlabel("time [s]")
    ax.set_ylabel("total energy [J]")
    ax.set_title(f"octagon, h = {results[0]['dt']:g} s")
    ax.legend()
    fig.tight_layout()
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    ap.add_argument("--dt", type=float, default=None, help="time step (default: the octagon's, 1 ms)")
    ap.add_argument("--out", default="octagon-energy.png")
    args = ap.parse_args()

    results = runs(args.duration, args.dt)
    for r in results:
        print(f"{r['integrator']:17s} E {r['initial_energy']['total']:.6g} -> {r['final_energy']['total']:.6g} J"
              f"  ({r['seconds_per_step'] * 1e6:.2f} us/step)")
    figure(results).savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
