#!/usr/bin/python3
"""Plots the output of `psys accuracy` (matplotlib, Debian's python3-matplotlib).

    tools/plot_accuracy.py DIR [--out DIR2]

Reads DIR/accuracy.csv and writes, into DIR2 (default DIR):
  work-precision.png  max position error at the end against wall time per
                      simulated second, a line per integrator (its steps in
                      order): the cheaper of two methods at an error is the
                      one further left there;
  convergence.png     max position error against the step h, a line per
                      integrator, the legend with its fitted order (and the
                      table's); hollow markers are the steps left out of the fit.
A step that blew up has no error and is not drawn; the legend says at which
steps. Both axes are logarithmic where the values span a factor of 10 or more,
and the ticks are plain numbers.
"""
import argparse
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import plot_axes  # noqa: E402 (tools/plot_axes.py, beside this script)
from plot_axes import number_axis  # noqa: E402

COLUMNS = ["integrator", "table_order", "dt", "stable", "max_error", "in_fit", "observed_order",
           "wall_per_simulated_second"]


def fail(msg):
    plot_axes.fail("plot_accuracy.py", msg)


def read_csv(path):
    """accuracy.csv's rows as dicts of str."""
    return plot_axes.read_rows("plot_accuracy.py", path, COLUMNS, "a psys accuracy output")


def number(text):
    return float(text) if text not in ("", None) else math.nan


def by_integrator(rows):
    """{integrator: [row, ...]} in the CSV's order, each integrator's rows by increasing dt,
    with the numbers as floats."""
    out = {}
    for r in rows:
        row = {k: (r[k] if k == "integrator" else number(r[k])) for k in COLUMNS}
        out.setdefault(r["integrator"], []).append(row)
    for name in out:
        out[name].sort(key=lambda r: r["dt"])
    return out


def unstable_note(rows):
    bad = [r["dt"] for r in rows if r["stable"] != 1]
    return f" (blew up at dt = {', '.join(f'{h:.3g}' for h in bad)} s)" if bad else ""


def drawn(rows):
    """The rows that have an error to draw on a log axis: stable, error > 0."""
    return [r for r in rows if r["stable"] == 1 and r["max_error"] > 0]


def work_precision_figure(rows):
    """Max position error against wall time per simulated second, a line per integrator."""
    fig, ax = plt.subplots(figsize=(7, 5), dpi=110)
    xs, ys = [], []
    for name, rs in by_integrator(rows).items():
        pts = drawn(rs)
        x = [r["wall_per_simulated_second"] for r in pts]
        y = [r["max_error"] for r in pts]
        ax.plot(x, y, "o-", label=name + unstable_note(rs), linewidth=1.2, markersize=4)
        xs += x
        ys += y
    number_axis(ax, "x", xs)
    number_axis(ax, "y", ys)
    ax.set_xlabel("wall time per simulated second [s]")
    ax.set_ylabel("max position error at the end [m]")
    ax.set_title("psys accuracy: error against cost")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), ncol=1)
    return fig


def convergence_figure(rows):
    """Max position error against the step, a line per integrator with its fitted order."""
    fig, ax = plt.subplots(figsize=(7, 5), dpi=110)
    xs, ys = [], []
    for name, rs in by_integrator(rows).items():
        pts = drawn(rs)
        order = rs[0]["observed_order"]
        fitted = f"order {order:.2f}" if math.isfinite(order) else "no fit"
        x = [r["dt"] for r in pts]
        y = [r["max_error"] for r in pts]
        (line,) = ax.plot(x, y, "-", linewidth=1.2,
                          label=f"{name}: {fitted} (table {int(rs[0]['table_order'])}){unstable_note(rs)}")
        for r in pts:
            ax.plot(r["dt"], r["max_error"], "o", color=line.get_color(), markersize=5,
                    markerfacecolor=line.get_color() if r["in_fit"] == 1 else "none")
        xs += x
        ys += y
    number_axis(ax, "x", xs)
    number_axis(ax, "y", ys)
    ax.set_xlabel("step h [s]")
    ax.set_ylabel("max position error at the end [m]")
    ax.set_title("psys accuracy: convergence (hollow: not in the fit)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), ncol=1)
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="the output directory of psys accuracy")
    ap.add_argument("--out", help="directory of the PNG files (default: DIR)")
    a = ap.parse_args()
    rows = read_csv(os.path.join(a.dir, "accuracy.csv"))
    if not any(r["stable"] == "1" for r in rows):
        fail(f"{a.dir}/accuracy.csv: every run blew up: no error to plot")
    out = a.out or a.dir
    os.makedirs(out, exist_ok=True)
    for name, fig in (("work-precision.png", work_precision_figure(rows)),
                      ("convergence.png", convergence_figure(rows))):
        path = os.path.join(out, name)
        fig.savefig(path, bbox_inches="tight")  # the legend beside the axes
        plt.close(fig)
        print(path)


if __name__ == "__main__":
    main()
