"""Speed and memory of the closed-loop tracking trial: spiking vision at 1200 °/s, camera and plant.

The speed goal's trial: the paper's spiking vision path (:mod:`models.loop.closed_loop`, ``path="snn"``),
the disk at 1200 °/s, 10 s simulated, the event camera and the dual-copter included. It runs on
the compiled kernel (:mod:`models.engine.fast_vision`, Brian2 as the description) and, for comparison,
on the Brian2 Cython runtime (shorter, it is slower), each in its own process so that the peak
memory is that trial's alone (:func:`benchmarks._child.peak_rss_mib`: the maximum resident set of
the process, Python, NumPy, Brian2 and Numba included). A third process runs a short trial on both engines
and counts the differences: memory-layer spikes and 1 kHz trace samples (must be 0).

Rows: ``closed-loop RTF`` (wall time / simulated time of the run on the kernel), the same in CPU
time, peak memory, the Brian2 runtime's RTF and the speed-up (same sitting), where the time goes
(:data:`SPLIT_ROWS`: the camera, the vision kernel, its feed and read-out, the plant, the starvation
counters, the disk, the controller, the loop's own Python, the engine's operation, Brian2's run
loop and the stopwatches, adding up to the instrumented run's time), build time, and the mismatch
count; then the
rows this module had before: the CPU vision path's RTF at 800 °/s and, unless ``quick``, the
README's quick demo (``python -m models.reproduce --quick``) timed as a user runs it.

Command line: ``python -m benchmarks.closed_loop [--quick]`` prints the table.
"""

import argparse
import json
import os
import subprocess
import sys
import time

from benchmarks._child import REPO, child_env, peak_rss_mib, run_child
from benchmarks._timing import best_of

#: Disk speed of the trial (°/s) [chosen: the fastest disk of the project's speed goal].
SPEED_DEG_S = 1200.0
#: Simulated time on the kernel (s) [chosen: one 10 s tracking trial]; quick: 2 s.
DURATION_S = 10.0
#: Simulated time on the Brian2 runtime (s) [chosen: its RTF is steady after a second; 10 s would
#: take minutes on the shared machine]; quick: 0.5 s.
BRIAN2_DURATION_S = 2.0
#: Simulated time on the rig with every mechanism on (s) [chosen: its camera sees 3-4 times the
#: events and the rig's geometry is computed each ms: 4 s keep the four runs short]; quick: 1 s.
RIG_DURATION_S = 4.0
#: Simulated time of the spike-for-spike check (s) [chosen: 0.3 s is 6000 steps, about 80 k
#: events, every layer active].
CHECK_DURATION_S = 0.3

#: The rigs the trial runs on: ``"default"`` (the closed loop's defaults: every mechanism of
#: :data:`plant.disturbances.MECHANISMS` off) and ``"all_on"`` (the sensitivity study's row
#: :data:`models.experiments.sensitivity.ALL_ON_NOMINAL`: every rig mechanism on at its nominal
#: settings, the rig with the motion and events of a real one).
RIGS = ("default", "all_on")


def _config(duration_s, seed=0, spin_up_s=None, rig="default"):
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec

    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=SPEED_DEG_S,
                                                        spin_up_s=spin_up_s),
                              duration_s=float(duration_s), seed=int(seed))
    if rig == "default":
        return config
    if rig != "all_on":
        raise ValueError(f"benchmarks.closed_loop: rig must be one of {RIGS} (got {rig!r})")
    from models.experiments.mechanisms import apply_changes
    from models.experiments.sensitivity import ALL_ON_NOMINAL, study_rows

    (changes,) = [row[2] for row in study_rows() if row[0] == ALL_ON_NOMINAL]
    return apply_changes(config, changes)


class _Stopwatch:
    """Accumulated wall time and calls of one wrapped method, or of several (their sum; a call
    made inside another of the same stopwatch is not counted twice)."""

    def __init__(self):
        self.wall = 0.0
        self.calls = 0
        self._depth = 0
        self._undo = []

    def wrap(self, owner, name, self_only=False):
        """Time ``owner.name`` (an attribute of an object, a class or a module) until :meth:`unwrap`.

        ``self_only``: a method taking only ``self``, wrapped on its class (Brian2 refuses a
        ``network_operation`` whose function takes ``*args``).
        """
        function = getattr(owner, name, None)
        if function is None:  # (a method another version of the loop does not have)
            return
        watch = self

        def timed(*args, **kwargs):
            if watch._depth:
                return function(*args, **kwargs)
            watch._depth += 1
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                watch.wall += time.perf_counter() - start
                watch.calls += 1
                watch._depth -= 1

        wrapper = timed
        if self_only:
            def wrapper(obj):
                return timed(obj)
        namespace = getattr(owner, "__dict__", {})
        self._undo.append((owner, name, name in namespace, namespace.get(name)))
        setattr(owner, name, wrapper)

    def unwrap(self):
        """Put the wrapped attributes back."""
        for owner, name, had_own, previous in reversed(self._undo):
            if had_own:
                setattr(owner, name, previous)
            else:  # an object's method from its class
                delattr(owner, name)
        self._undo = []


def _stopwatch_cost_s(repeats=20000):
    """Wall time (s) one stopwatch adds to a call: a wrapped call of a function doing nothing
    less an unwrapped one (best of 3)."""
    class Probe:
        def nothing(self):
            return None

    probe = Probe()

    def calls():
        for _ in range(repeats):
            probe.nothing()

    plain, _ = best_of(3, calls)
    _Stopwatch().wrap(probe, "nothing")
    timed, _ = best_of(3, calls)
    return max(timed - plain, 0.0) / repeats


def _warm_up_camera(camera):
    """Load (or compile) the camera's Numba kernels on a throw-away camera of the same sensor."""
    import numpy as np

    from plant.camera import EventCamera

    spare = EventCamera(camera.params, seed=1)
    t_us = np.linspace(0.0, 2000.0, 21)
    spare.events_until(t_us, 1.2 * t_us / 1000.0)


#: Where the time of an instrumented run goes: the stopwatches of :func:`measure_trial`. The
#: parts called inside the loop's tick, then the tick itself and the engine's operation (whose
#: own shares are what is left of them once the parts inside are taken away).
TICK_PARTS = ("camera", "plant", "vision_feed", "vision_read", "counters", "disk_grid", "controller")
WATCHES = TICK_PARTS + ("kernel", "tick", "engine_operation", "rig_geometry")


def measure_trial(engine, duration_s, seed=0, instrument=True, rig="default"):
    """Run one trial in this process; returns its figures (a dict). ``engine``: "fast" or "brian2".

    With ``instrument`` the parts' methods, the loop's tick and the compiled engine's operation
    are wrapped in stopwatches (``share_s``: where the time goes, ``calls``: how often each was
    called, ``stopwatch_s``: the estimated cost of the stopwatches themselves); each costs about
    a microsecond per call, so the real-time factor of the goal comes from a run without them
    (:func:`measure_fast_trial`). ``rig``: one of :data:`RIGS`.
    """
    from models.brian_setup import configure_brian
    from models.engine.fast_vision import FastHoughNetwork, build_fast_parts
    from models.loop import runner, starvation
    from models.loop.closed_loop import build_parts, run_closed_loop

    configure_brian()
    config = _config(duration_s, seed, rig=rig)
    watches = {name: _Stopwatch() for name in WATCHES}
    if instrument:  # (on classes and modules: before the parts and the loop bind them)
        watches["engine_operation"].wrap(FastHoughNetwork, "_end_of_period", self_only=True)
        watches["tick"].wrap(runner._Loop, "tick", self_only=True)
        watches["tick"].wrap(runner._Loop, "_tick_on_grid", self_only=True)
        watches["disk_grid"].wrap(runner._DiskOnSubstepGrid, "window")
        watches["counters"].wrap(starvation, "count_events_per_step")
        watches["counters"].wrap(starvation.EventStepCounter, "add")
    cpu0, wall0 = time.process_time(), time.perf_counter()
    parts = build_fast_parts(config) if engine == "fast" else build_parts(config)
    if engine == "fast":  # compile the kernels before the clock starts (Numba's cache makes it quick)
        parts.vision.snn.warm_up()
    _warm_up_camera(parts.camera)
    build_s = time.perf_counter() - wall0
    if instrument:
        watches["camera"].wrap(parts.camera, "events_until")
        watches["plant"].wrap(parts.drone, "step")
        if hasattr(parts.drone, "step_into"):  # the loop steps the plant into its own buffer
            watches["plant"].wrap(parts.drone, "step_into")
        watches["vision_feed"].wrap(parts.vision, "observe")
        watches["vision_read"].wrap(parts.vision, "read")
        watches["controller"].wrap(parts.controller, "command")
        if hasattr(parts.camera, "mount_motion"):  # a camera on a misaligned or vibrating rig: its line
            watches["rig_geometry"].wrap(parts.camera.geometry, "horizon")
            watches["rig_geometry"].wrap(parts.camera, "mount_motion")
        if engine == "fast":
            watches["kernel"].wrap(parts.vision.snn.executor, "advance")
        for watch in watches.values():  # the warm-up's calls are not the run's
            watch.wall, watch.calls = 0.0, 0
    cpu1 = time.process_time()
    try:
        result = run_closed_loop(config, parts=parts)
    finally:
        for watch in watches.values():
            watch.unwrap()
    cpu_run = time.process_time() - cpu1
    figures = {
        "engine": engine, "rig": rig, "duration_s": float(duration_s), "wall_s": float(result.wall_s), "cpu_s": cpu_run,
        "build_s": build_s, "n_events": int(result.n_events),
        "peak_rss_mib": peak_rss_mib(),
        "share_s": {name: w.wall for name, w in watches.items()},
        "calls": {name: w.calls for name, w in watches.items()},
        "stopwatch_s": _stopwatch_cost_s() if instrument else 0.0,
        "load_average": os.getloadavg()[0], "total_cpu_s": time.process_time() - cpu0,
        "estimate_rmse_deg": float(result.latencies.get("estimate_rmse_deg", float("nan"))),
    }
    return figures


def split_of(figures):
    """Where the instrumented run's wall time went (s), by name; the shares add up to its wall time.

    ``loop``: the tick's own Python (records, the command queue, the calls' glue), ``engine``:
    the engine's operation outside the kernel, ``brian2``: Brian2's run (its clock, the calls of
    the two network operations, its start) — each less the stopwatches inside it, which are
    ``stopwatches``.
    """
    share, calls, cost = figures["share_s"], figures["calls"], figures["stopwatch_s"]
    inside_tick = sum(share[name] for name in TICK_PARTS)
    tick_calls_inside = sum(calls[name] for name in TICK_PARTS)
    split = {name: share[name] for name in TICK_PARTS + ("kernel", "rig_geometry")}
    # (the rig's horizon line is computed inside the camera's call)
    split["camera"] = share["camera"] - share["rig_geometry"] - calls["rig_geometry"] * cost
    split["loop"] = share["tick"] - inside_tick - tick_calls_inside * cost
    split["engine"] = share["engine_operation"] - share["kernel"] - calls["kernel"] * cost
    split["brian2"] = figures.get("instrumented_wall_s", figures["wall_s"]) - share["tick"] - share["engine_operation"]
    split["stopwatches"] = (tick_calls_inside + calls["kernel"] + calls["rig_geometry"]) * cost
    return split


#: Runs of the trial without stopwatches; the best is the RTF row [chosen: the machines these run
#: on are shared virtual machines whose speed drifts by up to 40 % within minutes; the best of
#: three is the least disturbed run, the spread is in the row's note].
PLAIN_RUNS = 3


def measure_fast_trial(duration_s, seed=0, runs=PLAIN_RUNS, rig="default"):
    """The trial on the compiled kernel in this process: once with stopwatches (where the time
    goes), then ``runs`` times without (the best: the real-time factor, CPU time and build time of
    the goal; all walls in ``plain_walls_s``)."""
    instrumented = measure_trial("fast", duration_s, seed, instrument=True, rig=rig)
    plains = [measure_trial("fast", duration_s, seed, instrument=False, rig=rig) for _ in range(int(runs))]
    plain = min(plains, key=lambda figures: figures["wall_s"])
    plain["plain_walls_s"] = [figures["wall_s"] for figures in plains]
    for key in ("share_s", "calls", "stopwatch_s"):
        plain[key] = instrumented[key]
    plain["instrumented_wall_s"] = instrumented["wall_s"]
    plain["peak_rss_mib"] = peak_rss_mib()
    return plain


def count_mismatches(duration_s=CHECK_DURATION_S, seed=0):
    """Differences between the engines on one short trial: memory spikes and 1 kHz trace samples."""
    import numpy as np

    from models.brian_setup import configure_brian
    from models.loop.closed_loop import build_parts, run_closed_loop
    from models.engine.fast_vision import build_fast_parts

    configure_brian()
    # the disk at full speed from t = 0 (no spin-up): the horizon sweeps the still drone's view at
    # once, so that every layer is busy from the first milliseconds of this short trial
    config = _config(duration_s, seed, spin_up_s=0.0)
    parts_b, parts_f = build_parts(config, record_spikes=True), build_fast_parts(config, record_spikes=True)
    result_b = run_closed_loop(config, parts=parts_b)
    result_f = run_closed_loop(config, parts=parts_f)
    index_b, step_b = (np.asarray(a) for a in parts_b.vision.snn.memory_spikes())
    index_f, step_f = (np.asarray(a) for a in parts_f.vision.snn.memory_spikes())
    spikes_b = set(zip(index_b.tolist(), step_b.tolist()))
    spikes_f = set(zip(index_f.tolist(), step_f.tolist()))
    spike_mismatches = len(spikes_b ^ spikes_f)
    trace_mismatches = 0
    for name in result_b.TRACE_NAMES:
        a, b = getattr(result_b, name), getattr(result_f, name)
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        trace_mismatches += int(np.count_nonzero(~same))
    return {"spikes": len(spikes_b), "spike_mismatches": spike_mismatches, "trace_mismatches": trace_mismatches,
            "n_events": int(result_b.n_events), "duration_s": float(duration_s)}


def _in_subprocess(*args, timeout=1800):
    """Run ``python -m benchmarks.closed_loop --child ARGS`` and return its JSON (last stdout line)."""
    return run_child("benchmarks.closed_loop", *args, timeout=timeout)


#: The split rows: (key of :func:`split_of`, row name, what it holds).
SPLIT_ROWS = (
    ("camera", "camera", "EventCamera.events_until: its compiled pass and its Python (trajectory checks, the "
                         "noise window, the kernel's 19 arguments)"),
    ("rig_geometry", "rig geometry", "a misaligned or vibrating rig's horizon line for the camera's samples "
                                     "(RigGeometry.horizon and the mount's motion, NumPy), once per ms; 0 on the "
                                     "default rig"),
    ("kernel", "vision kernel", "the compiled Hough network's 20 steps per ms (NetworkExecutor.advance)"),
    ("vision_feed", "feed", "SpikingVisionPath.observe: the events into the ring buffer (FastHoughNetwork.feed)"),
    ("vision_read", "read-out", "SpikingVisionPath.read: the 200-sample average, the rate, the Hough counters"),
    ("plant", "plant", "DualCopter.step_into (compiled sub-steps), 2 calls per ms (the command switches 50 us "
                       "into the ms)"),
    ("counters", "starvation counters", "the events per 50 us step, all and on the horizon (one compiled pass "
                                        "over the ms's events)"),
    ("disk_grid", "disk on the sub-step grid", "the disk's angles at the camera's samples, 250 ms per call, a "
                                               "window per ms"),
    ("controller", "controller", "the PD's command"),
    ("loop", "loop's own Python", "the tick's body around the calls above: records, the command queue, the "
                                  "plant's pieces, the calls themselves"),
    ("engine", "engine operation", "FastHoughNetwork's end-of-ms network_operation around the kernel"),
    ("brian2", "Brian2 run loop", "Network.run: its clock, the two network_operation calls per ms, its start "
                                  "(before_run)"),
    ("stopwatches", "stopwatches", "the cost of this run's stopwatches (calls x a measured wrapped no-op call); "
                                   "not in the plain runs"),
)


def split_rows(split, sim, instrumented_wall, calls, prefix="closed-loop"):
    """The rows of where the time goes (s per simulated s), from :func:`split_of`."""
    rows = []
    for key, name, note in SPLIT_ROWS:
        first = not rows
        if first:
            note += (f" (this row and the next {len(SPLIT_ROWS) - 1}: a run of the trial with a stopwatch around "
                     f"each part, {instrumented_wall / sim:.3f} s/s in all; they add up to it)")
        n = calls.get(key)
        if n:
            note += f"; {n} calls, {split[key] / n * 1e6:.1f} us each"
        rows.append({"name": f"{prefix} time: {name}", "value": split[key] / sim, "unit": "s/s", "goal": "",
                     "note": note})
    return rows


def rig_rows(fast):
    """The rows of the trial on the rig with every mechanism on (:data:`RIGS`): its RTF and split."""
    sim = fast["duration_s"]
    walls = fast.get("plain_walls_s", [fast["wall_s"]])
    instrumented_wall = fast.get("instrumented_wall_s", fast["wall_s"])
    prefix = "closed-loop, rig all on,"
    rows = [{"name": f"{prefix} RTF", "value": fast["wall_s"] / sim, "unit": "s/s", "goal": "<= 0.05",
             "note": f"the trial above ({sim:g} s) on the rig of the sensitivity study's 'all on at nominal' row "
                     f"(every mechanism of plant.disturbances on: imbalance, vibration, sensor noise, thrust noise, "
                     f"ripple, misalignment); best of {len(walls)} runs (all: "
                     f"{', '.join(f'{w / sim:.3f}' for w in walls)}); {fast['n_events'] / sim / 1e3:.0f} k events/s; "
                     f"CPU time {fast['cpu_s'] / sim:.3f} s/s; load average {fast['load_average']:.1f}"}]
    return rows + split_rows(split_of(fast), sim, instrumented_wall, fast.get("calls", {}), prefix=prefix)


def rows_from(fast, brian, check):
    """Benchmark rows from the figures of the three processes."""
    sim = fast["duration_s"]
    rtf = fast["wall_s"] / sim
    instrumented_wall = fast.get("instrumented_wall_s", fast["wall_s"])
    walls = fast.get("plain_walls_s", [fast["wall_s"]])
    split = split_of(fast)
    load = f"load average {fast['load_average']:.1f} on {os.cpu_count()} cores"
    rows = [
        {"name": "closed-loop RTF", "value": rtf, "unit": "s/s", "goal": "<= 0.05",
         "note": f"{sim:g} s at {SPEED_DEG_S:g} deg/s, spiking vision on the compiled kernel, camera and plant "
                 f"included, one process, no stopwatches, best of {len(walls)} runs (all: "
                 f"{', '.join(f'{w / sim:.3f}' for w in walls)}); {fast['n_events'] / sim / 1e3:.0f} k events/s; "
                 f"{load}; with the stopwatches of the rows below {instrumented_wall / sim:.3f}"},
        {"name": "closed-loop RTF (CPU time)", "value": fast["cpu_s"] / sim, "unit": "s/s", "goal": "<= 0.05",
         "note": "the same run's CPU time / simulated time (less sensitive to other processes)"},
        {"name": "closed-loop peak memory", "value": fast["peak_rss_mib"], "unit": "MiB", "goal": "< 1024",
         "note": "maximum resident set of the trial's process (Python, Brian2, Numba, the network, the traces)"},
        {"name": "closed-loop RTF, Brian2 runtime", "value": brian["wall_s"] / brian["duration_s"], "unit": "s/s",
         "goal": "reference",
         "note": f"the same trial on Brian2's Cython runtime, {brian['duration_s']:g} s simulated, same sitting; "
                 f"peak memory {brian['peak_rss_mib']:.0f} MiB"},
        {"name": "closed-loop speed-up over Brian2 runtime", "value": (brian["wall_s"] / brian["duration_s"]) / rtf,
         "unit": "x", "goal": ">= 1", "note": "ratio of the two RTFs above"},
    ] + split_rows(split, sim, instrumented_wall, fast.get("calls", {})) + [
        {"name": "closed-loop build time", "value": fast["build_s"], "unit": "s", "goal": "",
         "note": "rig, camera, Brian2 description of the network, kernel compile (from Numba's cache)"},
        {"name": "closed-loop fast vs Brian2 mismatches", "value": float(check["spike_mismatches"]
                                                                         + check["trace_mismatches"]),
         "unit": "count", "goal": "== 0",
         "note": f"{check['duration_s']:g} s trial (disk at full speed from t = 0, {check['n_events']} events) on "
                 f"both engines: memory-layer spikes differing "
                 f"({check['spike_mismatches']} of {check['spikes']}) + 1 kHz trace samples differing "
                 f"({check['trace_mismatches']})"},
    ]
    return rows


def _cpu_path_rtf(seconds):
    """RTF of the CPU vision path at 800 °/s from t = 0 (the quick demo's setting), after a warm-up."""
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, run_closed_loop

    def config(duration):
        return ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=800.0, spin_up_s=0.0), rate0_deg_s=800.0,
                                duration_s=duration, seed=0)

    run_closed_loop(config(0.05))
    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = run_closed_loop(config(seconds))
    return (time.perf_counter() - wall0) / seconds, (time.process_time() - cpu0) / seconds, result.n_events


def _demo_rows(quick):
    """The rows this module had before the speed work: the CPU path's RTF and the README's quick demo."""
    import tempfile

    seconds = 0.5 if quick else 2.0
    wall, cpu, n_events = _cpu_path_rtf(seconds)
    rows = [{"name": "closed loop, cpu path, RTF", "value": wall, "unit": "s/s", "goal": "<= 1 (real time)",
             "note": f"{seconds:g} s at 800 deg/s, {n_events} events; CPU time {cpu:.2f} s/s"}]
    if not quick:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "models.reproduce", "--quick", "--out", out,
                                   "--no-progress"], cwd=REPO, capture_output=True, text=True, timeout=1800,
                                  env=child_env())
            wall = time.perf_counter() - start
        note = "both paths, 3 s at 800 deg/s, Dask local cluster" if proc.returncode == 0 else \
            f"failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}"
        rows.append({"name": "quick demo (python -m models.reproduce --quick)", "value": wall, "unit": "s",
                     "goal": "<= 180", "note": note})
    return rows


def run(quick=False):
    """Measure; returns benchmark rows (see :mod:`benchmarks`)."""
    fast = _in_subprocess("fast", 2.0 if quick else DURATION_S)
    fast_rig = _in_subprocess("fast", 1.0 if quick else RIG_DURATION_S, "all_on")
    brian = _in_subprocess("brian2", 0.5 if quick else BRIAN2_DURATION_S)
    check = _in_subprocess("check", CHECK_DURATION_S)
    return rows_from(fast, brian, check) + rig_rows(fast_rig) + _demo_rows(quick)


def _child(argv):
    kind = argv[0]
    if kind == "check":
        figures = count_mismatches(float(argv[1]))
    else:
        rig = argv[2] if len(argv) > 2 else "default"
        figures = measure_fast_trial(float(argv[1]), rig=rig) if kind == "fast" else \
            measure_trial(kind, float(argv[1]), rig=rig)
    print(json.dumps(figures), flush=True)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        _child(argv[1:])
        return 0
    parser = argparse.ArgumentParser(prog="python -m benchmarks.closed_loop", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (less precise figures)")
    args = parser.parse_args(argv)
    import benchmarks.__main__ as table

    print(table.format_table(run(quick=args.quick)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
