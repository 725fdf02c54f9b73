"""The figures the scripts in examples/ and the plotting tools in tools/ draw can
be read: built by each script's figure function on a small input, every axes'
limits span its data (all of it inside, with a margin of at most a quarter of
the data's span on either side, so no fixed limit cuts a curve or leaves it in a
corner) and every tick label is a plain number (no offset, no 1e+03, no 10^3 or
2x10^1), except on an axis whose ticks are named (the integrators of a bar chart)."""
import importlib.util
import os
import re
import subprocess
import sys

import numpy as np
import pytest

import psys
from conftest import psys_binary

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import NullFormatter

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
EXAMPLES = os.path.join(ROOT, "examples")
TOOLS = os.path.join(ROOT, "tools")
RESULTS = os.path.join(ROOT, "bench", "results")
# A tick label as a plain number: digits, optionally a minus (matplotlib's is
# U+2212), thousands separators and a decimal point.
PLAIN_NUMBER = re.compile(r"[-\u2212]?(\d{1,3}(,\d{3})+|\d+)(\.\d+)?")
MARGIN = 0.25  # of the data's span, the most the limits may add on either side


def load(directory, name):
    """DIRECTORY/NAME.py as a module (its main() is not run)."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(directory, name + ".py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def example(name):
    return load(EXAMPLES, name)


def tool(name):
    """tools/NAME.py, which imports tools/plot_axes.py from beside it."""
    if os.path.abspath(TOOLS) not in sys.path:
        sys.path.insert(0, os.path.abspath(TOOLS))
    return load(TOOLS, name)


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


def axis_problems(ax, which, values, named=False):
    """What is wrong with one axis ("x" or "y") of `ax` given the plotted values on
    it; `named`: its tick labels are names, not numbers."""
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
    # A bar's base may lie on the limit: matplotlib's sticky edges (0 of a bar
    # chart) are where autoscaling adds no margin.
    sticky = {v for artist in ax.get_children() for v in getattr(artist.sticky_edges, which)}
    inside_lo = lo < dlo or (lo == dlo and dlo in sticky)
    inside_hi = dhi < hi or (dhi == hi and dhi in sticky)
    if not (inside_lo and inside_hi):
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
            if not named and not PLAIN_NUMBER.fullmatch(label):
                problems.append(f"{which}: {kind} tick label {label!r} is not a plain number")
    if labelled < (1 if named else 2):
        problems.append(f"{which}: {labelled} labelled tick(s) between the limits [{lo:.6g}, {hi:.6g}]")
    return problems


def figure_problems(fig, named=()):
    """What is wrong with each axes of `fig`, drawn as savefig draws it; `named`:
    the axes ("x", "y") whose tick labels are names."""
    fig.canvas.draw()
    problems = []
    for i, ax in enumerate(fig.axes):
        points = plotted_points(ax)
        for which, values in (("x", points[:, 0]), ("y", points[:, 1])):
            problems += [f"axes {i} ({ax.get_title()!r}) {p}"
                         for p in axis_problems(ax, which, values, named=which in named)]
    return problems


def check(fig, named=()):
    try:
        problems = figure_problems(fig, named)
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


def measured_scale_rows():
    """bench/results/scale-gas.csv as tools/plot_scale.py reads it: 3 integrators
    x 2 thread counts x 1k..1M particles; 48 to 716 ns a particle-step (15x)."""
    return [r for r in tool("plot_scale").read_rows(os.path.join(RESULTS, "scale-gas.csv")) if r["status"] == "ok"]


@pytest.mark.parametrize("kind", ["time", "per-particle"])
def test_plot_scale_of_the_measured_run(kind):
    check(tool("plot_scale").line_figure(measured_scale_rows(), kind, "gas"))


@pytest.mark.parametrize("threads", [1, 2])
def test_plot_scale_phases_of_the_measured_run(threads):
    check(tool("plot_scale").phase_figure(measured_scale_rows(), threads, "gas"), named="x")


def tool_scale_rows(particles, nanoseconds, integrator="symplectic-euler"):
    """Rows as tools/plot_scale.py's read_rows returns them."""
    return [dict(scene="gas", integrator=integrator, particles=n, threads=1, status="ok",
                 seconds_per_step=t * 1e-9 * n, seconds_per_particle_step=t * 1e-9,
                 shares={"force/repulsion": 0.7, "grid_build": 0.2, "integration": 0.04, "unattributed": 0.06})
            for n, t in zip(particles, nanoseconds)]


@pytest.mark.parametrize("particles, nanoseconds", [
    ((1000, 4000, 16000), (31.5, 29.1, 30.4)),            # 10%: a linear time axis
    ((1000, 1100, 1300), (1000.1, 1000.3, 1000.2)),       # both narrow, large values: no offset
    ((100, 300), (1e-3, 3e-3)),                           # tiny times (a test's 100 particles)
    ((1000, 10000, 100000), (15.0, 60.0, 150.0)),         # a factor of 10 exactly
    ((1000, 4000, 16000, 64000), (1.5, 30.0, 148.0, 90.0)),  # a factor of 99
    ((10**3, 10**4, 10**5, 10**6), (1.0, 30.0, 2000.0, 5.0)),  # three decades
    (tuple(1000 * 2**k for k in range(10)), (80.0,) * 10),  # ten sizes: the size axis at powers of 10
], ids=["10pc", "offset", "tiny", "10x", "99x", "3decades", "10sizes"])
@pytest.mark.parametrize("kind", ["time", "per-particle"])
def test_plot_scale_of_any_range(kind, particles, nanoseconds):
    rows = tool_scale_rows(particles, nanoseconds) + tool_scale_rows(particles, [2 * t for t in nanoseconds], "verlet")
    check(tool("plot_scale").line_figure(rows, kind, "gas"))


def test_plot_scale_phases_of_one_run():
    check(tool("plot_scale").phase_figure(tool_scale_rows([1000], [80.0]), 1, "gas"), named="x")


def test_plot_stability_limits_of_the_measured_study():
    # bench/results/stability-octagon.csv: 0.000613 s (explicit Euler) to 1 s (implicit Euler, the range's top).
    plot = tool("plot_stability")
    check(plot.limits_figure(plot.read_csv(os.path.join(RESULTS, "stability-octagon.csv"), [])), named="y")


@pytest.mark.parametrize("steps", [
    (0.000613, 0.00335, 0.00607, 0.00617, 0.00979),  # 16x: a log axis ticked at 1, 2 and 5 times powers of 10
    (0.00335, 0.00607, 0.00617),                     # under 10x: bars on a linear axis from 0
    (0.117,),                                        # one integrator
], ids=["16x", "2x", "one"])
def test_plot_stability_limits_of_any_range(steps):
    rows = [dict(integrator=f"integrator{i}", bracket="found", stable_dt=str(h)) for i, h in enumerate(steps)]
    rows.append(dict(integrator="unstable", bracket="unstable at the bottom of the range", stable_dt=""))
    check(tool("plot_stability").limits_figure(rows), named="y")


def energy_rows(runs, dt=0.01):
    """energy.csv rows (strings, as csv.DictReader gives them) from {integrator: (times, energies)}."""
    return [dict(integrator=name, dt=str(dt), time=repr(float(t)), energy=repr(float(e)))
            for name, (times, energies) in runs.items() for t, e in zip(times, energies)]


def energy_problems(runs, max_growth=0.5):
    plot = tool("plot_stability")
    fig = plot.energy_figure(*plot.energy_series(energy_rows(runs)), max_growth=max_growth)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    check(fig)
    return labels


def test_plot_stability_energy_cuts_a_blow_up_at_the_bound():
    t = np.arange(0, 2.005, 0.01)
    damped = 18.0 * np.exp(-t) + 0.5 * np.sin(40 * t)
    burst = t[:41]
    labels = energy_problems({
        "stable": (t, damped),
        "blows-up": (burst, np.append(damped[:30], 18.0 * 10.0 ** np.arange(1, 12))),  # to 1.8e12 J
        "to-inf": (burst[:35], np.append(damped[:34], np.inf)),
        "to-nan": (burst[:33], np.append(damped[:32], np.nan)),
        "escaped": (t[:90], damped[:90]),  # stopped below the bound
    })
    assert labels[1] == "blows-up: above the bound at t = 0.291 s, cut there"  # between 0.29 and 0.3 s
    assert labels[4] == "escaped: blew up at t = 0.89 s"
    assert labels[-1] == "bound E0 + 0.5 |E0| = 27 J (E0 = 18 J)"


def test_plot_stability_energy_of_an_undamped_scene_below_zero():
    # E0 = -10 J: the bound is -5 J (--max-growth 0.5); a symplectic run
    # oscillates about E0, an unstable one grows through the bound.
    t = np.arange(0, 1.0, 0.005)
    labels = energy_problems({"verlet": (t, -10 + 0.3 * np.sin(30 * t)),
                              "euler": (t[:120], -10 * np.exp(-2 * t[:120]) + 40 * t[:120] ** 4)})
    assert "above the bound" in labels[1] and "-5 J" in labels[-1]


def test_plot_stability_energy_with_every_run_stable():
    t = np.arange(0, 2.0, 0.01)
    labels = energy_problems({"rk4": (t, 18.0 * np.exp(-t)), "implicit-euler": (t, 18.0 * np.exp(-2 * t) - 7)},
                             max_growth=2.0)
    assert labels == ["rk4", "implicit-euler"]  # no cut, no bound drawn


def test_plot_stability_of_a_real_study(tmp_path):
    # A short study of the octagon (about 0.3 s): at rk4's limit the explicit
    # Euler and Verlet runs blow up (to 1e8 J and more).
    subprocess.run([psys_binary(), "stability", "octagon", "--integrators", "euler,verlet,rk4,implicit-euler",
                    "--dt-range", "1e-4:1", "--ratio", "1.1", "--duration", "1", "-q", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    plot = tool("plot_stability")
    series, dt = plot.energy_series(plot.read_csv(str(tmp_path / "energy.csv"), []))
    assert max(e.max() for _, e in series.values()) > 1e6  # something to cut
    check(plot.energy_figure(series, dt))
    check(plot.limits_figure(plot.read_csv(str(tmp_path / "stability.csv"), [])), named="y")


def accuracy_rows(errors, walls, unstable=()):
    """accuracy.csv's rows (as the CSV reader gives them: text) for two integrators
    over the steps 1e-3 .. 1e-2, with these max errors and costs; the steps in
    `unstable` blew up."""
    rows = []
    steps = np.geomspace(1e-3, 1e-2, len(errors))
    for name, order, scale in (("verlet", 2, 1.0), ("rk4", 4, 0.1)):
        for h, e, w in zip(steps, errors, walls):
            blown = name == "verlet" and h in unstable
            rows.append(dict(integrator=name, table_order=str(order), dt=repr(h), stable="0" if blown else "1",
                             max_error="" if blown else repr(e * scale), in_fit="0" if blown else "1",
                             observed_order=repr(float(order)), wall_per_simulated_second=repr(w * (1 + order))))
    return rows


@pytest.mark.parametrize("errors, walls", [
    ([1e-3, 1e-5, 1e-8, 1e-11], [0.01, 0.003, 0.001, 0.0003]),  # decades of both
    ([0.002, 0.0025, 0.003, 0.0035], [0.0105, 0.0104, 0.0103, 0.0102]),  # a narrow range of both
])
def test_plot_accuracy_of_any_range(errors, walls):
    plot = tool("plot_accuracy")
    rows = accuracy_rows(errors, walls)
    check(plot.work_precision_figure(rows))
    check(plot.convergence_figure(rows))


def test_plot_accuracy_leaves_out_a_blow_up():
    plot = tool("plot_accuracy")
    steps = np.geomspace(1e-3, 1e-2, 4)
    rows = accuracy_rows([1e-3, 1e-5, 1e-8, 1e-11], [0.01, 0.003, 0.001, 0.0003], unstable=(steps[-1],))
    fig = plot.convergence_figure(rows)
    ax = fig.axes[0]
    xs = np.concatenate([line.get_xdata() for line in ax.lines])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)
    assert np.isclose(xs, steps[-1]).sum() == 2  # rk4's line and marker there; none of verlet's
    assert any("blew up" in t for t in labels if t.startswith("verlet"))
    check(plot.work_precision_figure(rows))


def test_plot_accuracy_of_a_real_study(tmp_path):
    # The circle, three integrators over a decade of steps (about a second).
    subprocess.run([psys_binary(), "accuracy", "circle", "--integrators", "euler,verlet,rk4", "--dt-range",
                    "1e-3:1e-2", "--points", "3", "--duration", "0.5", "-q", "--out", str(tmp_path)],
                   check=True, capture_output=True)
    plot = tool("plot_accuracy")
    rows = plot.read_csv(str(tmp_path / "accuracy.csv"))
    check(plot.work_precision_figure(rows))
    check(plot.convergence_figure(rows))


def test_every_tool_that_plots_is_checked():
    plotting = sorted(os.path.relpath(os.path.join(d, f), ROOT) for top in ("tools", "python")
                      for d, _, files in os.walk(os.path.join(ROOT, top)) for f in files
                      if f.endswith(".py") and "savefig" in open(os.path.join(d, f)).read())
    assert plotting == ["tools/plot_accuracy.py", "tools/plot_scale.py", "tools/plot_stability.py"]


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
    # Bars may stand on the limit (their sticky base at 0); a line may not touch one.
    assert problems(lambda ax: ax.bar([0, 1], [0.5, 1.0])) == ""
    assert "not inside" in problems(lambda ax: (ax.plot([0, 1], [0, 1.0]), ax.set_ylim(0, 1.05)))
