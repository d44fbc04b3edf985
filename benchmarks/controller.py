"""Speed and accuracy of the adaptive spiking PD controller (Brian2, Cython runtime).

Rows: the time to build the network; its real-time factor (wall time per simulated second) alone
(the host only sets inputs) and in the closed loop with the plant (the adaptation experiment's
trial); the CPU PD loop's, for comparison; and the largest difference between the spiking
command and the CPU formula over a grid of the input codes, in output bins.
"""

import time

__all__ = ["run"]


def _open_loop_rtf(duration_s):
    import numpy as np

    from models.controller_snn import build_controller_network

    controller = build_controller_network()
    rng = np.random.default_rng(0)
    errors = rng.uniform(-1.5, 1.5, int(duration_s * 1000) + 1)
    tick = [0]

    def host():
        controller.command()
        controller.set_input(errors[tick[0] % len(errors)], 0.0)
        tick[0] += 1

    controller.add_host_operation(host)
    start = time.perf_counter()
    controller.run(duration_s)
    return (time.perf_counter() - start) / duration_s


def _grid_error_bins():
    from models.controller_cpu import CpuPD
    from models.controller_snn import ControllerParameters, build_controller_network

    p = ControllerParameters()
    controller = build_controller_network(record=False)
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


def run(quick=False):
    """Benchmark rows (see the module docstring)."""
    from models import adaptation
    from models.brian_setup import configure_brian
    from models.controller_snn import build_controller_network
    from plant.rig import PAPER_EXTRA_MASS_KG

    import brian2

    configure_brian()
    brian2.BrianLogger.suppress_name("unused_brian_object")  # the network built only to time the build
    duration = 3.0 if quick else 10.0
    rows = []
    start = time.perf_counter()
    build_controller_network()
    rows.append({"name": "controller_snn build", "value": time.perf_counter() - start, "unit": "s",
                 "goal": "<= 5", "note": "warm Cython cache; 361-neuron populations, ~330 k synapses"})
    rows.append({"name": "controller_snn open loop RTF", "value": _open_loop_rtf(duration), "unit": "wall s / sim s",
                 "goal": "<= 1", "note": f"{duration:g} s simulated, dt 0.25 ms, host sets inputs each 1 ms"})
    trace = adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration)
    rows.append({"name": "controller_snn closed loop RTF", "value": trace.wall_s / duration, "unit": "wall s / sim s",
                 "goal": "<= 2", "note": "with the plant and the encoder, as in python -m models.adaptation"})
    trace = adaptation.run_cpu_trial(PAPER_EXTRA_MASS_KG, (20.0,), duration)
    rows.append({"name": "controller_cpu closed loop RTF", "value": trace.wall_s / duration, "unit": "wall s / sim s",
                 "goal": "<= 0.2", "note": "run_pd_loop, same plant and encoder"})
    rows.append({"name": "controller_snn PD vs CPU formula, worst", "value": _grid_error_bins(), "unit": "output bins",
                 "goal": "<= 0.5", "note": "over a grid of the input codes, saturation aside (bin = 20.56 units of u)"})
    return rows


if __name__ == "__main__":
    import sys

    from benchmarks.__main__ import format_table

    print(format_table(run(quick="--quick" in sys.argv)))
