"""Steps per second of the generic compiled engine against Brian2, on a plain network and the vision network.

The plain network is ``cuba_one_current`` of ``tests/brian2_networks.py`` (Brian2's CUBA example
with one synaptic time constant: 4000 leaky neurons with a decaying current, 2 % recurrent
connectivity, 320 k synapses, 5 ms refractory period), written as a Brian2 user writes it and
accepted by the Loihi checker. Rows: the engine's steps/s, Brian2's on its Cython target (the
project's default runtime; compiled once before the timing) and on its NumPy target, all in the
same sitting, and the ratios. Each timing is the best of ``repeats`` runs of the same length
from the same built network; the engine's first call (the Numba cache load) and Brian2's first
run (the Cython compile) are left out. The spikes of the timed runs are compared with Brian2's
NumPy target's, which the engine reproduces operation for operation (the tests); Brian2's Cython
target computes the exact integrator's expressions in C with its own compiler flags, and on this
network its spikes part from NumPy's after a few hundred steps (the note says whether they did).

Then the vision network open loop on camera events: the generic engine (the input layer's spikes
and event counts recorded from the Brian2 run given as its input), the network's own compiled
kernel (:mod:`models.engine.fast_vision`, which also queues the events and computes the 1 kHz
average) and Brian2's NumPy target, in the same sitting; and the adaptive spiking PD controller
open loop the same way (its own kernel: :mod:`models.engine.fast_controller`).
"""

import sys

from benchmarks._child import REPO
from benchmarks._timing import best_value, timed, wall_time

__all__ = ["run"]

GOAL = "one compiled engine for any network the checker accepts, faster than Brian2"


def _network():
    sys.path.insert(0, str(REPO / "tests"))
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

        def timed_run():
            network.restore("start")
            return wall_time(lambda: network.run(duration_s * b2.second, namespace=namespace))

        best, _ = best_value(repeats, timed_run)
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
    compile_all_s, engines = timed(lambda: [compile_network(network, namespace=namespace) for _ in range(repeats + 1)])
    compile_s = compile_all_s / len(engines)
    engines[0].run(1e-3)  # the Numba cache load
    runs = [timed(lambda engine=engine: engine.run(duration_s)) for engine in engines[1:]]
    best = min(seconds for seconds, _ in runs)
    spikes = runs[-1][1][engines[-1].group_names[0]]
    return duration_s / engines[0].dt_s / best, compile_s, spikes


def _vision_rows(duration_s):
    """The vision network open loop: the generic engine, the network's own kernel, Brian2 NumPy."""
    import brian2 as b2
    import numpy as np

    from models.brian_setup import configure_brian
    from models.engine.fast_vision import estimate_angles_fast
    from models.engine.generic import compile_network
    from models.vision.hough_snn import SpikingHoughNetwork, estimate_angles_snn

    sys.path.insert(0, str(REPO / "tests"))
    from horizon_events import constant_speed, rotating_horizon_events

    configure_brian("numpy")
    width, height = 240, 180
    events, _, _ = rotating_horizon_events(constant_speed(1200.0, 10.0), duration_s, width, height,
                                           noise_rate_hz=20e3, seed=1)
    snn = SpikingHoughNetwork(width, height)
    engine = compile_network(snn.network)
    spare = compile_network(SpikingHoughNetwork(width, height).network)
    monitors = {name: b2.SpikeMonitor(next(o for o in snn.network.objects if o.name == name),
                                      variables=["event_count"] if name == "hough_input" else [],
                                      name=f"bench_{name}") for name in engine.group_names}
    snn.network.add(*monitors.values())
    snn.network.store("initial")
    brian_s = wall_time(lambda: estimate_angles_snn(events, width, height, network=snn))
    steps = int(round(float(snn.network.t / b2.second) / engine.dt_s))
    m = monitors["hough_input"]
    inputs = {"hough_input": (np.asarray(m.i[:]), np.asarray(m.t[:] / b2.second),
                              {"event_count": np.asarray(m.event_count[:])})}
    spare.run(1e-3, inputs=inputs)  # the Numba cache load
    generic_s, out = timed(lambda: engine.run(steps * engine.dt_s, inputs=inputs))
    same = all(_same(out[name], (np.asarray(monitors[name].i[:]), np.asarray(monitors[name].t[:] / b2.second)),
                     engine.dt_s) for name in engine.group_names)
    estimate_angles_fast(events[:100], width, height)  # its cache load
    kernel_s = wall_time(lambda: estimate_angles_fast(events, width, height))
    note = (f"vision network (ruler), open loop, {steps} steps of a 1200 °/s horizon + 20 k noise events/s; "
            f"spikes of every layer {'equal to' if same else 'DIFFERENT from'} Brian2 NumPy's; generic: the input "
            "layer's recorded spikes given, the fast kernel: the events fed")
    return [
        {"name": "generic engine, vision network", "value": steps / generic_s, "unit": "steps/s", "goal": GOAL,
         "note": note},
        {"name": "fast_vision kernel, vision network", "value": steps / kernel_s, "unit": "steps/s",
         "goal": "reference", "note": "the network's own kernel, same sitting (its feed included)"},
        {"name": "Brian2 NumPy, vision network", "value": steps / brian_s, "unit": "steps/s", "goal": "reference",
         "note": "same sitting (its feed included)"},
        {"name": "generic engine / fast_vision kernel", "value": kernel_s / generic_s, "unit": "×",
         "goal": "", "note": "what the generality costs"},
    ]


def _controller_rows(duration_s):
    """The adaptive spiking PD controller open loop: generic engine, its own kernel, Brian2 NumPy."""
    import brian2 as b2
    import numpy as np

    from models.brian_setup import configure_brian
    from models.control.controller_snn import SpikingPDController
    from models.engine.fast_controller import build_fast_controller
    from models.engine.generic import compile_network

    configure_brian("numpy")
    rng = np.random.default_rng(0)
    errors, rates = rng.uniform(-0.5, 0.5, 1000), rng.uniform(-3.0, 3.0, 1000)

    def host_of(controller):
        tick = [0]

        def host():
            controller.set_input(errors[tick[0] % 1000], rates[tick[0] % 1000])
            tick[0] += 1

        return host

    brian = SpikingPDController(adaptive=True, record=False)
    brian.add_host_operation(host_of(brian))
    engine = compile_network(brian.network, host_groups=("ctrl_error", "ctrl_rate"))
    monitors = {name: b2.SpikeMonitor(next(o for o in brian.network.objects if o.name == name), name=f"bench_{name}")
                for name in engine.group_names}
    brian.network.add(*monitors.values())
    brian_s = wall_time(lambda: brian.run(duration_s))
    inputs = {name: (np.asarray(monitors[name].i[:]), np.asarray(monitors[name].t[:] / b2.second))
              for name in engine.input_names}
    generic_s, out = timed(lambda: engine.run(duration_s, inputs=inputs))
    same = all(_same(out[name], (np.asarray(monitors[name].i[:]), np.asarray(monitors[name].t[:] / b2.second)),
                     engine.dt_s) for name in engine.group_names) and all(
        np.array_equal(engine.state(syn.name, "w"), np.asarray(syn.w[:]))
        for syn in (brian.synapses["ff_plus_b"], brian.synapses["ff_minus_b"]))
    warm = build_fast_controller(record=False)
    warm.add_host_operation(host_of(warm))
    warm.run(0.01)  # its cache load
    fast = build_fast_controller(record=False)
    fast.add_host_operation(host_of(fast))
    kernel_s = wall_time(lambda: fast.run(duration_s))
    steps = int(round(duration_s / engine.dt_s))
    note = (f"adaptive spiking PD controller, open loop, {steps} steps, random inputs every command period; spikes "
            f"of every group and the plastic weights {'equal to' if same else 'DIFFERENT from'} Brian2 NumPy's; "
            "generic: the input groups' recorded spikes given")
    return [
        {"name": "generic engine, spiking PD controller", "value": steps / generic_s, "unit": "steps/s",
         "goal": GOAL, "note": note},
        {"name": "fast_controller kernel, spiking PD controller", "value": steps / kernel_s, "unit": "steps/s",
         "goal": "reference", "note": "the network's own kernel, same sitting (its host calls included; its "
                                      "spikes are compared with Brian2's by tests/test_fast_controller.py, not here)"},
        {"name": "Brian2 NumPy, spiking PD controller", "value": steps / brian_s, "unit": "steps/s",
         "goal": "reference", "note": "same sitting (its host calls included)"},
    ]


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
                 + ("equal NumPy's" if cython_same else
                    f"differ from NumPy's ({theirs[0].size} vs {theirs_numpy[0].size}: C arithmetic of the exact "
                    "integrator)")},
        {"name": "Brian2 NumPy, same network", "value": numpy_rate, "unit": "steps/s", "goal": "reference",
         "note": "same sitting, one run"},
        {"name": "generic engine / Brian2 Cython", "value": engine / cython, "unit": "×", "goal": "> 1",
         "note": "steps/s ratio"},
        {"name": "generic engine / Brian2 NumPy", "value": engine / numpy_rate, "unit": "×", "goal": "> 1",
         "note": "steps/s ratio"},
    ] + _vision_rows(0.05 if quick else 0.2) + _controller_rows(0.05 if quick else 0.2)


if __name__ == "__main__":
    import argparse

    from benchmarks.__main__ import format_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="0.1 s runs instead of 0.5 s")
    print(format_table(run(quick=parser.parse_args().quick)))
