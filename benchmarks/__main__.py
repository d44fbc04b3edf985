"""Run the benchmarks and print one table: ``python -m benchmarks [NAME ...] [--quick] [--json FILE]``."""

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
import time

import benchmarks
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
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in names]
    if unknown:
        print(f"error: unknown benchmark {unknown[0]!r}; choose from {', '.join(names)}", file=sys.stderr)
        return 2
    rows = []
    for name in args.names or names:
        start = time.perf_counter()
        print(f"running {name} ...", file=sys.stderr, flush=True)
        try:
            module = importlib.import_module(f"benchmarks.{name}")
            rows.extend(module.run(quick=args.quick))
        except Exception as exc:  # a failing benchmark must not hide the others' figures
            rows.append({"name": name, "value": None, "unit": "", "goal": "", "note": f"failed: {exc}"})
        print(f"  {name}: {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
    print(f"Machine: {machine_description()}\n")
    print(format_table(rows))
    if args.json:
        atomic_write(args.json, json.dumps({"machine": machine_description(), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
