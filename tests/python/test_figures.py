"""The figures the scripts in examples/ draw can be read: built by each example's
figure() on a small input, every axes' limits span its data (all of it inside,
with a margin of at most a quarter of the data's span on either side, so no
fixed limit cuts a curve or leaves it in a corner) and every tick label is a
plain number (no offset, no 1e+03, no 10^3 or 2x10^1)."""
import importlib.util
import os
import re

import numpy as np
import pytest

import psys

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import NullFormatter

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "..", "examples")
# A tick label as a plain number: digits, optionally a minus (matplotlib's is
# U+2212), thousands separators and a decimal point.
PLAIN_NUMBER = re.compile(r"[-\u2212]?(\d{1,3}(,\d{3})+|\d+)(\.\d+)?")
MARGIN = 0.25  # of the data's span, the most the limits may add on either side


def example(name):
    """examples/NAME.py as a module (its main() is not run)."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXAMPLES, name + ".py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def plotted_points(ax):
    """Every point the axes draws in data coordinates (lines, collections, patches), as an (n, 2) array."""
    points = [line.get_xydata() for line in ax.lines]
    for c in ax.collections:
        if c.get_offset_transform() == ax.transData:  # scatter: the markers' positions
            points.append(np.asarray(c.get_offsets()))
        if c.get_transform() == ax.transData:  # line and polygon collections: their vertices
            points += [p.vertices for p in c.get_paths()]
    for p in ax.patches:  # bars, filled areas
        points.append(p.get_patch_transform().transform(p.get_path().vertices))
    return np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in points])


def axis_problems(ax, which, values):
    """What is wrong with one axis ("x" or "y") of `ax` given the plotted values on it."""
    axis = getattr(ax, which + "axis")
    scale = axis.get_scale()
    lo, hi = sorted(getattr(ax, f"get_{which}lim")())
    values = values[np.isfinite(values)]
    if scale == "log":
        values = values[values > 0]
    if values.size == 0:
        return [f"{which}: nothing plotted"]
    problems = []
    dlo, dhi = values.min(), values.max()
    if not lo < dlo <= dhi < hi:
        problems.append(f"{which}: data [{dlo:.6g}, {dhi:.6g}] not inside the limits [{lo:.6g}, {hi:.6g}]")
    to = np.log10 if scale == "log" else (lambda v: v)
    span = to(dhi) - to(dlo)
    if span > 0 and max(to(dlo) - to(lo), to(hi) - to(dhi)) > MARGIN * span:
        problems.append(f"{which}: limits [{lo:.6g}, {hi:.6g}] exceed the data [{dlo:.6g}, {dhi:.6g}]"
                        f" by more than {MARGIN:.0%} of its span ({scale} axis)")
    labelled = 0
    for kind in ("major", "minor"):
        locs = getattr(axis, f"get_{kind}_locator")()()
        formatter = getattr(axis, f"get_{kind}_formatter")()
        labels = formatter.format_ticks(locs)
        if kind == "major" and formatter.get_offset():
            problems.append(f"{which}: tick offset or multiplier {formatter.get_offset()!r}")
        for loc, label in zip(locs, labels):
            if not lo <= loc <= hi or not label:
                continue
            labelled += kind == "major"
            if not PLAIN_NUMBER.fullmatch(label):
                problems.append(f"{which}: {kind} tick label {label!r} is not a plain number")
    if labelled < 2:
        problems.append(f"{which}: {labelled} labelled tick(s) between the limits [{lo:.6g}, {hi:.6g}]")
    return problems


def figure_problems(fig):
    """What is wrong with each axes of `fig`, drawn as savefig draws it."""
    fig.canvas.draw()
    problems = []
    for i, ax in enumerate(fig.axes):
        points = plotted_points(ax)
        for which, values in (("x", points[:, 0]), ("y", points[:, 1])):
            problems += [f"axes {i} ({ax.get_title()!r}) {p}" for p in axis_problems(ax, which, values)]
    return problems


def check(fig):
    try:
        problems = figure_problems(fig)
    finally:
        plt.close(fig)
    assert not problems, "\n".join(problems)


def test_energy_octagon():
    # 1.5 s: explicit Euler blows up (at 0.83 s) and the others fall below 0 J.
    module = example("energy_octagon")
    check(module.figure(module.runs(duration=1.5)))


def test_drag_particle():
    # 1 s: the dragged end goes above y = 1 (to 1.1), the chain stays right of x = -0.01.
    module = example("drag_particle")
    check(module.figure(*module.drag(seconds=1.0)))


def test_scaling_sweep_of_a_real_sweep():
    rows = np.concatenate(psys.sweep([dict(command="scale", scene="gas", n=n, steps=2, threads=1) for n in (64, 256)]))
    check(example("scaling_sweep").figure(rows))


def scale_rows(particles, nanoseconds):
    """psys.scale rows with the fields scaling_sweep.figure reads."""
    dtype = [("scene", "U16"), ("integrator", "U24"), ("particles", "i8"), ("threads", "i8"),
             ("seconds_per_particle_step", "f8")]
    return np.array([("gas", "symplectic-euler", n, 1, t * 1e-9) for n, t in zip(particles, nanoseconds)], dtype=dtype)


@pytest.mark.parametrize("nanoseconds", [
    (31.5, 29.1, 30.4),          # 10%: a linear axis
    (47.2, 49.3, 48.6, 48.61),   # 4%
    (1000.1, 1000.3, 1000.2),    # 0.02% of a large value: no offset
    (15.0, 60.0, 150.0),         # a factor of 10 exactly: a log axis with two ticks or more
    (1.5, 30.0, 148.0),          # a factor of 99: ticks at 1, 2 and 5 times powers of 10
    (1.0, 30.0, 2000.0),         # three decades
    (2e-3, 0.5, 40.0),           # below 1 ns: plain decimals
], ids=["10pc", "4pc", "offset", "10x", "99x", "3decades", "small"])
def test_scaling_sweep_of_any_range(nanoseconds):
    particles = [1000, 4000, 16000, 64000][:len(nanoseconds)]
    check(example("scaling_sweep").figure(scale_rows(particles, nanoseconds)))


def test_every_example_that_plots_is_checked():
    plotting = sorted(f[:-3] for f in os.listdir(EXAMPLES)
                      if f.endswith(".py") and "savefig" in open(os.path.join(EXAMPLES, f)).read())
    assert plotting == ["drag_particle", "energy_octagon", "scaling_sweep"]


def test_the_check_finds_what_it_looks_for():
    """figure_problems flags fixed limits that cut data or leave it in a corner,
    scientific and offset tick labels, and a log axis with too few ticks."""
    def problems(plot):
        fig, ax = plt.subplots()
        plot(ax)
        try:
            return " | ".join(figure_problems(fig))
        finally:
            plt.close(fig)

    assert problems(lambda ax: ax.plot([0, 1, 2], [0, 1, 0.5])) == ""
    assert "not inside" in problems(lambda ax: (ax.plot([0, 1], [0, 1.07]), ax.set_ylim(-1, 1)))
    assert "exceed" in problems(lambda ax: (ax.plot([0, 1], [0.3, 0.9]), ax.set_ylim(0, 1)))
    assert "not a plain number" in problems(lambda ax: ax.loglog([1e3, 1.6e4], [29.0, 32.0]))
    assert "offset" in problems(lambda ax: ax.plot([0, 1], [1000.1, 1000.2]))
    assert "multiplier" in problems(lambda ax: ax.plot([0, 1], [1e-9, 3e-9]))
    assert "labelled tick" in problems(lambda ax: (ax.loglog([1e3, 1.6e4], [29.0, 32.0]),
                                                   ax.yaxis.set_minor_formatter(NullFormatter())))
