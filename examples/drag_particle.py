#!/usr/bin/env python3
"""Driving a simulation from Python: the chain's free end is moved by hand, by
writing its position and velocity through sim.x and sim.v (views of the engine's
arrays) between steps, as a mouse would drag it; the rest of the chain follows.

    PYTHONPATH=build/release/python python3 examples/drag_particle.py [--seconds 3] [--out drag.png]
"""
import argparse
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import psys


def drag(seconds=3.0):
    """Drags the chain's end around a circle for `seconds`: returns the chain's
    positions every 500 steps and the dragged end's path (one point a step)."""
    sim = psys.Simulation(psys.preset("chain"), integrator="verlet")
    x, v = sim.x, sim.v               # views: valid for the simulation's life
    end = int(sim.ids.argmax())       # the chain's last particle (row of id 9)
    radius, omega = 0.3, 2.0
    centre = (x[end, 0] - radius, x[end, 1])  # the circle starts where the end is
    frames, path = [], []
    for k in range(int(seconds / sim.dt)):
        t = sim.time
        # The hand: a circle around `centre`; before every step the particle is
        # put on it, with the circle's velocity (one Python call per step: see
        # docs/python.md for what that costs).
        x[end] = (centre[0] + radius * math.cos(omega * t), centre[1] + radius * math.sin(omega * t))
        v[end] = (-radius * omega * math.sin(omega * t), radius * omega * math.cos(omega * t))
        path.append(tuple(x[end]))
        sim.step()
        if k % 500 == 0:
            frames.append(x.copy())
            e = sim.energy()
            print(f"t = {sim.time:5.2f} s  end at ({x[end, 0]:+.3f}, {x[end, 1]:+.3f})  "
                  f"E = {e['total']:.4f} J (spring {e['potential_by_force']['spring']:.4f} J)")
    return frames, path


def figure(frames, path):
    """The chain at each frame (older ones fainter) and the dragged end's path;
    returns the matplotlib Figure. The axes are the data's (no fixed limits: the
    end is pulled above the chain's starting height)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    for i, f in enumerate(frames):
        ax.plot(f[:, 0], f[:, 1], "o-", ms=3, alpha=0.2 + 0.8 * i / max(len(frames) - 1, 1), color="tab:blue")
    ax.plot(*zip(*path), ":", color="tab:red", label="dragged end")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    fig.tight_layout()
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--out", default="drag.png")
    args = ap.parse_args()

    figure(*drag(args.seconds)).savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
