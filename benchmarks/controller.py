"""Speed and accuracy of the adaptive spiking PD controller, on both engines in one sitting.

Rows, for the compiled kernel (:mod:`models.engine.fast_controller`, the default) and Brian2's Cython
runtime (the reference, measured in the same sitting): the time to build the network; its
real-time factor (wall time per simulated second) alone (the host only sets inputs) and in the
closed loop with the plant (the adaptation experiment's trial); the CPU PD loop's, for
comparison; the closed loop with the spiking vision and the spiking PD (goal RTF <= 0.1); Table I
in full (``python -m models.adaptation``, goal <= 60 s on 2 cores; not with ``--quick``); and the
largest difference between the spiking command and the CPU formula over a grid of the input
codes, in output bins.
"""

import os
import time

from benchmarks._timing import best_value, spread, wall_time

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
    # each Brian2 reference runs once briefly first: its Cython compile (minutes on a cold cache) is
    # not its speed
    _open_loop_rtf(0.002, "brian2")
    brian_open = _open_loop_rtf(brian_duration, "brian2")
    fast_open, opens = best_value(repeats, lambda: _open_loop_rtf(duration, "fast"))
    rows.append({"name": "controller_snn open loop RTF, Brian2 runtime", "value": brian_open,
                 "unit": "wall s / sim s", "goal": "reference",
                 "note": f"{brian_duration:g} s simulated, dt 0.25 ms, host sets inputs each 1 ms, Cython"})
    rows.append({"name": "controller_snn open loop RTF (compiled kernel)", "value": fast_open,
                 "unit": "wall s / sim s", "goal": "<= 0.1",
                 "note": f"{duration:g} s simulated, best of {repeats} ({spread(opens)}); "
                         f"{brian_open / fast_open:.0f}x faster than the Brian2 runtime (same sitting)"})
    adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), 0.01, engine="brian2")
    brian_closed = adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), brian_duration, engine="brian2").wall_s
    adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), 0.01, engine="fast")
    fast_closed, closed = best_value(repeats, lambda: adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration,
                                                                           engine="fast").wall_s / duration)
    rows.append({"name": "controller_snn closed loop RTF, Brian2 runtime", "value": brian_closed / brian_duration,
                 "unit": "wall s / sim s", "goal": "reference",
                 "note": "with the plant and the encoder, as in python -m models.adaptation --engine brian2"})
    rows.append({"name": "controller_snn closed loop RTF (compiled kernel)", "value": fast_closed,
                 "unit": "wall s / sim s", "goal": "<= 0.1",
                 "note": f"as python -m models.adaptation; best of {repeats} ({spread(closed)}); "
                         f"{brian_closed / brian_duration / fast_closed:.0f}x faster than the Brian2 runtime"})
    trace = adaptation.run_cpu_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration)
    rows.append({"name": "controller_cpu closed loop RTF", "value": trace.wall_s / duration, "unit": "wall s / sim s",
                 "goal": "<= 0.2", "note": "run_pd_loop, same plant and encoder"})
    loop_duration = 1.0 if quick else 3.0
    _closed_loop_rtf(0.002, "brian2")
    brian_loop = _closed_loop_rtf(0.3 if quick else 1.0, "brian2")
    _closed_loop_rtf(0.002, "fast")
    fast_loop, loops = best_value(repeats, lambda: _closed_loop_rtf(loop_duration, "fast"))
    rows.append({"name": "closed loop RTF, spiking vision + spiking PD, Brian2 runtime", "value": brian_loop,
                 "unit": "s/s", "goal": "reference",
                 "note": f"{0.3 if quick else 1.0:g} s at 1200 deg/s, camera and plant included, Cython"})
    rows.append({"name": "closed loop RTF, spiking vision + spiking PD (compiled kernels)", "value": fast_loop,
                 "unit": "s/s", "goal": "<= 0.1",
                 "note": f"{loop_duration:g} s at 1200 deg/s, camera and plant included, best of {repeats} "
                         f"({spread(loops)}); {brian_loop / fast_loop:.0f}x faster than the Brian2 runtime"})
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
