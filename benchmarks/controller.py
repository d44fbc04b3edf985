"""Speed and accuracy of the adaptive spiking PD controller, on both engines in one sitting.

Rows, for the compiled kernel (:mod:`models.engine.fast_controller`, the default) and Brian2's Cython
runtime (the reference, measured in the same sitting): the time to build the network; its
real-time factor (wall time per simulated second) alone (the host only sets inputs) and in the
closed loop with the plant (the adaptation experiment's trial); the CPU PD loop's, for
comparison, and the CPU time of its loop with encoder feedback beside the same loop on the true
roll; the closed loop with the spiking vision and the spiking PD (goal RTF <= 0.1); Table I
in full (``python -m models.adaptation``, goal <= 60 s on 2 cores; not with ``--quick``); and the
largest difference between the spiking command and the CPU formula over a grid of the input
codes, in output bins.
"""

import os
import time

from benchmarks._timing import best_value, cpu_time, spread, wall_time

__all__ = ["run"]


def _open_loop_rtf(duration_s, engine="brian2"):
    import numpy as np

    from models.experiments.adaptation import build_controller

    controller = build_controller(engine=engine)
    rng = np.random.default_rng(0)
    errors = rng.uniform(-1.5, 1.5, int(duration_s * 1000) + 1)
    tick = [0]

    def host():
        controller.command()
        controller.set_input(errors[tick[0] % len(errors)], 0.0)
        tick[0] += 1

    controller.add_host_operation(host)
    return wall_time(lambda: controller.run(duration_s)) / duration_s


def _grid_error_bins(engine="fast"):
    from models.experiments.adaptation import build_controller
    from models.control.controller_cpu import CpuPD
    from models.control.controller_snn import ControllerParameters

    p = ControllerParameters()
    controller = build_controller(engine=engine, record=False)
    grid = [(e, r) for e in p.error_code.values[::12] for r in p.rate_code.values[::36]]
    answers = []
    tick = [0]

    def host():
        k = tick[0]
        if 1 <= k <= len(grid):
            # the command includes the feed-forward term B codes (the grid's large errors adapt it)
            answers.append((controller.command(), controller.feed_forward_now()))
        if k < len(grid):
            controller.set_input(*grid[k])
        tick[0] = k + 1

    controller.set_input(*grid[0])
    controller.add_host_operation(host)
    controller.run((len(grid) + 2) * 1e-3)
    cpu = CpuPD(p.kp, p.kd)
    worst = 0.0
    for (e, r), (u, ff), (_, ff_before) in zip(grid, answers, [(0.0, 0.0)] + answers[:-1]):
        if ff == ff_before and abs(p.kp * e + p.kd * r + ff) < p.u_max - p.bin_u:
            worst = max(worst, abs(u - cpu.command(e, r) - ff) / p.bin_u)
    return worst


def _closed_loop_rtf(duration_s, engine):
    """Wall time per simulated second of the spiking vision + spiking PD loop at 1200 °/s."""
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, build_parts, run_closed_loop
    from models.engine.fast_vision import build_fast_parts

    config = ClosedLoopConfig(path="snn", controller="snn_pd", duration_s=duration_s, seed=1,
                              disk=DiskSpec(kind="constant", speed_deg_s=1200.0))
    parts = build_fast_parts(config) if engine == "fast" else build_parts(config)
    return run_closed_loop(config, parts=parts).wall_s / duration_s


def _table_i():
    """Wall and CPU time (s) of ``python -m models.adaptation`` (Table I in full) in this process."""
    import tempfile

    from models.experiments.adaptation import run_experiment

    wall, cpu = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as out:
        run_experiment(out)
    return time.perf_counter() - wall, time.process_time() - cpu


def _pd_loop_cpu_s(measurement, duration_s=5.0):
    """CPU time (s) of ``duration_s`` of :func:`models.loop.pd_loop.run_pd_loop` (set points
    0°, +20°, −20°, with the paper's extra mass) measuring the roll by ``measurement``."""
    from models.control.controller_cpu import SetPoints
    from models.loop.pd_loop import run_pd_loop
    from plant.rig import PAPER_EXTRA_MASS_KG

    plan = SetPoints([0.0, 1.0, 2.5], [0.0, 20.0, -20.0])
    return cpu_time(lambda: run_pd_loop(plan, duration_s, extra_mass_kg=PAPER_EXTRA_MASS_KG, measurement=measurement))


def _engine_rows(name, measure, durations, repeats, goal, notes, warm_up_s=0.002, unit="wall s / sim s",
                 kernel="compiled kernel"):
    """The two rows of one measurement on both engines, in this sitting: Brian2's runtime (the
    reference, once, after a brief warm-up run: its Cython compile, minutes on a cold cache, is not
    its speed) and the compiled kernel (the best of ``repeats``, after a warm-up run).

    ``measure(duration_s, engine)`` returns the wall time per simulated second; ``durations`` and
    ``notes`` are (Brian2's, the kernel's).
    """
    (brian_duration, duration), (brian_note, fast_note) = durations, notes
    measure(warm_up_s, "brian2")
    brian = measure(brian_duration, "brian2")
    measure(warm_up_s, "fast")
    fast, values = best_value(repeats, lambda: measure(duration, "fast"))
    return [{"name": f"{name}, Brian2 runtime", "value": brian, "unit": unit, "goal": "reference",
             "note": f"{brian_duration:g} s simulated, {brian_note}"},
            {"name": f"{name} ({kernel})", "value": fast, "unit": unit, "goal": goal,
             "note": f"{duration:g} s simulated, {fast_note}, best of {repeats} ({spread(values)}); "
                     f"{brian / fast:.0f}x faster than the Brian2 runtime (same sitting)"}]


def run(quick=False):
    """Benchmark rows (see the module docstring)."""
    from models.experiments import adaptation
    from models.brian_setup import configure_brian
    from plant.rig import PAPER_EXTRA_MASS_KG

    import brian2

    configure_brian()
    brian2.BrianLogger.suppress_name("unused_brian_object")  # the network built only to time the build
    duration = 3.0 if quick else 10.0
    brian_duration = 1.0 if quick else 3.0
    repeats = 1 if quick else 3
    rows = []
    load = os.getloadavg()[0]
    # the reference first (its Cython cache warm after the first build), then the kernel
    brian_build = wall_time(lambda: adaptation.build_controller(engine="brian2"))
    adaptation.build_controller(engine="fast").run(0.002)  # the kernel loaded once
    fast_build, builds = best_value(repeats, lambda: wall_time(lambda: adaptation.build_controller(engine="fast")))
    rows.append({"name": "controller_snn build (compiled kernel)", "value": fast_build, "unit": "s", "goal": "<= 5",
                 "note": f"Brian2 description (NumPy target, nothing compiled) + compile_controller, best of "
                         f"{repeats} ({spread(builds)}); the Brian2 runtime's build {brian_build:.2f} s (Cython cache)"})

    def closed_loop(duration_s, engine):
        return adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration_s, engine=engine).wall_s / duration_s

    rows += _engine_rows("controller_snn open loop RTF", _open_loop_rtf, (brian_duration, duration), repeats, "<= 0.1",
                         ("dt 0.25 ms, host sets inputs each 1 ms, Cython", "the host sets inputs each 1 ms"))
    rows += _engine_rows("controller_snn closed loop RTF", closed_loop, (brian_duration, duration), repeats, "<= 0.1",
                         ("with the plant and the encoder, as in python -m models.adaptation --engine brian2",
                          "as python -m models.adaptation (the plant, the encoder feedback)"), warm_up_s=0.01)
    trace = adaptation.run_cpu_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration)
    rows.append({"name": "controller_cpu closed loop RTF", "value": trace.wall_s / duration, "unit": "wall s / sim s",
                 "goal": "<= 0.2", "note": "run_pd_loop, same plant and encoder"})
    _pd_loop_cpu_s("encoder", 0.1)
    encoder, encoders = best_value(3, lambda: _pd_loop_cpu_s("encoder"))
    true_roll, _ = best_value(3, lambda: _pd_loop_cpu_s("true"))
    rows.append({"name": "controller_cpu loop with encoder feedback, CPU per 5 s simulated", "value": encoder,
                 "unit": "CPU s", "goal": "<= 0.136",
                 "note": f"run_pd_loop through EncoderFeedbackPath (20 kHz readings, 10 ms slope), best of 3 "
                         f"({spread(encoders)}); the same loop on the true roll (no encoder), same sitting: "
                         f"{true_roll:.3f} s; goal: the dedicated loop the path replaced, 0.127-0.136 s on the "
                         "project's 2-core machine"})
    rows += _engine_rows("closed loop RTF, spiking vision + spiking PD", _closed_loop_rtf,
                         (0.3 if quick else 1.0, 1.0 if quick else 3.0), repeats, "<= 0.1",
                         ("at 1200 deg/s, camera and plant included, Cython",
                          "at 1200 deg/s, camera and plant included"),
                         unit="s/s", kernel="compiled kernels")
    if not quick:
        wall, cpu = _table_i()
        rows.append({"name": "Table I in full (python -m models.adaptation), wall", "value": wall, "unit": "s",
                     "goal": "<= 60 on 2 cores",
                     "note": f"4 trials of 70 s simulated (10 s lead-in + 6 x 10 s), compiled kernel; CPU time "
                             f"{cpu:.1f} s; load average at the start of this benchmark {load:.1f}"})
    rows.append({"name": "controller_snn PD vs CPU formula, worst", "value": _grid_error_bins(), "unit": "output bins",
                 "goal": "<= 0.5", "note": "over a grid of the input codes, saturation aside (bin = 20.56 units of u)"})
    return rows


if __name__ == "__main__":
    import sys

    from benchmarks.__main__ import format_table

    print(format_table(run(quick="--quick" in sys.argv)))
