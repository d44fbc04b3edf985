"""Run the benchmarks and print one table: ``python -m benchmarks [NAME ...] [--quick] [--json FILE]``.

Each benchmark runs in a process of its own (``python -m benchmarks --child NAME``, through
:func:`benchmarks._child.run_child`): what one leaves behind cannot slow the next. In one process,
after the controller benchmark had run, Brian2's Cython runtime stepped the generic engine's plain
network at 3,800 steps/s instead of 16,000 (its run loop's garbage collections then walk the
1.3 million objects left behind), which made the generic engine look 4x faster than it is; a
benchmark that crashes its process leaves the others' rows as they are.
"""

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
import time

import benchmarks
from benchmarks._child import run_child
from neurodrone_common.atomic import atomic_write


def available():
    """Names of the benchmark modules in this package."""
    return sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if not m.name.startswith("_"))


def machine_description():
    """A one-line description of the machine the figures come from."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def format_table(rows):
    """Render benchmark rows as a Markdown table."""
    lines = ["| benchmark | value | unit | goal | note |", "|---|---|---|---|---|"]
    for r in rows:
        value = r.get("value")
        text = "n/a" if value is None else f"{value:.4g}"
        lines.append(f"| {r['name']} | {text} | {r.get('unit', '')} | {r.get('goal', '')} | {r.get('note', '')} |")
    return "\n".join(lines)


def main(argv=None):
    names = available()
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all of {', '.join(names)})")
    parser.add_argument("--quick", action="store_true", help="shorter runs (less precise figures)")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)  # one benchmark, rows as JSON
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in names]
    if unknown:
        print(f"error: unknown benchmark {unknown[0]!r}; choose from {', '.join(names)}", file=sys.stderr)
        return 2
    if args.child:
        return _child(args.names, args.quick)
    rows = []
    for name in args.names or names:
        start = time.perf_counter()
        print(f"running {name} ...", file=sys.stderr, flush=True)
        try:
            rows.extend(run_child("benchmarks", name, *(["--quick"] if args.quick else []), timeout=3600)["rows"])
        except Exception as exc:  # a failing benchmark must not hide the others' figures
            rows.append({"name": name, "value": None, "unit": "", "goal": "", "note": f"failed: {exc}"})
        print(f"  {name}: {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
    print(f"Machine: {machine_description()}\n")
    print(format_table(rows))
    if args.json:
        atomic_write(args.json, json.dumps({"machine": machine_description(), "rows": rows}, indent=2))
    return 0


def _child(names, quick):
    """Run the benchmarks ``names`` in this process; print their rows as one JSON line."""
    rows = []
    for name in names:
        rows.extend(importlib.import_module(f"benchmarks.{name}").run(quick=quick))
    print(json.dumps({"rows": rows}, default=_plain))
    return 0


def _plain(value):
    """A NumPy scalar in a row as the Python number it holds."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"a benchmark row holds a {type(value).__name__}, which JSON cannot write")


if __name__ == "__main__":
    sys.exit(main())
