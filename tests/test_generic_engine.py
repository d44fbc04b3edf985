"""The generic compiled engine (models.engine.generic) against Brian2, spike for spike.

Every network runs twice from the same state: on Brian2's NumPy target (the reference) and on the
engine, with the same input: the spikes of the input groups as Brian2 produced them (recorded by
a SpikeMonitor, with their payload where the synapses read one), and a PoissonInput's draws
reproduced by a twin of it on a counter group run with the same seed. Every spike (neuron, step)
of every group must be equal. The networks: the plain Brian2 networks of tests/brian2_networks.py
that the checker accepts (the others must be refused, naming the object and the term), 24 seeded
random LIF networks of the checker's kind, the project's vision network (open loop, three
clean-up / decay variants) and the spiking PD controller (with and without its plasticity:
spikes and weights).
"""

import brian2 as b2
import numpy as np
import pytest

import brian2_networks
from horizon_events import constant_speed, rotating_horizon_events
from loihi_constraints.cli import _run_builder
from loihi_constraints.compartment import LOIHI_SCHEDULE, lif_group, lif_synapses
from models.engine.generic import GenericEngineError, compile_network


@pytest.fixture(scope="module", autouse=True)
def numpy_target(numpy_brian_target):
    """Brian2's NumPy target (conftest.py): the reference runs uncompiled."""


def _group(network, name):
    return next(obj for obj in network.objects if obj.name == name)


def poisson_input_counts(poisson_input, n_steps, seed):
    """Per step and target neuron, how many of the PoissonInput's sources fire, as Brian2 draws
    them with ``seed`` (a twin PoissonInput onto a counter ``c``, the only draw of its network)."""
    target = poisson_input.group
    twin = b2.NeuronGroup(len(target), "c : 1", dt=target.clock.dt, name="generic_test_counter")
    feed = b2.PoissonInput(twin, "c", N=poisson_input.N, rate=poisson_input.rate, weight=1.0)
    monitor = b2.StateMonitor(twin, "c", record=True, when="end", dt=target.clock.dt)
    b2.seed(seed)
    b2.Network(twin, feed, monitor).run(n_steps * target.clock.dt)
    c = np.asarray(monitor.c[:]).T  # steps × neurons, after each step's addition
    return np.diff(np.vstack([np.zeros((1, c.shape[1])), c]), axis=0)


def run_both(network, duration_s, namespace=None, host_groups=(), payload=None, seed=11):
    """Spikes {group: (index, step)} of Brian2 and of the engine, and the engine."""
    engine = compile_network(network, namespace=namespace, host_groups=host_groups)
    payload = payload or {}
    monitors = {name: b2.SpikeMonitor(_group(network, name), variables=payload.get(name, []),
                                      name=f"generic_test_{name}") for name in engine.group_names}
    network.add(*monitors.values())
    n_steps = int(round(duration_s / engine.dt_s))
    counts = {obj.name: poisson_input_counts(obj, n_steps, seed) for obj in network.objects
              if isinstance(obj, b2.PoissonInput)}
    b2.seed(seed)
    network.run(duration_s * b2.second, namespace=namespace or {})
    inputs = {}
    for name in engine.input_names:
        m = monitors[name]
        extra = {v: np.asarray(getattr(m, v)[:]) for v in payload.get(name, [])}
        inputs[name] = (np.asarray(m.i[:]), np.asarray(m.t[:] / b2.second), extra)
    spikes = engine.run(duration_s, inputs=inputs, poisson_counts=counts)
    brian = {name: (np.asarray(m.i[:], dtype=np.int64), np.round(np.asarray(m.t[:] / b2.second) / engine.dt_s)
                    .astype(np.int64)) for name, m in monitors.items()}
    ours = {name: (i, np.round(t / engine.dt_s).astype(np.int64)) for name, (i, t) in spikes.items()}
    assert_same_state(network, engine)
    return brian, ours, engine


def assert_same_state(network, engine):
    """Every variable the engine computes ends equal to Brian2's, bit for bit."""
    for key in sorted(engine.written):
        owner, variable = key.split(".", 1)
        if owner in engine.input_names:
            continue  # an input's payload: set by the input, read only at its spikes
        reference = np.asarray(_group(network, owner).variables[variable].get_value(), dtype=np.float64)
        np.testing.assert_array_equal(engine.state(owner, variable), reference, err_msg=key)


def assert_same_spikes(brian, ours):
    assert set(brian) == set(ours)
    for name in brian:
        np.testing.assert_array_equal(ours[name][1], brian[name][1], err_msg=f"{name}: spike steps")
        np.testing.assert_array_equal(ours[name][0], brian[name][0], err_msg=f"{name}: spike indices")


def computed_spikes(brian, engine):
    """Spikes of the groups the engine computes (not its inputs)."""
    return sum(brian[name][0].size for name in brian if name not in engine.input_names)


ACCEPTED = {"poisson_leaky": ({}, 0.2), "cuba_one_current": ({}, 0.05), "shifted_rest_with_drive": ({}, 0.1),
            "many_leaky": ({"n": 4096}, 0.06), "poisson_input_magic": ({}, 0.3)}


@pytest.mark.parametrize("name", sorted(ACCEPTED))
def test_every_plain_network_the_checker_accepts_equals_brian2(name):
    kwargs, duration = ACCEPTED[name]
    built, namespace = _run_builder(getattr(brian2_networks, name), name, kwargs)
    network = built if isinstance(built, b2.Network) else b2.Network(built)
    brian, ours, engine = run_both(network, duration, namespace)
    assert_same_spikes(brian, ours)
    if name == "poisson_input_magic":  # its drive stays below threshold: the voltages are compared
        assert np.any(engine.state(engine.group_names[0], "v") > 0.1)
    else:
        assert computed_spikes(brian, engine) > 0, name


REFUSED = {"cuba": "two currents with different time constants", "stdp": "w = clip(w + apost, 0, gmax)",
           "coba": "-ge*v/taum", "exponential_if": "exp(v/DeltaT)", "run_regularly_noise": "_run_regularly",
           "subtractive_reset": "v -= 1"}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_every_plain_network_the_checker_refuses_is_refused_by_name(name):
    built, namespace = _run_builder(getattr(brian2_networks, name), name, {})
    network = built if isinstance(built, b2.Network) else b2.Network(built)
    with pytest.raises(GenericEngineError) as caught:
        compile_network(network, namespace=namespace)
    message = str(caught.value)
    assert REFUSED[name] in message
    culprit = "synapses" if name == "stdp" else next(o.name for o in network.objects if isinstance(o, b2.NeuronGroup))
    assert culprit in message


def random_network(seed):
    """A seeded random network of the checker's kind: 1-3 LIF groups (plain Brian2 equations of
    three forms, or the project's lif_group with or without a current), a PoissonGroup or a
    SpikeGeneratorGroup, random synapses (to v or to the current, gated or not, with homogeneous
    or per-synapse delays, some from and onto subgroups), thresholds > or >=, resets to a
    constant, refractory periods."""
    rng = np.random.default_rng(seed)
    dt = 0.1 * b2.ms
    loihi = seed % 4 == 3
    tag = f"r{seed}"
    n_in = int(rng.integers(5, 40))
    if rng.random() < 0.5:
        source = b2.PoissonGroup(n_in, rates=rng.uniform(30, 300, n_in) * b2.Hz, dt=dt, name=f"{tag}_in")
    else:
        k = int(rng.integers(50, 600))
        flat = rng.choice(n_in * 800, size=k, replace=False)
        source = b2.SpikeGeneratorGroup(n_in, flat % n_in, (flat // n_in) * dt, dt=dt, name=f"{tag}_in")
    objects, groups = [source], []
    for g in range(int(rng.integers(1, 4))):
        n = int(rng.integers(3, 50))
        name = f"{tag}_g{g}"
        if loihi:
            group = lif_group(n, name, v_th=float(rng.uniform(0.5, 2.0)), dt=dt,
                              tau_v=None if rng.random() < 0.2 else float(rng.uniform(1, 30)) * b2.ms,
                              refractory_steps=int(rng.integers(1, 6)),
                              tau_u=None if rng.random() < 0.5 else float(rng.uniform(0.5, 10)) * b2.ms)
            current = None
        else:
            form = int(rng.integers(0, 3))
            refractory = False if rng.random() < 0.3 else float(rng.uniform(0.1, 3)) * b2.ms
            flag = " (unless refractory)" if refractory is not False and rng.random() < 0.8 else ""
            tau = float(rng.uniform(2, 30)) * b2.ms
            if form == 0:
                eqs = f"dv/dt = -v/tau : 1{flag}"
            elif form == 1:
                eqs = f"dv/dt = (v0 - v)/tau : 1{flag}\nv0 : 1 (constant)"
            else:
                eqs = f"dv/dt = (I - v)/tau : 1{flag}\ndI/dt = -I/tau_s : 1"
            theta = float(rng.uniform(0.5, 1.5))
            group = b2.NeuronGroup(n, eqs, threshold=f"v {'>=' if rng.random() < 0.3 else '>'} {theta!r}",
                                   reset=f"v = {float(rng.uniform(-0.4, 0.0))!r}", refractory=refractory,
                                   method="exact", dt=dt, name=name,
                                   namespace={"tau": tau, "tau_s": float(rng.uniform(1, 10)) * b2.ms})
            if form == 1:
                group.v0 = rng.uniform(0.0, 1.3 * theta, n)
            group.v = rng.uniform(-0.2, 0.5 * theta, n)
            current = "I" if form == 2 else None
        groups.append((group, current))
        objects.append(group)
    sources = [source] + [g for g, _ in groups]
    for k, (target, current) in enumerate(groups):
        for s_index, pre in enumerate(sources[:k + 2]):
            if s_index > 0 and rng.random() < 0.4:
                continue
            p = float(rng.uniform(0.1, 0.6))
            pre_view = pre[1:] if (len(pre) > 3 and not isinstance(pre, b2.SpikeGeneratorGroup)
                                   and rng.random() < 0.25) else pre
            post_view = target[1:] if (len(target) > 3 and rng.random() < 0.25) else target
            pre_i, post_j = np.nonzero(rng.random((len(pre_view), len(post_view))) < p)
            if pre_i.size == 0:
                continue
            scale = 1.0 if s_index == 0 else 0.5
            w = rng.normal(0.25 * scale, 0.2, pre_i.size) if (current is None or loihi) else \
                rng.normal(2.5 * scale, 2.0, pre_i.size)
            delay_kind = int(rng.integers(0, 3))
            name = f"{tag}_s{k}_{s_index}"
            if loihi:
                syn = lif_synapses(pre_view, post_view, name, weight=w, i=pre_i, j=post_j,
                                   delay_steps=int(rng.integers(1, 8)) if delay_kind == 1 else 0)
            else:
                gate = " * int(not_refractory_post)" if rng.random() < 0.5 and "not_refractory" in target.variables \
                    else ""
                variable = current if (current and rng.random() < 0.8) else "v"
                syn = b2.Synapses(pre_view, post_view, "w : 1 (constant)", on_pre=f"{variable}_post += w{gate}",
                                  dt=dt, name=name)
                syn.connect(i=pre_i, j=post_j)
                syn.w = w
                if delay_kind == 1:
                    syn.delay = int(rng.integers(1, 20)) * dt
                elif delay_kind == 2:
                    syn.delay = rng.integers(0, 20, pre_i.size) * dt
            objects.append(syn)
    network = b2.Network(*objects, name=f"{tag}_network")
    if loihi or rng.random() < 0.3:
        network.schedule = list(LOIHI_SCHEDULE)
    return network


@pytest.mark.parametrize("seed", range(24))
def test_random_lif_networks_equal_brian2(seed):
    network = random_network(seed)
    brian, ours, engine = run_both(network, 0.08, seed=seed)
    assert_same_spikes(brian, ours)
    assert computed_spikes(brian, engine) > 0


def test_the_random_networks_cover_the_forms_they_claim():
    """Delays, subgroups, currents, the project's lif_group and both schedules all occur."""
    seen = set()
    for seed in range(24):
        network = random_network(seed)
        for obj in network.objects:
            if isinstance(obj, b2.Synapses):
                delays = np.asarray(obj.delay[:])
                seen.add("heterogeneous delay" if np.unique(delays).size > 1 else
                         "delay" if delays.size and delays[0] > 0 else "no delay")
                seen.update(["subgroup"] if isinstance(obj.source, b2.Subgroup) or isinstance(obj.target, b2.Subgroup)
                            else [])
                seen.update(["current"] if "I_post" in obj.pre.code or "u_post" in obj.pre.code else [])
            if isinstance(obj, b2.NeuronGroup) and "run_regularly" in str([o.name for o in obj.contained_objects]):
                seen.add("lif_group current decay")
        seen.add("loihi schedule" if network.schedule == LOIHI_SCHEDULE else "default schedule")
    assert seen >= {"heterogeneous delay", "delay", "no delay", "subgroup", "current", "loihi schedule",
                    "default schedule"}


def test_a_network_operation_is_refused_by_name():
    dt = 0.1 * b2.ms
    group = b2.NeuronGroup(3, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact", dt=dt,
                           name="generic_refused_group")
    source = b2.SpikeGeneratorGroup(3, [0, 1], [1, 2] * b2.ms, dt=dt, name="generic_refused_source")

    @b2.network_operation(dt=dt, name="generic_refused_operation")
    def nudge():
        group.v += 0.1

    with pytest.raises(GenericEngineError, match=r"generic_refused_operation.*host code"):
        compile_network(b2.Network(group, source, nudge))


def test_on_pre_plasticity_runs_as_brian2_runs_it():
    """A weight that grows with every spike (statement by statement over the events): spikes,
    weights and voltages equal Brian2's."""
    dt = 0.1 * b2.ms
    rng = np.random.default_rng(4)
    group = b2.NeuronGroup(6, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact", dt=dt,
                           name="generic_plastic_group")
    flat = rng.choice(8 * 400, size=300, replace=False)
    source = b2.SpikeGeneratorGroup(8, flat % 8, (flat // 8) * dt, dt=dt, name="generic_plastic_source")
    grow = b2.Synapses(source, group, "w : 1", on_pre="v_post += w\nw = clip(w + 0.01, 0, 0.5)", dt=dt,
                       name="generic_plastic_grow")
    grow.connect(p=0.5)
    grow.w = rng.uniform(0.0, 0.3, len(grow))
    network = b2.Network(group, source, grow)
    initial = np.asarray(grow.w[:]).copy()
    brian, ours, engine = run_both(network, 0.04)
    assert_same_spikes(brian, ours)
    assert computed_spikes(brian, engine) > 10
    np.testing.assert_array_equal(engine.state("generic_plastic_grow", "w"), np.asarray(grow.w[:]))
    assert np.any(np.asarray(grow.w[:]) != initial)


def test_an_addition_that_reads_the_target_voltage_is_refused_by_name():
    """``v_post += 0.05 * v_post`` is no stored weight: the checker refuses it, and so does the engine,
    naming the synapses and the term."""
    dt = 0.1 * b2.ms
    group = b2.NeuronGroup(3, "dv/dt = -v/(10*ms) : 1", threshold="v > 1", reset="v = 0", method="exact", dt=dt,
                           name="generic_echo_group")
    source = b2.SpikeGeneratorGroup(3, [0, 1], [1, 2] * b2.ms, dt=dt, name="generic_echo_source")
    echo = b2.Synapses(source, group, "u : 1 (constant)", on_pre="v_post += u\nv_post += 0.05 * v_post", dt=dt,
                       name="generic_echo")
    echo.connect(j="i")
    with pytest.raises(GenericEngineError, match=r"generic_echo: '0\.05 \* v_post'"):
        compile_network(b2.Network(group, source, echo))


VISION_VARIANTS = {"ruler": {}, "current": {"hough_decay_reading": "current"}, "evidence": {"cleanup_rule": "evidence"}}


@pytest.mark.parametrize("variant", sorted(VISION_VARIANTS))
def test_the_vision_network_open_loop_equals_brian2(variant):
    """The spiking Hough network on recorded camera events: the input layer is the host's spike
    injection (its spikes and event counts are the input), every other layer is computed."""
    from models.vision.hough_snn import HoughParameters, SpikingHoughNetwork, estimate_angles_snn

    width, height = 240, 180
    events, _, _ = rotating_horizon_events(constant_speed(1200.0, 10.0), 0.02, width, height,
                                           noise_rate_hz=20e3, seed=1)
    snn = SpikingHoughNetwork(width, height, params=HoughParameters(**VISION_VARIANTS[variant]))
    engine = compile_network(snn.network)
    monitors = {name: b2.SpikeMonitor(_group(snn.network, name), name=f"generic_test_{name}",
                                      variables=["event_count"] if name == "hough_input" else [])
                for name in engine.group_names}
    snn.network.add(*monitors.values())
    snn.network.store("initial")  # estimate_angles_snn restores it
    estimate_angles_snn(events, width, height, network=snn)
    m = monitors["hough_input"]
    inputs = {"hough_input": (np.asarray(m.i[:]), np.asarray(m.t[:] / b2.second),
                              {"event_count": np.asarray(m.event_count[:])})}
    spikes = engine.run(float(snn.network.t / b2.second), inputs=inputs)
    brian = {name: (np.asarray(mon.i[:]), np.round(np.asarray(mon.t[:] / b2.second) / engine.dt_s).astype(np.int64))
             for name, mon in monitors.items()}
    ours = {name: (i, np.round(t / engine.dt_s).astype(np.int64)) for name, (i, t) in spikes.items()}
    assert_same_spikes(brian, ours)
    assert brian["hough_layer"][0].size > 100 and brian["hough_memory"][0].size > 100
    assert np.any(m.event_count[:] > 1)  # graded input spikes: the payload is used


def _controller(adaptive):
    from models.control.controller_snn import SpikingPDController

    controller = SpikingPDController(adaptive=adaptive, record=False)

    def host(t):
        s = float(t / b2.second)
        controller.set_input(0.3 * np.sin(2 * np.pi * 3 * s), 2.0 * np.cos(2 * np.pi * 2 * s))

    controller.add_host_operation(host)
    return controller


def test_the_adaptive_controller_equals_brian2_spike_for_spike_and_weight_for_weight():
    """The third-factor rule (``w = clip(w ± reward_post, lo, hi)``, then ``reward_post = 0``) and
    the reward channel (``reward_post = 1``) are on_pre statements: they run as Brian2 runs them."""
    controller = _controller(adaptive=True)
    brian, ours, engine = run_both(controller.network, 0.2, host_groups=("ctrl_error", "ctrl_rate"))
    assert_same_spikes(brian, ours)
    assert brian["ctrl_r_plus"][0].size > 0  # R+ rewarded (R- not within these 0.2 s)
    for name in ("ctrl_ff_plus_b", "ctrl_ff_minus_b"):
        weights = np.asarray(controller.synapses[name.replace("ctrl_", "")].w[:])
        np.testing.assert_array_equal(engine.state(name, "w"), weights)
    assert np.all(np.asarray(controller.synapses["ff_plus_b"].w[:]) > 0)  # the rule changed them


def test_the_controller_without_plasticity_equals_brian2_on_host_driven_input():
    """Error and rate inputs set by the host every command period; the host's network operation
    is left to the host (host_groups), the input groups' spikes are the engine's input."""
    controller = _controller(adaptive=False)
    with pytest.raises(GenericEngineError, match="NetworkOperation.*host_groups"):
        compile_network(controller.network)
    brian, ours, engine = run_both(controller.network, 0.1, host_groups=("ctrl_error", "ctrl_rate"))
    assert_same_spikes(brian, ours)
    assert brian["ctrl_command"][0].size > 100 and np.unique(brian["ctrl_command"][0]).size > 3


def test_a_run_in_pieces_gives_the_spikes_of_one_run():
    """Seed 1: a SpikeGeneratorGroup input and per-synapse delays, so the queue carries events
    across the split; the state and the queue go on from one call to the next."""
    whole = compile_network(random_network(1))
    pieces = compile_network(random_network(1))
    assert any(isinstance(o, b2.SpikeGeneratorGroup) for o in random_network(1).objects)
    one = whole.run(0.08)
    first, second = pieces.run(0.03), pieces.run(0.05)
    assert pieces.step == whole.step == 800
    for name in one:
        np.testing.assert_array_equal(np.concatenate([first[name][0], second[name][0]]), one[name][0])
        np.testing.assert_array_equal(np.concatenate([first[name][1], second[name][1]]), one[name][1])
    assert sum(one[name][0].size for name in one) > 0


def test_the_engines_own_poisson_draws_have_the_groups_rates_and_follow_the_seed():
    """Without recorded inputs a PoissonGroup's spikes are the engine's own draws (not Brian2's
    stream): 100 sources at 20 Hz for 1 s give 2000 spikes within 4 standard deviations (±179)."""
    runs = []
    for seed in (0, 0, 1):
        built, namespace = _run_builder(brian2_networks.poisson_leaky, "poisson_leaky", {})
        engine = compile_network(built, namespace=namespace)
        out = engine.run(1.0, seed=seed)
        (source,) = [name for name in out if name.startswith("poissongroup")]  # Brian2 numbers the names
        runs.append(out[source][0] * 100_000 + np.round(out[source][1] / engine.dt_s).astype(np.int64))
    assert abs(runs[0].size - 2000) < 4 * np.sqrt(2000)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].size != runs[2].size or np.any(runs[0] != runs[2])


def test_the_engine_error_is_a_model_error_and_a_value_error():
    from models.errors import ModelError

    assert issubclass(GenericEngineError, ModelError) and issubclass(GenericEngineError, ValueError)
    with pytest.raises(GenericEngineError, match=r"GenericNetwork.run.duration_s: 0.00015 s is not a whole number"):
        compile_network(random_network(1)).run(0.00015)
