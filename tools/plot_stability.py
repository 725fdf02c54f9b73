#!/usr/bin/python3
"""Plots the outputs of `psys stability` (matplotlib, Debian's python3-matplotlib).

    tools/plot_stability.py DIR [--out DIR2] [--max-growth G]

Reads DIR/stability.csv and DIR/energy.csv and writes, into DIR2 (default DIR):
  energy.png  total energy against time for every integrator at the shared step;
              a run whose energy rises above the study's bound E0 + G |E0| (G:
              --max-growth, as given to psys stability, default 0.5) is drawn
              up to the bound and ends there in a cross, so the axis spans the
              runs that stay within it; the legend says where each was cut;
  limits.png  the largest stable step of every integrator, on a log axis where
              the steps span a factor of 10 or more.
The ticks are plain numbers.
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import plot_axes  # noqa: E402 (tools/plot_axes.py, beside this script)
from plot_axes import number_axis  # noqa: E402


def fail(msg):
    plot_axes.fail("plot_stability.py", msg)


def read_csv(path, required):
    return plot_axes.read_rows("plot_stability.py", path, required, "a psys stability output")


def energy_series(rows):
    """energy.csv's rows as {integrator: (times, energies)} (numpy arrays) and the shared step."""
    series = {}
    for r in rows:
        series.setdefault(r["integrator"], []).append((float(r["time"]), float(r["energy"])))
    return {name: np.array(pts).T for name, pts in series.items()}, float(rows[0]["dt"])


def energy_figure(series, dt, max_growth=0.5):
    """Total energy against time, a curve per integrator; returns the matplotlib Figure.
    A run whose energy rises above the study's bound E0 + max_growth |E0| is
    unstable by the study's criterion, and one that blows up grows by orders of
    magnitude past it (explicit Euler on the octagon: to 7e8 J). Such a curve is
    drawn up to where it crosses the bound and ends there in a cross, on a dotted
    line at the bound, so the energy axis spans the curves of the runs that stay
    within it; a run that stops (blows up) below the bound ends in a cross where
    it stopped. The legend says which and when."""
    e0 = next(iter(series.values()))[1][0]
    cut = e0 + max_growth * abs(e0)
    end = max(t[-1] for t, _ in series.values())
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=110)
    crossed = False
    for name, (t, e) in series.items():
        label, cross = name, True
        above = np.flatnonzero(~(e <= cut))  # NaN counts as above
        if above.size:
            i = above[0]
            tc = t[i]
            if i > 0 and np.isfinite(e[i]):  # where the straight segment meets the bound
                tc = t[i - 1] + (t[i] - t[i - 1]) * (cut - e[i - 1]) / (e[i] - e[i - 1])
            t, e = np.append(t[:i], tc), np.append(e[:i], cut)
            crossed = True
            label += f": above the bound at t = {tc:.3g} s, cut there"
        elif t[-1] < end - dt / 2:
            label += f": blew up at t = {t[-1]:.3g} s"
        else:
            cross = False
        (line,) = ax.plot(t, e, label=label, linewidth=1.2)
        if cross:
            ax.plot(t[-1], e[-1], "x", color=line.get_color(), markersize=8, markeredgewidth=2)
    if crossed:
        ax.plot([0.0, end], [cut, cut], ":", color="0.3", linewidth=1,
                label=f"bound E0 + {max_growth:g} |E0| = {cut:.4g} J (E0 = {e0:.4g} J)")
    number_axis(ax, "x", [0.0, end])
    number_axis(ax, "y", [e for line in ax.lines for e in line.get_ydata()])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("total energy [J]")
    ax.set_title(f"psys stability: energy at dt = {dt:g} s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    fig.tight_layout()
    return fig


def limits_figure(rows):
    """The largest stable step of every integrator (stability.csv's rows) as bars;
    returns the matplotlib Figure. The step axis is logarithmic where the steps
    span a factor of 10 or more (plot_axes.number_axis)."""
    names, values, notes = [], [], []
    for r in rows:
        if not r["stable_dt"]:
            continue  # unstable at the bottom of the range: nothing to draw
        names.append(r["integrator"])
        values.append(float(r["stable_dt"]))
        notes.append(r["bracket"] != "found")
    fig, ax = plt.subplots(figsize=(7.5, 3.5), dpi=110)
    bars = ax.barh(range(len(names)), values, color=["tab:gray" if n else "tab:blue" for n in notes])
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names)
    number_axis(ax, "x", values)
    ax.margins(x=0.12)  # room for the value printed after the longest bar
    ax.set_xlabel("largest stable dt [s]")
    ax.set_title("psys stability: largest stable step (grey: stable at the top of the range)")
    for b, v in zip(bars, values):
        ax.text(v, b.get_y() + b.get_height() / 2, f" {v:.3g}", va="center", fontsize=8)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="the output directory of psys stability")
    ap.add_argument("--out", help="directory of the PNG files (default: DIR)")
    ap.add_argument("--max-growth", type=float, default=0.5,
                    help="the --max-growth psys stability was given (its default 0.5): the bound of energy.png")
    a = ap.parse_args()
    limits = read_csv(os.path.join(a.dir, "stability.csv"), ["integrator", "bracket", "stable_dt", "unstable_dt"])
    energy = read_csv(os.path.join(a.dir, "energy.csv"), ["integrator", "dt", "time", "energy"])
    out = a.out or a.dir
    os.makedirs(out, exist_ok=True)
    try:
        series, dt = energy_series(energy)
    except ValueError as e:
        fail(f"{a.dir}/energy.csv: {e}")
    for name, fig in (("energy.png", energy_figure(series, dt, a.max_growth)), ("limits.png", limits_figure(limits))):
        path = os.path.join(out, name)
        fig.savefig(path)
        plt.close(fig)
        print(path)


if __name__ == "__main__":
    main()
