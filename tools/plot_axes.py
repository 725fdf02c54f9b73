"""What the plotting tools (tools/plot_scale.py, plot_stability.py,
plot_accuracy.py) share: number axes, and reading the CSV they plot (a module
they import, not a tool).

number_axis() sets one axis's scale and ticks from the values plotted on it.
The axis is logarithmic only where the values are positive and span a factor
of 10 or more: over a narrower range a logarithmic axis shows a tick or two,
labelled in scientific notation (a lone "10^-7"). A logarithmic axis is ticked
at powers of 10 and, below a factor of 100, also at 2 and 5 times them, so any
such range has two labelled ticks or more. Every label is a plain number: no
offset, no multiplier, no 1e+03 or 10^3.
"""
import csv
import sys

import numpy as np
from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter, ScalarFormatter


def fail(tool, msg):
    """Exits 2 with `tool`'s error line."""
    print(f"{tool}: error: {msg}", file=sys.stderr)
    sys.exit(2)


def read_rows(tool, path, required, what):
    """The rows of the CSV at `path` as dicts of str; exits 2 (fail) if it cannot
    be read, lacks a column of `required` (then it is not `what`) or has no rows."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in required if c not in (reader.fieldnames or [])]
            if missing:
                fail(tool, f"{path}: not {what} (missing column(s) {', '.join(missing)})")
            rows = list(reader)
    except OSError as e:
        fail(tool, f"{path}: {e.strerror}")
    if not rows:
        fail(tool, f"{path}: no rows")
    return rows


def plain(value, _position=None):
    """A tick label as a plain number (to 6 significant digits, which drops
    float noise such as 0.30000000000000004): 20, 0.005 or 16,384."""
    value = float(f"{value:.6g}")
    return f"{value:,.0f}" if value == round(value) else np.format_float_positional(value, trim="-")


def number_axis(ax, which, values, ticks=None):
    """Scale and ticks of axis `which` ("x" or "y") of `ax` for the plotted `values`.
    `ticks` (optional): where to tick a logarithmic axis instead of the powers
    of 10 (the sizes a scaling run measured, say)."""
    axis = getattr(ax, which + "axis")
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size and values.min() > 0 and values.max() >= 10 * values.min():
        getattr(ax, f"set_{which}scale")("log")
        if ticks is not None:
            axis.set_major_locator(FixedLocator(ticks))
        else:
            axis.set_major_locator(LogLocator(subs=(1,) if values.max() >= 100 * values.min() else (1, 2, 5)))
        axis.set_major_formatter(FuncFormatter(plain))
        axis.set_minor_formatter(NullFormatter())
    else:
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        axis.set_major_formatter(formatter)
