"""Sweeps: closed-loop trials per minute on 1 and 2 Dask workers, and where the rest goes.

A small sweep of the spiking-vision loop (:data:`N_TRIALS` trials of :data:`TRIAL_S` s, disk
speeds 600-1200 °/s, one seed each) runs through :func:`models.loop.sweeps.run_sweep` on a local Dask
cluster of 1 and then 2 worker processes, on the compiled vision kernel
(``closed_loop_spec(..., engine="fast")``: runner ``models.engine.fast_vision:closed_loop_trial``), each
time into a fresh folder (so every trial runs) and in a fresh process (as a user starts a
sweep: imports, the warm-up of :func:`models.loop.sweeps.warm_up`, the cluster's start and the
workers' start included). Trials per minute = trials / wall time of the whole sweep.

The reference, measured in the same sitting: 2 workers started as before the warm-up existed
(spawned workers that import everything and load every kernel themselves, no warm-up). The
split of each sweep: the sum of its trials' own loop times, divided by the workers, against
the sweep's wall time; the rest is start-up (imports, warm-up, cluster) and hand-over.

The paper's own sweep, measured the same way (not in ``--quick``): ``python -m models.reproduce --only
tracking`` (Fig. 5's seven speeds on both paths, and the speeds beyond 1200 °/s until a path loses the
line) on 1 and then 2 workers, each into a fresh folder in a fresh process, the command's wall time;
and the same speed-up with the trials' loops held at the 1-worker sweep's (each sweep's wall time
less its loops over its workers, plus the 1-worker loops over 1 and 2): what the start-up, the end
and each trial's build allow, apart from how fast this machine ran the loops in that run.
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._child import REPO, child_env
from benchmarks._timing import spread

#: Trials per sweep [chosen: 6 trials split evenly over 1 or 2 workers, enough that the cluster's
#: start-up (a few seconds) does not hide the trials' own time]; quick: 2.
N_TRIALS = 6
#: Simulated time per trial (s) [paper: the tracking sweep's trials are 10 s long]; quick: 0.5 s. A
#: sweep's fixed part (Python and the imports, the warm-up, the cluster: 4-10 s here) is paid once,
#: the trials' loops are shared by the workers: with shorter trials the fixed part alone keeps 2
#: workers from 1.8x (Amdahl), whatever the workers do.
TRIAL_S = 10.0
#: The goal of 2 workers over 1 (the project's speed goal for sweeps).
SPEED_UP_GOAL = 1.8


def _specs(n_trials, trial_s):
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
    from models.loop.trials import closed_loop_spec

    specs = []
    for k in range(n_trials):
        speed = 600.0 + 600.0 * k / max(n_trials - 1, 1)
        config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=speed),
                                  duration_s=float(trial_s), seed=k)
        specs.append(closed_loop_spec("bench_sweep", config, window_s=float(trial_s) / 2, label=f"{speed:g} deg/s",
                                      engine="fast"))
    return specs


def measure(workers, n_trials=N_TRIALS, trial_s=TRIAL_S, previous_start=False):
    """A fresh sweep on ``workers`` Dask workers in this process: a dict of its parts (s).

    ``previous_start``: workers spawned, no warm-up (the start-up before :func:`models.loop.sweeps.warm_up`).
    Keys: ``imports`` (this module's imports of the project), ``warm_up`` (:func:`models.loop.sweeps.warm_up`),
    ``cluster`` (the local cluster's start), ``sweep`` (all of :func:`models.loop.sweeps.run_sweep`, the
    session's start included) and ``loops`` (each trial's own closed-loop wall time, from its summary).
    """
    start = time.perf_counter()
    import models.loop.sweeps as sweeps
    from models.engine import fast_vision  # noqa: F401  (what a sweep's process imports for its runner)

    parts = {"imports": time.perf_counter() - start}
    specs = _specs(n_trials, trial_s)
    session = sweeps.SweepSession(workers, warm_up_first=not previous_start,
                                  start_method="spawn" if previous_start else None)
    with tempfile.TemporaryDirectory() as out, session:
        begin = time.perf_counter()
        results = sweeps.run_sweep(specs, out, progress=False, session=session)
        parts["sweep"] = time.perf_counter() - begin
    parts.update(session.startup_s)
    parts["loops"] = [float(r["summary"]["wall_s"]) for r in results]
    return parts


def _measure_in_child(workers, n_trials, trial_s, previous_start=False):
    """(wall time from the process's start, :func:`measure`'s parts): ``measure`` in a fresh process."""
    code = ("import json, sys\nfrom benchmarks.sweeps import measure\nif __name__ == '__main__':\n"
            f"    print(json.dumps(measure({workers}, {n_trials}, {trial_s}, {previous_start})))\n")
    with tempfile.TemporaryDirectory() as folder:
        script = Path(folder) / "sweep_child.py"  # a file: Dask's spawned workers import the main module again
        script.write_text(code)
        start = time.perf_counter()
        done = subprocess.run([sys.executable, str(script)], env=child_env(), cwd=REPO, capture_output=True, text=True)
        wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the sweep failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
    return wall, json.loads(done.stdout.strip().splitlines()[-1])


_PAIR_CHILD = """
import json, os, sys, tempfile, time
from benchmarks.sweeps import _specs
from models.loop.trials import execute_trial
if __name__ == "__main__":
    trial_s, go = float(sys.argv[1]), sys.argv[2]
    with tempfile.TemporaryDirectory() as out:
        execute_trial(_specs(1, 0.05)[0].to_dict(), out)  # the kernels loaded before the timed trial
        ready = go + "." + str(os.getpid())
        open(ready, "w").close()
        while not os.path.exists(go):  # both children start their trial together
            time.sleep(0.005)
        result = execute_trial(_specs(1, trial_s)[0].to_dict(), out)
    print(json.dumps(result["summary"]["wall_s"]))
"""


def loop_beside_another(trial_s, copies):
    """Loop wall times (s) of ``copies`` identical spiking-vision trials run at once, each in a process
    of its own (no Dask): how much one trial slows down when another runs beside it on this machine."""
    with tempfile.TemporaryDirectory() as folder:
        script = Path(folder) / "pair_child.py"
        script.write_text(_PAIR_CHILD)
        go = Path(folder) / "go"
        children = [subprocess.Popen([sys.executable, str(script), str(trial_s), str(go)], cwd=REPO,
                                     env=child_env(), stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True) for _ in range(copies)]
        deadline = time.monotonic() + 300.0
        while len(list(Path(folder).glob("go.*"))) < copies and time.monotonic() < deadline:
            if any(child.poll() is not None for child in children):
                break
            time.sleep(0.01)
        go.touch()
        outs = [child.communicate(timeout=600)[0] for child in children]
    if any(child.returncode != 0 for child in children):
        raise RuntimeError("a trial of loop_beside_another failed")
    return [float(out.strip().splitlines()[-1]) for out in outs]


def _beside_row(trial_s):
    alone = min(loop_beside_another(trial_s, 1)[0] for _ in range(2))
    pair = loop_beside_another(trial_s, 2)
    slowdown = sum(pair) / len(pair) / alone
    return {"name": "sweep: one trial's loop beside another / alone", "value": slowdown, "unit": "x",
            "goal": "1 (two free cores)",
            "note": f"a {trial_s:g} s spiking-vision trial in a process of its own, alone (best of 2: {alone:.2f} s) and "
                    f"two at once ({', '.join(f'{p:.2f}' for p in pair)} s), no Dask; two workers can be at most "
                    f"{2 / slowdown:.2f}x one worker on this machine in this sitting, before any start-up; "
                    f"load average {os.getloadavg()[0]:.1f}"}


#: Sweeps per worker count in the tracking rows [chosen: 3, alternating 1 and 2 workers, the best
#: of each taken, as the timing helper does: on this shared machine consecutive runs of the same
#: sweep differ by 10-15 %, more than what the start-up's mends remove].
TRACKING_REPEATS = 3


def tracking_sweep_wall(workers):
    """``python -m models.reproduce --only tracking`` on ``workers`` workers: a dict of its wall
    time (s), its trials and the sum of their loops' wall times (s, each trial's ``wall_s``).

    A fresh process and a fresh output folder, so every trial runs; the kernels come from the cache
    (:func:`run` fills it first).
    """
    with tempfile.TemporaryDirectory() as out:
        command = [sys.executable, "-m", "models.reproduce", "--only", "tracking", "--workers", str(workers),
                   "--no-progress", "--out", out]
        start = time.perf_counter()
        done = subprocess.run(command, cwd=REPO, env=child_env(), capture_output=True, text=True)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            raise RuntimeError(f"the tracking sweep failed (exit {done.returncode}): {done.stderr.strip()[-500:]}")
        results = [json.loads(path.read_text()) for path in (Path(out) / "trials").rglob("*.json")]  # one per trial
    return {"wall": wall, "trials": len(results), "loops": sum(r["summary"]["wall_s"] for r in results)}


def _tracking_rows(repeats=TRACKING_REPEATS):
    from models.experiments.tracking import TRIAL_S as TRACKING_TRIAL_S

    runs = {1: [], 2: []}
    loads = []
    for _ in range(repeats):
        for workers in (1, 2):
            loads.append(os.getloadavg()[0])
            runs[workers].append(tracking_sweep_wall(workers))
    best = {workers: min(found, key=lambda run: run["wall"]) for workers, found in runs.items()}
    rows = []
    for workers in (1, 2):
        rows.append({"name": f"tracking sweep (models.reproduce --only tracking), {workers} worker"
                             f"{'s' if workers > 1 else ''}", "value": best[workers]["wall"], "unit": "s wall",
                     "goal": "", "note": f"best of {repeats} (all: {spread([r['wall'] for r in runs[workers]], unit='s')}), "
                                          f"{best[workers]['trials']} trials of {TRACKING_TRIAL_S:g} s (the speeds past 1200 °/s one step "
                                          f"at a time), a fresh process and folder each; the trials' loops "
                                          f"{best[workers]['loops']:.1f} s in all; {os.cpu_count()} cores, load average "
                                          f"{min(loads):.1f}-{max(loads):.1f}"})
    ratios = [one["wall"] / two["wall"] for one, two in zip(runs[1], runs[2])]
    loops_ratio = best[2]["loops"] / best[1]["loops"]
    rows.append({"name": "tracking sweep: speed-up of 2 workers over 1", "value": best[1]["wall"] / best[2]["wall"],
                 "unit": "x", "goal": f">= {SPEED_UP_GOAL:g} on 2 free cores",
                 "note": f"ratio of the two rows above (same sitting, the best of each); each alternating pair: "
                         f"{spread(ratios, digits=3)}; the same trials' loops took {loops_ratio:.2f}x as long on "
                         f"2 workers as on 1"})
    # what the workers do not share: each sweep's wall less its trials' loops spread over its workers
    alone = {workers: best[workers]["wall"] - best[workers]["loops"] / workers for workers in (1, 2)}
    loops_one = best[1]["loops"]
    rows.append({"name": "tracking sweep: speed-up of 2 workers over 1, the loops' speed held equal",
                 "value": best[1]["wall"] / (alone[2] + loops_one / 2), "unit": "x", "goal": "",
                 "note": f"the row above, had the trials' loops run as fast on 2 workers as on 1 (this machine's "
                         f"spread moves them by 5-15 % from run to run): each sweep's wall time less its loops over its "
                         f"workers is {alone[1]:.2f} s (1 worker) and {alone[2]:.2f} s (2 workers: the start-up, "
                         f"the end, each trial's build and metrics on its worker), and the 1-worker loops "
                         f"{loops_one:.1f} s"})
    return rows


def run(quick=False):
    """Measure; returns benchmark rows (see :mod:`benchmarks`)."""
    n_trials, trial_s = (2, 0.5) if quick else (N_TRIALS, TRIAL_S)
    rows, rates, one_worker, sweep_s = [], {}, None, {}
    _measure_in_child(1, 1, 0.05)  # every kernel in the cache before the first timed sweep
    cases = ((1, False), (2, False), (2, True))
    for workers, previous in cases:
        load = os.getloadavg()[0]
        wall, parts = _measure_in_child(workers, n_trials, trial_s, previous)
        rates[workers, previous] = n_trials / wall * 60.0
        sweep_s[workers, previous] = parts["sweep"]
        loops = sum(parts["loops"]) / workers
        if workers == 1:
            one_worker = (wall - loops, loops)  # the fixed part and the trials' loops of one worker
        rest = parts["sweep"] - parts["warm_up"] - parts["cluster"] - loops
        name = f"sweep: trials per minute, {workers} worker{'s' if workers > 1 else ''}"
        rows.append({
            "name": name + (" (reference: spawned workers, no warm-up)" if previous else ""),
            "value": rates[workers, previous], "unit": "trials/min", "goal": "reference" if previous else "",
            "note": f"{n_trials} spiking-vision trials of {trial_s:g} s on the compiled kernel, Dask local cluster; "
                    f"{wall:.1f} s from the process's start: Python and the imports "
                    f"{wall - parts['sweep']:.1f} s, the warm-up {parts['warm_up']:.1f} s, the cluster's start "
                    f"{parts['cluster']:.1f} s, the trials' loops "
                    f"{loops:.1f} s per worker ({min(parts['loops']):.1f}-{max(parts['loops']):.1f} s each), the "
                    f"rest (each trial's build and metrics, hand-over, idle workers) {rest:.1f} s; "
                    f"{os.cpu_count()} cores, load average {load:.1f}"})
    rows.append(_beside_row(trial_s))
    fixed, loops = one_worker
    rows.append({"name": "sweep: speed-up of 2 workers over 1", "value": rates[2, False] / rates[1, False], "unit": "x",
                 "goal": f">= {SPEED_UP_GOAL:g} on 2 free cores",
                 "note": f"ratio of the first two rows (same sitting); two free cores would give about "
                         f"{(fixed + loops) / (fixed + loops / 2):.2f}x with one worker's parts outside the loops ({fixed:.1f} s, taken as serial) "
                         f"and loops ({loops:.1f} s); the reference start-up gave "
                         f"{rates[2, True] / rates[1, False]:.2f}x, the warm-up and forked workers "
                         f"{rates[2, False] / rates[2, True]:.2f}x its 2-worker rate"})
    rows.append({"name": "sweep: speed-up of 2 workers over 1, run_sweep alone", "value": sweep_s[1, False] / sweep_s[2, False],
                 "unit": "x", "goal": "",
                 "note": f"the same two sweeps without the process's start and imports: run_sweep's wall time "
                         f"({sweep_s[1, False]:.1f} / {sweep_s[2, False]:.1f} s, the warm-up and the cluster's start "
                         f"included), what the workers share against what the process does before them"})
    if not quick:
        rows.extend(_tracking_rows())
    return rows


if __name__ == "__main__":
    import benchmarks.__main__ as table

    print(table.format_table(run(quick="--quick" in sys.argv)))
