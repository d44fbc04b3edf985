"""Steps per second of the generic compiled engine against Brian2, on one plain Brian2 network.

The network is ``cuba_one_current`` of ``tests/brian2_networks.py`` (Brian2's CUBA example with
one synaptic time constant: 4000 leaky neurons with a decaying current, 2 % recurrent
connectivity, 320 k synapses, 5 ms refractory period), written as a Brian2 user writes it and
accepted by the Loihi checker. Rows: the engine's steps/s, Brian2's on its Cython target (the
project's default runtime; compiled once before the timing) and on its NumPy target, all in the
same sitting, and the ratios. Each timing is the best of ``repeats`` runs of the same length
from the same built network; the engine's first call (the Numba cache load) and Brian2's first
run (the Cython compile) are left out. The spikes of the timed runs are compared, as the tests
do, so that the row is about the same computation.
"""

import sys
import time
from pathlib import Path

__all__ = ["run"]

GOAL = "one compiled engine for any network the checker accepts (issue goal 2): faster than Brian2"


def _network():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import brian2_networks
    from loihi_constraints.cli import _run_builder

    return _run_builder(brian2_networks.cuba_one_current, "cuba_one_current", {})


def _brian2_steps_per_s(target, duration_s, repeats):
    import brian2 as b2
    import numpy as np

    from models.brian_setup import configure_brian

    previous = b2.prefs.codegen.target
    configure_brian(target)
    try:
        b2.seed(1)
        network, namespace = _network()
        monitor = b2.SpikeMonitor(next(o for o in network.objects if isinstance(o, b2.NeuronGroup)))
        network.add(monitor)
        network.store("start")
        network.run(1 * b2.ms, namespace=namespace)  # compiles (Cython) and warms the caches
        best = float("inf")
        for _ in range(repeats):
            network.restore("start")
            start = time.perf_counter()
            network.run(duration_s * b2.second, namespace=namespace)
            best = min(best, time.perf_counter() - start)
        spikes = (np.asarray(monitor.i[:]), np.asarray(monitor.t[:] / b2.second))
    finally:
        b2.prefs.codegen.target = previous
    return duration_s / b2.defaultclock.dt_ / best, spikes


def _engine_steps_per_s(duration_s, repeats):
    import brian2 as b2

    from models.brian_setup import configure_brian
    from models.engine.generic import compile_network

    configure_brian("numpy")
    b2.seed(1)
    network, namespace = _network()
    start = time.perf_counter()
    engines = [compile_network(network, namespace=namespace) for _ in range(repeats + 1)]
    compile_s = (time.perf_counter() - start) / len(engines)
    engines[0].run(1e-3)  # the Numba cache load
    best, spikes = float("inf"), None
    for engine in engines[1:]:
        start = time.perf_counter()
        out = engine.run(duration_s)
        best = min(best, time.perf_counter() - start)
        spikes = out[engine.group_names[0]]
    return duration_s / engines[0].dt_s / best, compile_s, spikes


def _same(a, b, dt_s):
    import numpy as np

    return a[0].size == b[0].size and np.array_equal(a[0], b[0]) and np.array_equal(
        np.round(a[1] / dt_s), np.round(b[1] / dt_s))


def run(quick=False):
    duration_s = 0.1 if quick else 0.5
    repeats = 2 if quick else 3
    engine, compile_s, ours = _engine_steps_per_s(duration_s, repeats)
    cython, theirs = _brian2_steps_per_s("cython", duration_s, repeats)
    numpy_rate, theirs_numpy = _brian2_steps_per_s("numpy", duration_s, 1)
    same = _same(ours, theirs_numpy, 1e-4)
    cython_same = _same(theirs, theirs_numpy, 1e-4)
    note = (f"cuba_one_current (4000 LIF + current, 320 k synapses), {duration_s:g} s = {int(duration_s * 1e4)} steps, "
            f"best of {repeats}; spikes {'equal to' if same else 'DIFFERENT from'} Brian2 NumPy's ({ours[0].size} "
            f"spikes)")
    return [
        {"name": "generic engine, plain Brian2 network", "value": engine, "unit": "steps/s", "goal": GOAL,
         "note": note + f"; compile_network {compile_s:.2f} s"},
        {"name": "Brian2 Cython, same network", "value": cython, "unit": "steps/s", "goal": "reference",
         "note": "same sitting, compiled before the timing; its spikes "
                 + ("equal NumPy's" if cython_same else f"differ from NumPy's ({theirs[0].size} vs "
                                                          f"{theirs_numpy[0].size}: C arithmetic of the exact integrator)")},
        {"name": "Brian2 NumPy, same network", "value": numpy_rate, "unit": "steps/s", "goal": "reference",
         "note": "same sitting, one run"},
        {"name": "generic engine / Brian2 Cython", "value": engine / cython, "unit": "×", "goal": "> 1",
         "note": "steps/s ratio"},
        {"name": "generic engine / Brian2 NumPy", "value": engine / numpy_rate, "unit": "×", "goal": "> 1",
         "note": "steps/s ratio"},
    ]


if __name__ == "__main__":
    import argparse

    from benchmarks.__main__ import format_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="0.1 s runs instead of 0.5 s")
    print(format_table(run(quick=parser.parse_args().quick)))
