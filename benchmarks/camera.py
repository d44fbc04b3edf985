"""Benchmark of the event camera: event rates and real-time factor.

The disk spins at constant speed in front of the still drone (default sensor, default thresholds,
noise and read-out limit on). For each speed the camera is run over the same trajectory (samples
every 1 ms): in 1 ms calls, as the closed loop asks, and in 100 ms calls (one-shot recording).
Reported: the event rate the scene produces (events per simulated second), the real-time factor
(time / simulated time, lower is faster) and the events generated per second, each in CPU time of
this process and in wall time. Each measurement is repeated and the fastest run is kept: on a shared
machine the wall time also counts the time other processes hold the cores, and CPU time is the
measure of the goal's "one core". Where the sensor model offers more than one refractory rule,
the rules other than the default are measured too (rows named after the rule).

Goals (the project's): a real-time factor of at most 0.1 at 1200 °/s on one core, and at least
10 M events per second (the sensor's own read-out rate).

The closed loop's calling pattern is measured too: 1 ms calls of 21 samples (the
plant's 50 µs sub-steps) while the drone follows the disk, so that the horizon moves slowly
relative to the camera (:func:`tracking_trajectory`); goal: the camera's share of the closed
loop at most 0.03 s per simulated second. The same pattern on a misaligned rig (the camera for a
horizon off the image centre, :mod:`plant.camera.kernel_line`) is measured beside it, with its
ratio to the coaxial camera.

Run: ``python -m benchmarks.camera [--quick]``.
"""

import argparse
import dataclasses
import time

import numpy as np

from plant.camera import CameraParameters, EventCamera, spinning_disk_angle_deg

__all__ = ["run", "tracking_trajectory"]

SPEEDS_DEG_S = (0.0, 300.0, 1200.0)
#: The closed loop's calls: samples per 1 ms call (the plant's 50 µs sub-steps and the call's start).
LOOP_SAMPLES_PER_CALL = 21
#: Seen horizon of the tracking trajectory [chosen: like the closed loop's 2 s trial at 1200 °/s,
#: whose camera gives 146 k events/s]: drift (°/s), wobble amplitude (°) and frequency (Hz), and
#: the sample jitter (°, standard deviation) of a drone following the disk.
TRACKING_DRIFT_DEG_S, TRACKING_WOBBLE_DEG, TRACKING_WOBBLE_HZ, TRACKING_JITTER_DEG = 80.0, 2.0, 1.5, 0.005
#: Repetitions of each measurement (the fastest is kept), full and quick runs.
REPEATS, REPEATS_QUICK = 3, 1


def _time_camera(params, speed_deg_s, duration_s, call_us, warm_up_s=0.05):
    """Run the camera over ``duration_s`` after a warm-up; return (events, wall s, cpu s)."""
    camera = EventCamera(params, seed=0)
    warm_t = np.arange(-int(warm_up_s * 1e6), 1, 1000)
    camera.events_until(warm_t, spinning_disk_angle_deg(speed_deg_s, warm_t))
    t_us = np.arange(0, int(duration_s * 1e6) + 1, 1000)
    angle = spinning_disk_angle_deg(speed_deg_s, t_us)
    step = call_us // 1000
    n_events = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for start in range(0, len(t_us) - 1, step):
        stop = min(start + step, len(t_us) - 1)
        n_events += len(camera.events_until(t_us[start:stop + 1], angle[start:stop + 1]))
    return n_events, time.perf_counter() - wall0, time.process_time() - cpu0


def tracking_trajectory(duration_s, seed=0):
    """Samples (µs) and seen horizon angles (°) of a drone following the disk, 20 per ms."""
    rng = np.random.default_rng(seed)
    per_call = LOOP_SAMPLES_PER_CALL - 1
    n = int(round(duration_s * 1000)) * per_call
    t_us = np.rint(np.linspace(0.0, duration_s * 1e6, n + 1))
    angle = (20.0 + TRACKING_DRIFT_DEG_S * t_us * 1e-6
             + TRACKING_WOBBLE_DEG * np.sin(2.0 * np.pi * TRACKING_WOBBLE_HZ * t_us * 1e-6)
             + rng.normal(0.0, TRACKING_JITTER_DEG, n + 1))
    return t_us, angle


#: The general line's offset in the misaligned variant of the tracking pattern [chosen: a disk axis
#: 2 mm off the roll axis seen from 0.3 m at 199 px: 1.3 px, once per turn at the 80 °/s drift].
TRACKING_OFFSET_PX = 1.3


def _time_tracking(params, duration_s, warm_up_s=0.05, general_line=False):
    """The closed loop's pattern over ``duration_s`` after ``warm_up_s``; return (events, wall s, cpu s).

    ``general_line``: the camera for a horizon off the image centre, the line's offset swinging by
    :data:`TRACKING_OFFSET_PX` once per turn of the drift (a misaligned rig)."""
    t_us, angle = tracking_trajectory(warm_up_s + duration_s)
    per_call = LOOP_SAMPLES_PER_CALL - 1
    offset = TRACKING_OFFSET_PX * np.sin(np.radians(TRACKING_DRIFT_DEG_S * t_us * 1e-6)) if general_line else None

    def call(camera, start):
        stop = start + per_call + 1
        if offset is None:
            return camera.events_until(t_us[start:stop], angle[start:stop])
        return camera.events_until(t_us[start:stop], angle[start:stop], offset[start:stop])

    call(EventCamera(params, seed=1, horizon_through_centre=not general_line), 0)   # load the kernels
    camera = EventCamera(params, seed=0, horizon_through_centre=not general_line)
    first = int(round(warm_up_s * 1000)) * per_call
    for start in range(0, first, per_call):
        call(camera, start)
    n_events = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for start in range(first, len(t_us) - 1, per_call):
        n_events += len(call(camera, start))
    return n_events, time.perf_counter() - wall0, time.process_time() - cpu0


def _tracking_rows(duration_s, repeats):
    """Rows of the closed loop's calling pattern (default sensor), coaxial and on a misaligned rig."""
    rows = _tracking_rows_of(duration_s, repeats, general_line=False)
    rows += _tracking_rows_of(duration_s, repeats, general_line=True)
    coaxial, general = rows[0]["value"], rows[2]["value"]
    rows.append({"name": "camera, closed-loop pattern, general line / coaxial (CPU)", "value": general / coaxial,
                 "unit": "ratio", "goal": "", "note": "the misaligned rig's camera against the coaxial one"})
    return rows


def _tracking_rows_of(duration_s, repeats, general_line):
    """The two rows (CPU, wall) of one variant of the closed loop's calling pattern."""
    runs = [_time_tracking(CameraParameters(), duration_s, general_line=general_line) for _ in range(repeats)]
    n_events, wall_s, cpu_s = runs[0][0], min(run[1] for run in runs), min(run[2] for run in runs)
    name = f"camera, closed-loop pattern (1 ms calls, {LOOP_SAMPLES_PER_CALL} samples), RTF"
    if general_line:
        name = f"camera, closed-loop pattern, general line (offset ±{TRACKING_OFFSET_PX:g} px), RTF"
    note = (f"drone following the disk: seen horizon drifting {TRACKING_DRIFT_DEG_S:g} deg/s, wobbling "
            f"{TRACKING_WOBBLE_DEG:g} deg at {TRACKING_WOBBLE_HZ:g} Hz, jitter {TRACKING_JITTER_DEG:g} deg; "
            f"{n_events / duration_s / 1e3:.0f} k events/s; {duration_s:g} s simulated, best of {repeats}")
    goal = "" if general_line else "<= 0.03"
    return [{"name": name, "value": cpu_s / duration_s, "unit": "cpu/sim", "goal": goal,
             "note": note + "; CPU time of this process"},
            {"name": name + " (wall)", "value": wall_s / duration_s, "unit": "wall/sim", "goal": goal,
             "note": note + "; counts other processes on a shared machine"}]


def _fastest(params, speed_deg_s, duration_s, call_us, repeats):
    """The best of ``repeats`` runs: (events, wall s, cpu s), each time the smallest."""
    runs = [_time_camera(params, speed_deg_s, duration_s, call_us) for _ in range(repeats)]
    return runs[0][0], min(run[1] for run in runs), min(run[2] for run in runs)


def _variants():
    """(label, parameters): the default sensor, then each other refractory rule it offers."""
    variants = [("", CameraParameters())]
    names = {field.name for field in dataclasses.fields(CameraParameters)}
    if "refractory_rule" in names:
        default_rule = CameraParameters().refractory_rule
        for rule in ("drop", "defer"):
            if rule != default_rule:
                variants.append((f" ({rule} rule)", CameraParameters(refractory_rule=rule)))
    return variants


def run(quick=False):
    """Measure the camera; return benchmark rows (name, value, unit, goal, note)."""
    duration_s = 0.2 if quick else 1.0
    repeats = REPEATS_QUICK if quick else REPEATS
    rows = []
    for label, params in _variants():
        for speed in SPEEDS_DEG_S:
            if label and speed == 0.0:
                continue
            for call_us, mode in ((1000, "1 ms calls"), (100_000, "100 ms calls")):
                if speed == 0.0 and call_us != 1000:
                    continue
                n_events, wall_s, cpu_s = _fastest(params, speed, duration_s, call_us, repeats)
                rate = n_events / duration_s
                note = f"{mode}, {duration_s:g} s simulated, best of {repeats}"
                name = f"camera {speed:g} deg/s{label}, {mode}"
                goal_rtf = "<= 0.1" if speed == 1200.0 else ""
                if call_us == 1000:
                    rows.append({"name": f"camera {speed:g} deg/s{label} event rate", "value": rate / 1e6,
                                 "unit": "M events/s", "goal": "0.1-2 (real DAVIS240C)" if speed else "noise only",
                                 "note": f"default thresholds; {n_events:,} events in {duration_s:g} s"})
                rows.append({"name": f"{name}: real-time factor (CPU)", "value": cpu_s / duration_s,
                             "unit": "cpu/sim", "goal": goal_rtf, "note": note + "; CPU time of this process"})
                rows.append({"name": f"{name}: real-time factor (wall)", "value": wall_s / duration_s,
                             "unit": "wall/sim", "goal": goal_rtf,
                             "note": note + "; counts other processes on a shared machine"})
                if speed:
                    goal_rate = ">= 10" if speed == 1200.0 else ""
                    rows.append({"name": f"{name}: events generated (CPU)", "value": n_events / cpu_s / 1e6,
                                 "unit": "M events/CPU s", "goal": goal_rate, "note": note})
                    rows.append({"name": f"{name}: events generated (wall)", "value": n_events / wall_s / 1e6,
                                 "unit": "M events/wall s", "goal": goal_rate, "note": note})
    rows.extend(_tracking_rows(duration_s, repeats))
    return rows


def _print_table(rows):
    print("| benchmark | value | unit | goal | note |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['name']} | {row['value']:.4g} | {row['unit']} | {row['goal']} | {row['note']} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m benchmarks.camera", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="0.2 s per measurement, run once (default: 1 s, best of 3)")
    _print_table(run(quick=parser.parse_args().quick))
