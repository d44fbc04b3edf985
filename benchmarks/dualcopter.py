"""Speed of the rig model and of the closed loop's own work.

The closed loops call the dual-copter every 1 ms (twice where the read-out latency splits the
millisecond) for 10 s of simulated time, so a step should cost a few µs (20 sub-steps of 50 µs
each, compiled). The speed goal gives the whole closed loop 100 µs per simulated ms; of that, the loop's
own work (Brian2's clock and network operation, the tick's Python, the plant, the records) should
take at most about 20 µs: measured here with instant stand-ins for the camera, the vision and the
controller, so that only that work is timed. CPU time (``time.process_time``), best of 3.

Command line: ``python -m benchmarks.dualcopter [--quick]`` prints the table.
"""

import sys
import time

import numpy as np

from models.loop.pd_loop import run_pd_loop
from plant.disk import ConstantSpeedDisk
from plant.dualcopter import DualCopter


def _time_steps(n_steps):
    drone = DualCopter(extra_mass_kg=0.125)
    start = time.process_time()
    for k in range(n_steps):
        drone.step(1000.0 if k % 200 < 100 else -1000.0)
    return (time.process_time() - start) / n_steps


def _time_split_steps_into(n_steps):
    """The closed loop's use: 50 µs then 950 µs, both into one buffer."""
    drone = DualCopter(extra_mass_kg=0.125)
    rolls = np.empty(21)
    start = time.process_time()
    for k in range(n_steps):
        u = 1000.0 if k % 200 < 100 else -1000.0
        pos = 1 + drone.step_into(u, 5e-5, rolls, 1)
        drone.step_into(u, 9.5e-4, rolls, pos)
    return (time.process_time() - start) / n_steps


class _NoEvents:
    """A camera that sees nothing, instantly."""

    def __init__(self):
        from plant.events import empty_events

        self.events = empty_events()

    def events_until(self, t_us, angle_deg):
        return self.events


class _FixedVision:
    """A vision path that always reads the same estimate, instantly."""

    def read(self, t_us):
        return (1.0, 2.0)

    def observe(self, events, t_end_us, seen_deg=None):
        pass

    def latencies(self):
        return {}


class _FixedController:
    def command(self, error_deg, rate_deg_s):
        return 10.0


def _loop_overhead_us_per_ms(duration_s):
    """CPU time of the closed loop's own work per simulated ms (µs): the snn path's latencies (the
    millisecond split at 50 µs), the disk spinning up to 1200 °/s, the project's rig and encoders,
    stand-ins for the rest, and a second 1 ms operation as the compiled vision engine adds."""
    import brian2 as b2

    from models.brian_setup import configure_brian
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, LoopParts, run_closed_loop
    from plant.encoders import Encoder

    configure_brian()
    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=1200.0), duration_s=duration_s)
    best = float("inf")
    for _ in range(3):
        engine = b2.Network(b2.NetworkOperation(lambda: None, dt=1 * b2.ms, when="end", name="engine_stand_in"))
        parts = LoopParts(drone=DualCopter(), disk=config.disk.build(), drone_encoder=Encoder(seed=1),
                          disk_encoder=Encoder(seed=2), camera=_NoEvents(), vision=_FixedVision(),
                          controller=_FixedController(), networks=[engine])
        start = time.process_time()
        run_closed_loop(config, parts=parts)
        best = min(best, time.process_time() - start)
    return best / (duration_s * 1000.0) * 1e6


def _encoder_path_cpu_s_per_s(duration_s):
    """CPU time per simulated second of the closed loop's encoder path (CPU PD, a set point)."""
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, run_closed_loop

    config = ClosedLoopConfig(path="encoder", disk=DiskSpec(kind="set_point", angle_deg=30.0),
                              duration_s=duration_s, extra_mass_kg=0.125)
    run_closed_loop(config.with_(duration_s=0.01))  # imports, first calls
    best = float("inf")
    for _ in range(3):
        start = time.process_time()
        run_closed_loop(config)
        best = min(best, time.process_time() - start)
    return best / duration_s


def run(quick=False):
    """Measure; returns benchmark rows (see :mod:`benchmarks`)."""
    n_steps = 2000 if quick else 20000
    DualCopter().step(0.0)  # load the compiled kernel before the clock starts
    per_step = min(_time_steps(n_steps) for _ in range(3))
    per_split = min(_time_split_steps_into(n_steps) for _ in range(3))
    duration = 2.0 if quick else 10.0
    start = time.perf_counter()
    run_pd_loop(ConstantSpeedDisk(1200.0), duration, measurement="encoder", measure_target=True)
    loop_wall = time.perf_counter() - start
    loop_duration = 1.0 if quick else 5.0
    overhead = _loop_overhead_us_per_ms(loop_duration)
    encoder_path = _encoder_path_cpu_s_per_s(0.5 if quick else 2.0)
    return [
        {"name": "dualcopter step (1 ms, 20 sub-steps)", "value": per_step * 1e6, "unit": "µs",
         "goal": "<= 50", "note": f"CPU time, best of 3 × {n_steps} steps (compiled kernel)"},
        {"name": "dualcopter step_into, 1 ms split at 50 µs", "value": per_split * 1e6, "unit": "µs",
         "goal": "<= 5", "note": "the closed loop's two calls per ms on the snn path, into one buffer"},
        {"name": "encoder PD loop, wall per simulated s", "value": loop_wall / duration, "unit": "s/s",
         "goal": "<= 0.1", "note": f"{duration:g} s at 1200 deg/s, both encoders at 20 kHz"},
        {"name": "closed loop's own work per simulated ms", "value": overhead, "unit": "µs",
         "goal": "<= 20",
         "note": f"{loop_duration:g} s, snn-path latencies, 1200 deg/s spin-up: Brian2's clock and the "
                 "network operation, the tick, the plant, the records; camera, vision, controller "
                 "stand-ins that take no time; CPU time, best of 3"},
        {"name": "closed loop, encoder path, CPU per simulated s", "value": encoder_path, "unit": "s/s",
         "goal": "<= 0.1",
         "note": "CPU PD on the drone's encoder at 20 kHz, 30 deg set point, 125 g; best of 3"},
    ]


if __name__ == "__main__":
    import benchmarks.__main__ as table

    print(table.format_table(run(quick="--quick" in sys.argv[1:])))
