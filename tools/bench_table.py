#!/usr/bin/python3
"""Markdown table of a Google Benchmark JSON file (psys_bench --benchmark_out=FILE.json).

Usage: tools/bench_table.py FILE.json [--out FILE.md]

One row per benchmark: its median aggregate if the file has aggregates
(--benchmark_repetitions=N), else its run (the median run if it was repeated).
Columns: real time per iteration, particles per second (items_per_second), ns per
particle, the speedup of a threads:T row over the same benchmark at threads:1,
bytes per second and, for the force rows, that as a fraction of the triad's
bandwidth at the same thread count, and the other counters. Above the table: the
machine (from the file's context) and the triad bandwidth per thread count.

Standard library only (runs on Debian's /usr/bin/python3 as well as any other).
"""

import argparse
import json
import math
import re
import sys

SUFFIXES = ("/real_time", "/process_time", "/manual_time")


class BenchTableError(Exception):
    pass


def fail(message):
    print(f"bench_table.py: {message}", file=sys.stderr)
    sys.exit(1)


def load(path):
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as e:
        raise BenchTableError(f"{path}: cannot read: {e.strerror}")
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BenchTableError(f"{path}: not valid JSON: {e}")
    if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
        raise BenchTableError(f"{path}: not a Google Benchmark JSON file (no \"benchmarks\" list)")
    if not all(isinstance(b, dict) and isinstance(b.get("name"), str) for b in data["benchmarks"]):
        raise BenchTableError(f"{path}: malformed: every entry of \"benchmarks\" needs a \"name\"")
    if not data["benchmarks"]:
        raise BenchTableError(f"{path}: no benchmarks in the file")
    context = data.get("context", {})
    return (context if isinstance(context, dict) else {}), data["benchmarks"]


def display_name(run_name):
    for s in SUFFIXES:
        while run_name.endswith(s):
            run_name = run_name[: -len(s)]
    return run_name


def select_rows(path, benchmarks):
    """One entry per benchmark, in file order: the median aggregate, or the (median) run."""
    medians = [b for b in benchmarks if b.get("run_type") == "aggregate" and b.get("aggregate_name") == "median"]
    if medians:
        return medians
    groups = {}
    for b in benchmarks:
        if b.get("run_type", "iteration") == "iteration":
            groups.setdefault(b.get("run_name", b["name"]), []).append(b)
    if not groups:
        raise BenchTableError(f"{path}: neither median aggregates nor plain runs in the file")
    rows = []
    for runs in groups.values():
        ok = [r for r in runs if not r.get("error_occurred") and isinstance(r.get("real_time"), (int, float))]
        if not ok:
            rows.append(runs[0])
            continue
        ok.sort(key=lambda r: r["real_time"])
        rows.append(ok[(len(ok) - 1) // 2])  # the lower median: a run that happened
    return rows


UNIT_SECONDS = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def seconds(b, path):
    t = b.get("real_time")
    unit = b.get("time_unit", "ns")
    if not isinstance(t, (int, float)) or unit not in UNIT_SECONDS:
        raise BenchTableError(f"{path}: malformed entry {b['name']!r}: real_time / time_unit missing or unknown")
    return float(t) * UNIT_SECONDS[unit]


def sig(x, digits=3):
    """x to `digits` significant digits, without an exponent for everyday magnitudes."""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))
    return f"{x:.{decimals}f}"


def fmt_time(s):
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if s >= scale:
            return f"{sig(s / scale)} {unit}"
    return f"{sig(s / 1e-9)} ns"


def fmt_rate(x, what=""):
    for prefix, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= scale:
            return f"{sig(x / scale)} {prefix}{what}/s"
    return f"{sig(x)} {what}/s"


def fmt_count(x):
    for prefix, scale in (("M", 1e6), ("k", 1e3)):
        if abs(x) >= scale:
            return f"{sig(x / scale)}{prefix}"
    return sig(x) if x != int(x) else str(int(x))


def threads_of(name):
    m = re.search(r"/threads:(\d+)(/|$)", name)
    return int(m.group(1)) if m else None


def counters_text(b):
    """The counters that explain a row's cost, in words."""
    parts = []
    if "pairs" in b:
        parts.append(f"{fmt_count(b['pairs'])} pairs")
    if "elements" in b:
        parts.append(f"{fmt_count(b['elements'])} elements")
    # springs_ and triangles_per_second: results written before elements_per_second.
    for key, what in (("pairs_per_second", " pairs"), ("elements_per_second", " elements"),
                      ("springs_per_second", " springs"), ("triangles_per_second", " triangles")):
        if key in b:
            parts.append(fmt_rate(b[key], what))
    if "contacts" in b:
        parts.append(f"contacts {sig(100 * b['contacts'], 2)}%")
    if "cg_iterations" in b:
        parts.append(f"CG {sig(b['cg_iterations'])}/step")
    if b.get("restarts"):
        parts.append(f"restarts {fmt_count(b['restarts'])}")
    if "threads_joined" in b:
        parts.append(f"**only {fmt_count(b['threads_joined'])} threads joined**")
    if "cpu_util" in b:
        parts.append(f"cpu {b['cpu_util']:.2f}")
    if b.get("label"):
        parts.append(b["label"])
    return ", ".join(parts)


def machine_line(context):
    bits = []
    if context.get("host_name"):
        bits.append(str(context["host_name"]))
    if "num_cpus" in context:
        cpu = f"{context['num_cpus']} CPUs"
        if context.get("mhz_per_cpu"):
            cpu += f" @ {context['mhz_per_cpu']} MHz"
        bits.append(cpu)
    caches = context.get("caches") or []
    if caches:
        def kib(size):
            return f"{size // (1024 * 1024)} MiB" if size >= 1024 * 1024 else f"{size // 1024} KiB"

        described = []
        for c in caches:
            try:
                kind = {"Data": "D", "Instruction": "I", "Unified": ""}.get(c.get("type"), "")
                share = f" x{c['num_sharing']}" if c.get("num_sharing", 0) > 1 else ""
                described.append(f"L{c['level']}{kind} {kib(int(c['size']))}{share}")
            except (KeyError, TypeError, ValueError):
                continue
        bits.append("caches " + ", ".join(described))
    else:
        bits.append("caches not reported")
    if context.get("date"):
        bits.append(str(context["date"]))
    if context.get("library_build_type"):
        bits.append(f"benchmark library: {context['library_build_type']} build")
    if context.get("psys_pinning"):
        bits.append(f"pinning {context['psys_pinning']}")
    return "Machine: " + "; ".join(bits) + "."


def table(path):
    context, benchmarks = load(path)
    rows = select_rows(path, benchmarks)

    entries = []  # (display name, entry, seconds or None)
    for b in rows:
        name = display_name(b.get("run_name", b["name"]))
        t = None if b.get("error_occurred") else seconds(b, path)
        entries.append((name, b, t))
    by_name = {name: (b, t) for name, b, t in entries}

    triad = {}  # threads -> bytes per second
    for name, b, t in entries:
        if name.startswith("BM_Triad/") and "bytes_per_second" in b:
            triad[threads_of(name)] = b["bytes_per_second"]

    out = [machine_line(context)]
    if triad:
        out.append("Triad bandwidth (a = b + s c, 24 B per element): " +
                   ", ".join(f"{sig(bw / 1e9)} GB/s at {k} thread{'s' if k != 1 else ''}"
                             for k, bw in sorted(triad.items(), key=lambda kv: kv[0] or 0)) + ".")
    else:
        out.append("Triad bandwidth: not in this file (no BM_Triad rows).")
    out.append("")
    out.append("time: real time per iteration (median); vs 1 thread: the threads:1 row's time over this one's; "
               "GB/s: estimated bytes streamed per second; of triad: that over the triad's at the same thread count "
               "(the triad streams DRAM: data that fit in cache can exceed 100%); cpu: process CPU seconds per wall "
               "second.")
    out.append("")
    out.append("| benchmark | time | particles/s | ns/particle | vs 1 thread | GB/s | of triad | counters |")
    out.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for name, b, t in entries:
        if t is None:
            out.append(f"| {name} | error: {b.get('error_message', '?')} | | | | | | |")
            continue
        items = b.get("items_per_second")
        cells = [name, fmt_time(t)]
        cells.append(fmt_rate(items) if items else "")
        cells.append(sig(1e9 / items) if items else "")
        speedup = ""
        threads = threads_of(name)
        if threads is not None and threads != 1:
            base = by_name.get(re.sub(r"/threads:\d+", "/threads:1", name, count=1))
            if base and base[1]:
                speedup = f"{base[1] / t:.2f}x"
        cells.append(speedup)
        bw = b.get("bytes_per_second")
        cells.append(sig(bw / 1e9) if bw else "")
        frac = ""
        if bw and name.startswith(("BM_Force/", "BM_ForceJacobian/")) and triad.get(threads):
            frac = f"{100 * bw / triad[threads]:.0f}%"
        cells.append(frac)
        cells.append(counters_text(b))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv):
    parser = argparse.ArgumentParser(description="Markdown table of a Google Benchmark JSON file")
    parser.add_argument("json", metavar="FILE.json")
    parser.add_argument("--out", metavar="FILE.md", help="also write the table to this file")
    args = parser.parse_args(argv)
    try:
        text = table(args.json)
    except BenchTableError as e:
        fail(str(e))
    except (TypeError, ValueError, KeyError, AttributeError) as e:  # a field of an unexpected type
        fail(f"{args.json}: malformed: {type(e).__name__}: {e}")
    sys.stdout.write(text)
    if args.out:
        try:
            with open(args.out, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            fail(f"{args.out}: cannot write: {e.strerror}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
