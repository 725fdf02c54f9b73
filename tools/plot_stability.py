#!/usr/bin/python3
"""Plots the outputs of `psys stability` (matplotlib, Debian's python3-matplotlib).

    tools/plot_stability.py DIR [--out DIR2]

Reads DIR/stability.csv and DIR/energy.csv and writes, into DIR2 (default DIR):
  energy.png  total energy against time for every integrator at the shared step
              (the y axis is clipped to 3 E0: a run that blows up leaves the plot
              upwards, and its curve ends where it stopped);
  limits.png  the largest stable step of every integrator, on a log axis.
"""
import argparse
import csv
import os
import sys

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402


def fail(msg):
    print(f"plot_stability.py: error: {msg}", file=sys.stderr)
    sys.exit(2)


def read_csv(path, required):
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in required if c not in (reader.fieldnames or [])]
            if missing:
                fail(f"{path}: not a psys stability output (missing column(s) {', '.join(missing)})")
            rows = list(reader)
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    if not rows:
        fail(f"{path}: no rows")
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="the output directory of psys stability")
    ap.add_argument("--out", help="directory of the PNG files (default: DIR)")
    a = ap.parse_args()
    limits = read_csv(os.path.join(a.dir, "stability.csv"), ["integrator", "bracket", "stable_dt", "unstable_dt"])
    energy = read_csv(os.path.join(a.dir, "energy.csv"), ["integrator", "dt", "time", "energy"])
    out = a.out or a.dir
    os.makedirs(out, exist_ok=True)

    series = {}
    try:
        for r in energy:
            series.setdefault(r["integrator"], []).append((float(r["time"]), float(r["energy"])))
        dt = float(energy[0]["dt"])
    except ValueError as e:
        fail(f"{a.dir}/energy.csv: {e}")
    e0 = series[next(iter(series))][0][1]
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    for name, pts in series.items():
        ax.plot([t for t, _ in pts], [e for _, e in pts], label=name, linewidth=1.2)
    lo = min(e for pts in series.values() for _, e in pts if e == e)
    ax.set_ylim(min(lo, 0.0) - 0.1 * abs(e0), 3.0 * abs(e0))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("total energy [J]")
    ax.set_title(f"psys stability: energy at dt = {dt:g} s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    energy_png = os.path.join(out, "energy.png")
    fig.savefig(energy_png)
    plt.close(fig)

    names, values, notes = [], [], []
    for r in limits:
        if not r["stable_dt"]:
            continue  # unstable at the bottom of the range: nothing to draw
        names.append(r["integrator"])
        values.append(float(r["stable_dt"]))
        notes.append(r["bracket"] != "found")
    fig, ax = plt.subplots(figsize=(7.5, 3.5), dpi=110)
    bars = ax.barh(range(len(names)), values, color=["tab:gray" if n else "tab:blue" for n in notes])
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names)
    ax.set_xscale("log")
    ax.set_xlabel("largest stable dt [s]")
    ax.set_title("psys stability: largest stable step (grey: stable at the top of the range)")
    for b, v in zip(bars, values):
        ax.text(v, b.get_y() + b.get_height() / 2, f" {v:.3g}", va="center", fontsize=8)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    limits_png = os.path.join(out, "limits.png")
    fig.savefig(limits_png)
    plt.close(fig)
    print(energy_png)
    print(limits_png)


if __name__ == "__main__":
    main()
