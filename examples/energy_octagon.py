#!/usr/bin/env python3
"""The octagon with every integrator: total energy against time, one plot.

    PYTHONPATH=build/release/python python3 examples/energy_octagon.py [--duration 5] [--out energy.png]
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import psys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    ap.add_argument("--dt", type=float, default=None, help="time step (default: the octagon's, 1 ms)")
    ap.add_argument("--out", default="octagon-energy.png")
    args = ap.parse_args()

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for integrator in psys.integrators():
        r = psys.run("octagon", integrator=integrator, duration=args.duration, dt=args.dt, energy_every=10)
        e = r["energies"]
        label = integrator + (f" (blew up at step {r['blow_up']['step']})" if r["blew_up"] else "")
        ax.plot(e["time"], e["total"], label=label)
        print(f"{integrator:17s} E {r['initial_energy']['total']:.6g} -> {r['final_energy']['total']:.6g} J"
              f"  ({r['seconds_per_step'] * 1e6:.2f} us/step)")
    # An explicit Euler run gains energy without bound: keep the others readable.
    ax.set_ylim(0, 1.5 * r["initial_energy"]["total"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("total energy [J]")
    ax.set_title(f"octagon, h = {r['dt']:g} s")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
