"""Tables returned by psys.run, psys.scale and psys.stability: NumPy structured arrays."""
import numpy as np

ENERGY_DTYPE = np.dtype([("step", np.int64), ("time", np.float64), ("kinetic", np.float64),
                         ("potential", np.float64), ("total", np.float64)])
FINAL_DTYPE = np.dtype([("id", np.int32), ("x", np.float64), ("y", np.float64),
                        ("vx", np.float64), ("vy", np.float64)])


def energies(rows):
    """energy.csv's rows (step, time, kinetic, potential, total) from an (k, 5) float array."""
    out = np.empty(len(rows), dtype=ENERGY_DTYPE)
    out["step"] = rows[:, 0].astype(np.int64)
    for i, name in enumerate(ENERGY_DTYPE.names[1:], start=1):
        out[name] = rows[:, i]
    return out


def final(ids, x, v):
    """final.csv's rows (id, x, y, vx, vy), in increasing id as final.csv has them
    (a reorder leaves the engine's arrays in another order)."""
    order = np.argsort(ids, kind="stable")
    ids, x, v = ids[order], x[order], v[order]
    out = np.empty(len(ids), dtype=FINAL_DTYPE)
    out["id"] = ids
    out["x"], out["y"] = x[:, 0], x[:, 1]
    out["vx"], out["vy"] = v[:, 0], v[:, 1]
    return out


def stability_energies(names, counts, dt, points):
    """energy.csv of psys stability (integrator, dt, time, energy): `counts[i]` rows
    of integrator `names[i]` in turn, at the shared step `dt`, from a (k, 2) float
    array of time and energy."""
    width = max((len(n) for n in names), default=1)
    out = np.empty(len(points), dtype=[("integrator", f"U{width}"), ("dt", np.float64), ("time", np.float64),
                                       ("energy", np.float64)])
    out["integrator"] = np.repeat(np.array(names, dtype=f"U{width}"), counts)
    out["dt"] = dt
    out["time"], out["energy"] = points[:, 0], points[:, 1]
    return out


def rows_to_array(rows):
    """A list of dicts with the same keys (psys scale's rows) as a structured array."""
    if not rows:
        return np.empty(0, dtype=[("scene", "U16")])
    fields = []
    for key, value in rows[0].items():
        if isinstance(value, str):
            width = max(len(r[key]) for r in rows)
            fields.append((key, f"U{max(width, 1)}"))
        elif isinstance(value, (bool, np.bool_)):
            fields.append((key, np.bool_))
        elif isinstance(value, (int, np.integer)):
            fields.append((key, np.int64))
        else:
            fields.append((key, np.float64))
    out = np.empty(len(rows), dtype=fields)
    for i, r in enumerate(rows):
        out[i] = tuple(r[k] for k, _ in fields)
    return out


def frame(table):
    """A structured array (psys.run's 'energies' or 'final', psys.scale's rows,
    psys.stability's 'energies') as a pandas DataFrame. Needs pandas (Debian: python3-pandas)."""
    import pandas as pd  # optional: only this function needs it
    return pd.DataFrame.from_records(table)
