#!/usr/bin/python3
"""Plots the CSV of `psys scale` (matplotlib, Debian's python3-matplotlib).

    tools/plot_scale.py out/scale-gas.csv [more.csv ...] [--out DIR] [--threads T]

Writes three PNG files into DIR (default: the first CSV's directory), named after
the first CSV:
  <stem>-time.png          time per step against particles, one line per
                           integrator and thread count;
  <stem>-per-particle.png  time per particle-step against particles (flat is
                           linear scaling);
  <stem>-phases.png        the phase shares of every run at one thread count
                           (--threads; default: the largest in the data) as
                           stacked bars, one bar per integrator and size.
The particle axis is ticked at the sizes run; the times are in s, ms, us or ns,
whichever puts the largest at 1 or more. An axis is logarithmic where its
values span a factor of 10 or more, else linear; the ticks are plain numbers.
Rows whose status is not "ok" (runs that blew up) are left out and listed on
stderr.
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import plot_axes  # noqa: E402 (tools/plot_axes.py, beside this script)
from plot_axes import number_axis  # noqa: E402

REQUIRED = ["scene", "integrator", "particles", "threads", "seconds_per_step", "seconds_per_particle_step", "status"]


def fail(msg):
    plot_axes.fail("plot_scale.py", msg)


def read_rows(path):
    rows = plot_axes.read_rows("plot_scale.py", path, REQUIRED, "a psys scale CSV")
    for line, r in enumerate(rows, start=2):
        if r["status"] != "ok":  # a run that blew up has no timings
            continue
        try:
            r["particles"] = int(r["particles"])
            r["threads"] = int(r["threads"])
            r["seconds_per_step"] = float(r["seconds_per_step"])
            r["seconds_per_particle_step"] = float(r["seconds_per_particle_step"])
            r["shares"] = {k[len("share_"):]: float(v) for k, v in r.items() if k.startswith("share_")}
        except (TypeError, ValueError) as e:
            fail(f"{path}: line {line}: {e}")
    return rows


def series(rows):
    """(integrator, threads) -> rows sorted by particles."""
    out = {}
    for r in rows:
        out.setdefault((r["integrator"], r["threads"]), []).append(r)
    for v in out.values():
        v.sort(key=lambda r: r["particles"])
    return out


# The two line plots: the column and the axis label.
LINE_PLOTS = {
    "time": ("seconds_per_step", "time per step"),
    "per-particle": ("seconds_per_particle_step", "time per particle-step"),
}
UNITS = [("s", 1.0), ("ms", 1e3), ("us", 1e6), ("ns", 1e9)]


def unit(seconds):
    """The largest unit (of UNITS) in which the largest of `seconds` is at least 1
    (ns below that): the name and its factor from seconds."""
    top = max(seconds)
    return next(((name, f) for name, f in UNITS if top * f >= 1), UNITS[-1])


def line_figure(rows, kind, title):
    """One of LINE_PLOTS against particles, a line per integrator and thread
    count; returns the matplotlib Figure. The particle axis is ticked at the
    sizes run (at powers of 10 when there are more than 8); either axis is
    logarithmic only over a factor of 10 or more (plot_axes.number_axis)."""
    key, ylabel = LINE_PLOTS[kind]
    unit_name, factor = unit([r[key] for r in rows])
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    integrators = sorted({r["integrator"] for r in rows})
    colours = {name: plt.cm.tab10(i % 10) for i, name in enumerate(integrators)}
    styles = ["-", "--", ":", "-."]
    thread_counts = sorted({r["threads"] for r in rows})
    for (integrator, threads), rs in sorted(series(rows).items()):
        xs = [r["particles"] for r in rs]
        ys = [r[key] * factor for r in rs]
        style = styles[thread_counts.index(threads) % len(styles)]
        ax.plot(xs, ys, style, color=colours[integrator], marker="o", markersize=4,
                label=f"{integrator}, {threads} thread{'s' if threads != 1 else ''}")
    sizes = sorted({r["particles"] for r in rows})
    number_axis(ax, "x", sizes, ticks=sizes if len(sizes) <= 8 else None)
    number_axis(ax, "y", [r[key] * factor for r in rows])
    ax.set_xlabel("particles")
    ax.set_ylabel(f"{ylabel} [{unit_name}]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def phase_figure(rows, threads, title):
    """The phase shares of every run at `threads` threads as stacked bars, one
    bar per integrator and size; returns the matplotlib Figure."""
    rs = sorted([r for r in rows if r["threads"] == threads], key=lambda r: (r["integrator"], r["particles"]))
    if not rs:
        fail(f"no rows with {threads} threads")
    phases = [p for p in rs[0]["shares"] if any(r["shares"].get(p, 0.0) > 0.005 for r in rs)]
    other = [p for p in rs[0]["shares"] if p not in phases]
    labels = [f"{r['integrator']} {r['particles']:,}" for r in rs]
    fig, ax = plt.subplots(figsize=(max(7, 0.8 * len(rs) + 3), 5), dpi=110)
    bottom = [0.0] * len(rs)
    cmap = plt.cm.tab20
    for i, p in enumerate(phases + ["other"]):
        if p == "other":
            vals = [sum(max(r["shares"].get(q, 0.0), 0.0) for q in other) for r in rs]
        else:
            vals = [max(r["shares"].get(p, 0.0), 0.0) for r in rs]
        ax.bar(range(len(rs)), vals, bottom=bottom, color=cmap(i % 20), label=p, width=0.7)
        bottom = [b + v for b, v in zip(bottom, vals)]
    ax.set_xticks(range(len(rs)))
    ax.set_xticklabels(labels, fontsize=7, rotation=40, ha="right")
    number_axis(ax, "y", [0.0, *bottom])
    ax.set_ylabel("share of step time")
    ax.set_title(f"{title}, {threads} thread{'s' if threads != 1 else ''}")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv", nargs="+", help="CSV files written by psys scale")
    ap.add_argument("--out", help="directory of the PNG files (default: the first CSV's)")
    ap.add_argument("--threads", type=int, help="thread count of the phase plot (default: the largest)")
    a = ap.parse_args()
    rows = []
    for path in a.csv:
        for r in read_rows(path):
            if r["status"] == "ok":
                rows.append(r)
            else:
                print(f"plot_scale.py: {path}: {r['integrator']} n={r['particles']} threads={r['threads']} "
                      f"left out: {r['status']}", file=sys.stderr)
    if not rows:
        fail("no run finished (every status says it blew up)")
    out_dir = a.out or os.path.dirname(os.path.abspath(a.csv[0]))
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(a.csv[0]))[0]
    scenes = ", ".join(sorted({r["scene"] for r in rows}))
    threads = a.threads if a.threads is not None else max(r["threads"] for r in rows)
    figures = {
        "time": line_figure(rows, "time", f"psys scale: {scenes}"),
        "per-particle": line_figure(rows, "per-particle", f"psys scale: {scenes}, per particle"),
        "phases": phase_figure(rows, threads, f"psys scale: {scenes}, phases"),
    }
    for kind, fig in figures.items():
        path = os.path.join(out_dir, f"{stem}-{kind}.png")
        fig.savefig(path)
        plt.close(fig)
        print(path)


if __name__ == "__main__":
    main()
