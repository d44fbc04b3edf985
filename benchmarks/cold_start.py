"""Cold start: the README's demo on empty caches, and where its time goes.

The demo (``python -m models.reproduce --quick``, the README's main command) runs in a child
process three times, in one sitting:

1. cold: empty private caches (``NUMBA_CACHE_DIR`` and ``NEURODRONE_CACHE`` point into a fresh
   temporary folder, so no other checkout's cache is touched), as on a fresh machine;
2. warm: the same command again on the caches the cold run left (a fresh output folder);
3. profiled: on empty caches again, in one process (``--workers 0``) with a listener on Numba's
   compile events, which gives the compile time of each function (CPU time, exclusive of the
   functions it compiles inside it) and the Cython modules Brian2 compiled (files in its cache);
4. profiled as it runs: on empty caches again, as the README runs it (a local Dask cluster),
   the same listener in every process (the forked ones inherit it): the compile time of the
   main process, of the helper that compiles the vision kernels beside it
   (:mod:`models.loop.compile_ahead`) and of the workers. The main process's share is the one
   the cold run waits for.

Rows: the cold and warm wall times (goal: cold <= 30 s on 2 cores), the compile time per
Numba function (largest first), the total compile time, the compile time per process of the
run as it runs, and the number of Brian2 Cython modules compiled (goal 0 on the fast engine:
Brian2 only describes the networks there). ``--quick`` skips the profiled runs.
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._child import REPO, child_env

__all__ = ["run", "demo_wall", "compile_profile"]

#: The README's demo (its options, without the output folder).
DEMO = ("-m", "models.reproduce", "--quick", "--no-progress")
#: The demo's goal on a fresh machine (s) on 2 cores.
COLD_GOAL_S = 30.0
#: Functions listed one per row in the compile profile (the rest summed in one row).
TOP_FUNCTIONS = 12


def _environment(cache_root):
    return child_env(NUMBA_CACHE_DIR=str(Path(cache_root) / "numba"),
                     NEURODRONE_CACHE=str(Path(cache_root) / "neurodrone"))


def demo_wall(cache_root, out, extra=()):
    """Wall time (s) of the demo in a child process on the caches under ``cache_root``."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *DEMO, "--out", str(out), *extra], env=_environment(cache_root),
                          cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the demo failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
    return wall


class _CompileTimes:
    """Numba ``numba:compile`` listener: CPU seconds per function (this process's CPU time, which
    other processes on a shared machine do not inflate as they do wall time), each exclusive of
    the compiles nested in it. With ``log`` (a file path), every compile is also appended there as
    one JSON line with the process's name, which a forked process, holding its own copy of the
    listener, writes too."""

    def __init__(self, log=None):
        import multiprocessing

        from numba.core import event

        class Listener(event.Listener):
            def on_start(inner, ev):
                dispatcher = ev.data["dispatcher"]
                function = dispatcher.py_func
                self.stack.append([f"{function.__module__}.{function.__qualname__}", time.process_time(), 0.0])

            def on_end(inner, ev):
                name, start, nested = self.stack.pop()
                spent = time.process_time() - start
                self.seconds[name] = self.seconds.get(name, 0.0) + spent - nested
                self.count[name] = self.count.get(name, 0) + 1
                if self.stack:
                    self.stack[-1][2] += spent
                if log is not None:
                    line = json.dumps({"process": multiprocessing.current_process().name, "pid": os.getpid(),
                                       "name": name, "seconds": spent - nested})
                    with open(log, "a", encoding="utf-8") as file:
                        file.write(line + "\n")

        self.stack, self.seconds, self.count = [], {}, {}
        self.listener = Listener()
        event.register("numba:compile", self.listener)


def _profile_child(out, report, as_run=False):
    """In the child: run the demo with the compile listener (in this process, or ``as_run`` on its
    Dask cluster); write the profile."""
    log = Path(report).with_suffix(".log")
    times = _CompileTimes(log if as_run else None)
    from models.experiments.reproduce import main

    start = time.perf_counter()
    code = main([*DEMO[2:], "--out", str(out), *(() if as_run else ("--workers", "0"))])
    wall = time.perf_counter() - start
    cache = Path(os.environ["NEURODRONE_CACHE"])
    cython = sorted(p.name for p in cache.rglob("*.so")) if cache.exists() else []
    per_process = {}
    if as_run and log.exists():
        for line in log.read_text(encoding="utf-8").splitlines():
            entry = json.loads(line)
            who = "main" if entry["pid"] == os.getpid() else entry["process"]
            per_process.setdefault(who, {}).setdefault(entry["name"], 0.0)
            per_process[who][entry["name"]] += entry["seconds"]
    Path(report).write_text(json.dumps({"code": code, "wall_s": wall, "seconds": times.seconds,
                                        "count": times.count, "cython_modules": cython,
                                        "per_process": per_process}))


def compile_profile(cache_root, out, as_run=False):
    """The profiled run on empty caches under ``cache_root``: a dict (see :func:`_profile_child`)."""
    report = Path(cache_root) / "profile.json"
    Path(cache_root).mkdir(parents=True, exist_ok=True)
    mode = "--profile-as-run" if as_run else "--profile-child"
    done = subprocess.run([sys.executable, "-m", "benchmarks.cold_start", mode, str(out), str(report)],
                          env=_environment(cache_root), cwd=REPO,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"the profiled demo failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
    return json.loads(report.read_text())


def run(quick=False):
    """Benchmark rows (see the module docstring)."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="neurodrone-cold-") as tmp:
        load = os.getloadavg()[0]
        cold = demo_wall(Path(tmp) / "caches", Path(tmp) / "out-cold")
        warm = demo_wall(Path(tmp) / "caches", Path(tmp) / "out-warm")
        note = f"python -m models.reproduce --quick (2 trials on a 2-worker Dask cluster), load average {load:.1f}"
        rows.append({"name": "README demo, cold (empty Numba and Brian2 caches)", "value": cold, "unit": "s",
                     "goal": f"<= {COLD_GOAL_S:g} on 2 cores",
                     "note": f"{note}; {cold / warm:.1f}x the warm run below (same sitting)"})
        rows.append({"name": "README demo, warm (the caches of the cold run)", "value": warm, "unit": "s",
                     "goal": "reference", "note": note})
        if quick:
            return rows
        profile = compile_profile(Path(tmp) / "profile-caches", Path(tmp) / "out-profile")
        as_run = compile_profile(Path(tmp) / "as-run-caches", Path(tmp) / "out-as-run", as_run=True)
    seconds = sorted(profile["seconds"].items(), key=lambda item: -item[1])
    total = sum(s for _, s in seconds)
    rows.append({"name": "README demo, one process, cold: Numba compile in all (CPU time)", "value": total, "unit": "s",
                 "goal": "", "note": f"{len(seconds)} functions compiled; the run took {profile['wall_s']:.1f} s "
                                     f"(--workers 0); load average {os.getloadavg()[0]:.1f}"})
    camera = [(name, spent) for name, spent in seconds if name.startswith("plant.camera.")]
    rows.append({"name": "README demo, one process, cold: the camera's compile (CPU time)",
                 "value": sum(s for _, s in camera), "unit": "s", "goal": "",
                 "note": f"{len(camera)} functions of plant.camera; "
                         + ", ".join(f"{name.rsplit('.', 1)[-1]} {spent:.1f}" for name, spent in camera[:4])})
    for name, spent in seconds[:TOP_FUNCTIONS]:
        rows.append({"name": f"  compile {name}", "value": spent, "unit": "CPU s", "goal": "",
                     "note": f"{profile['count'][name]} signature(s), exclusive of the functions compiled inside it"})
    rest = seconds[TOP_FUNCTIONS:]
    if rest:
        rows.append({"name": f"  compile, the other {len(rest)} functions", "value": sum(s for _, s in rest),
                     "unit": "CPU s", "goal": "", "note": ", ".join(name.rsplit(".", 1)[-1] for name, _ in rest)})
    names = {"main": "the main process (the cold run waits for it)",
             "neurodrone-compile-ahead": "the helper beside it (models.loop.compile_ahead)"}
    for who, functions in sorted(as_run["per_process"].items(), key=lambda item: item[0] != "main"):
        biggest = sorted(functions.items(), key=lambda item: -item[1])[:3]
        rows.append({"name": f"README demo as run, cold: Numba compile in {names.get(who, who)} (CPU time)",
                     "value": sum(functions.values()), "unit": "CPU s", "goal": "",
                     "note": f"{len(functions)} functions; " + ", ".join(f"{n.rsplit('.', 1)[-1]} {v:.1f}"
                                                                        for n, v in biggest)
                             + f"; the run took {as_run['wall_s']:.1f} s"})
    rows.append({"name": "README demo: Brian2 Cython modules compiled", "value": float(len(profile["cython_modules"])),
                 "unit": "modules", "goal": "0 on the fast engine", "note": "files in the empty Brian2 cache after the run"})
    return rows


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] in ("--profile-child", "--profile-as-run"):
        _profile_child(sys.argv[2], sys.argv[3], as_run=sys.argv[1] == "--profile-as-run")
    else:
        from benchmarks.__main__ import format_table

        print(format_table(run(quick="--quick" in sys.argv)))
