"""The compiled executor (models.engine.fast_vision) against the Brian2 runtime: spike for spike.

The reference is Brian2 itself: the same :class:`models.vision.hough_snn.SpikingHoughNetwork` run by
Brian2's Cython runtime on the same events, every layer monitored. The tests require exact
equality of every spike (index and step) of every layer, of the network's outputs and of the
closed loop's traces; ``v`` must be equal wherever Brian2's is above the kernel's flush bound
(2^-56 of the smallest weight), and within that bound elsewhere.
"""

import json

import numpy as np
import pytest

from models.brian_setup import configure_brian
from models.engine.fast_vision import (FastEngineError, FastHoughNetwork, brian2_layer_spikes, build_fast_parts,
                                compile_network, estimate_angles_fast)
from models.vision.hough_snn import HoughNetworkError, SpikingHoughNetwork, estimate_angles_snn
from plant.events import make_events

from horizon_events import constant_speed, rotating_horizon_events

LAYERS = ("input", "hough", "readout", "cleanup", "memory")
WIDTH, HEIGHT = 240, 180


@pytest.fixture(scope="module")
def horizon_events():
    """0.15 s of an ideal horizon at 1200 °/s plus 20 k events/s of uniform noise (seeded)."""
    events, _, _ = rotating_horizon_events(constant_speed(1200.0, 10.0), 0.15, WIDTH, HEIGHT,
                                           noise_rate_hz=20_000.0, seed=3)
    return events


@pytest.fixture(scope="module")
def both_runs(horizon_events):
    """The same events through Brian2 and through the kernel, every layer monitored."""
    configure_brian()
    brian = SpikingHoughNetwork(WIDTH, HEIGHT, monitor_layers=LAYERS[:-1])
    brian_out = estimate_angles_snn(horizon_events, WIDTH, HEIGHT, network=brian)
    fast = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=LAYERS[:-1])
    fast_out = estimate_angles_fast(horizon_events, WIDTH, HEIGHT, network=fast)
    return brian, brian_out, fast, fast_out


def assert_same_run(network, reference):
    """Two kernel runs on the same input: the same Hough and memory spikes, Hough v and 1 kHz output
    (the reference's Hough layer busy, so that the comparison means something)."""
    assert len(reference.layer_spikes("hough")[0]) > 1000
    for layer in ("hough", "memory"):
        for a, b in zip(network.layer_spikes(layer), reference.layer_spikes(layer)):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(network.layer_v("hough"), reference.layer_v("hough"))
    assert network.smoothed_angle_deg() == reference.smoothed_angle_deg() is not None


@pytest.mark.parametrize("layer", LAYERS)
def test_every_spike_of_every_layer_equals_brian2(both_runs, layer):
    brian, _, fast, _ = both_runs
    index_b, step_b = brian2_layer_spikes(brian, layer)
    index_f, step_f = fast.layer_spikes(layer)
    assert len(index_b) > 100  # the input drives every layer
    np.testing.assert_array_equal(step_f, step_b)
    np.testing.assert_array_equal(index_f, index_b)


class UnfusedHoughNetwork(FastHoughNetwork):
    """The kernel with every layer a kernel group of its own."""

    fuse_layers = False


def test_angle_layers_run_as_one_kernel_group_and_unfused_give_the_same_spikes(both_runs, horizon_events):
    """The description's three angle groups are one kernel group and their pathways one kernel
    pathway (one pass each); each layer and pathway on its own gives the same spikes of every
    layer and the same v as Brian2."""
    brian, brian_out, fast, fast_out = both_runs
    c = fast.compiled
    assert sorted(c.group_names) == ["hough_cleanup+hough_memory+hough_readout", "hough_input", "hough_layer"]
    assert len(c.layer_names) == 5 and len(set(c.layer_group.tolist())) == 3
    # the three pathways among the angle layers are one kernel pathway (Brian2's five objects: three)
    assert c.pathway_names[0] == "hough_cleanup_to_memory_pre+hough_memory_self_pre+hough_readout_to_cleanup_pre"
    assert len(c.pathway_names) == 3
    unfused = UnfusedHoughNetwork(WIDTH, HEIGHT, monitor_layers=LAYERS[:-1])
    assert sorted(unfused.compiled.group_names) == sorted(c.layer_names)
    assert len(unfused.compiled.pathway_names) == 5
    out = estimate_angles_fast(horizon_events, WIDTH, HEIGHT, network=unfused)
    for a, b in zip(out, brian_out):
        np.testing.assert_array_equal(a, b)
    for layer in LAYERS:
        for a, b in zip(unfused.layer_spikes(layer), brian2_layer_spikes(brian, layer)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(unfused.layer_v(layer), fast.layer_v(layer))


def test_several_events_of_one_cell_in_one_step_count_each(both_runs, horizon_events):
    brian, _, _, _ = both_runs
    index, _ = brian2_layer_spikes(brian, "input")
    # fewer input spikes than events: cells got several events in a step, and the Hough layer
    # (threshold 20 events) still fires the same, so the counts were carried exactly
    assert len(index) < 0.97 * len(horizon_events)


def test_outputs_equal_brian2_exactly(both_runs):
    _, brian_out, _, fast_out = both_runs
    for b, f in zip(brian_out, fast_out):
        np.testing.assert_array_equal(f, b)  # NaN where no estimate, in both
    assert np.isfinite(fast_out[3]).sum() > 100


def test_voltages_equal_brian2_above_the_flush_bound(both_runs):
    brian, _, fast, _ = both_runs
    group = fast.compiled.group_names.index(brian.groups["hough"].name)
    bound = fast.compiled.group_flush[group]
    assert bound == 2.0 ** -56  # the smallest weight into the Hough layer is 1
    v_b = np.asarray(brian.groups["hough"].v[:])
    v_f = fast.layer_v("hough")
    large = np.abs(v_b) >= bound
    assert large.sum() > 100  # the run ends while the layer still holds charge
    np.testing.assert_array_equal(v_f[large], v_b[large])
    assert np.all(np.abs(v_f[~large] - v_b[~large]) <= bound)


def test_refractory_period_of_several_steps_equals_brian2(horizon_events):
    """hough_refractory_steps = 3 takes the kernel's refractory branches (decay and delivery)."""
    from models.vision.hough_snn import HoughParameters

    params = HoughParameters(hough_refractory_steps=3)
    events = horizon_events[horizon_events["t"] < 40_000]
    brian = SpikingHoughNetwork(WIDTH, HEIGHT, params=params, monitor_layers=("hough",))
    estimate_angles_snn(events, WIDTH, HEIGHT, network=brian)
    fast = FastHoughNetwork(WIDTH, HEIGHT, params=params, monitor_layers=("hough",))
    estimate_angles_fast(events, WIDTH, HEIGHT, network=fast)
    for layer in ("hough", "memory"):
        index_b, step_b = brian2_layer_spikes(brian, layer)
        index_f, step_f = fast.layer_spikes(layer)
        assert len(index_b) > 50
        np.testing.assert_array_equal(step_f, step_b)
        np.testing.assert_array_equal(index_f, index_b)
    # the refractory period mattered: some Hough neuron fired again 3 steps after, none sooner
    index, step = fast.layer_spikes("hough")
    gaps = np.concatenate([np.diff(step[index == i]) for i in np.unique(index)])
    assert gaps.min() == 3


def test_closed_loop_traces_and_spikes_equal_brian2():
    """0.2 s of the spiking-vision loop at 1200 °/s, camera and plant included, on both engines."""
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, build_parts, run_closed_loop

    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=1200.0, spin_up_s=0.0),
                              duration_s=0.2, seed=5)
    parts_b = build_parts(config, record_spikes=True)
    result_b = run_closed_loop(config, parts=parts_b)
    parts_f = build_fast_parts(config, record_spikes=True)
    assert isinstance(parts_f.vision.snn, FastHoughNetwork)
    result_f = run_closed_loop(config, parts=parts_f)
    assert result_f.n_events == result_b.n_events > 1000
    for name in result_b.TRACE_NAMES:
        np.testing.assert_array_equal(getattr(result_f, name), getattr(result_b, name), err_msg=name)
    assert np.isfinite(result_f.estimate_deg).sum() > 100
    index_b, step_b = parts_b.vision.snn.memory_spikes()
    index_f, step_f = parts_f.vision.snn.memory_spikes()
    assert len(index_b) > 1000
    np.testing.assert_array_equal(step_f, step_b)
    np.testing.assert_array_equal(index_f, index_b)
    # both engines computed every step of the run, and no more
    assert parts_f.vision.snn.current_step == parts_b.vision.snn.current_step == 4000
    # the starvation counters: the kernel's and Brian2's monitor give the same per tick
    for name in ("events_per_step", "events_on_horizon_per_step", "hough_active", "evidence_age_ms"):
        np.testing.assert_array_equal(result_f.diagnostics[name], result_b.diagnostics[name], err_msg=name)
    assert 0 < result_b.diagnostics["hough_active"].sum() < 4000


def test_feed_checks_and_late_events_as_the_brian2_network():
    fast = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("input", "hough"))
    with pytest.raises(HoughNetworkError, match="x = 240 px is outside the sensor"):
        fast.feed(make_events([240], [0], [0], [1]))
    with pytest.raises(HoughNetworkError, match="beyond the input buffer's horizon"):
        fast.feed(make_events([0], [0], [64 * 50], [1]))
    assert fast.current_step == 0 and fast._counts.sum() == 0  # a refused feed queues nothing
    fast.advance(10)
    fast.feed(make_events([0] * 25, [0] * 25, [0] * 25, [1] * 25))  # 25 events of step 0, now late
    assert fast.late_events == 25
    fast.advance(1)
    index, step = fast.layer_spikes("input")
    assert list(index) == [0] and list(step) == [10]  # they entered at the next step computed
    fast.advance(1)
    index, step = fast.layer_spikes("hough")
    assert len(index) == 90 and set(step) == {11}  # 25 > 20 events: every θ through cell 0 fired


def test_compile_refuses_what_the_kernel_does_not_execute():
    import brian2 as b2

    from loihi_constraints.compartment import LOIHI_SCHEDULE, lif_group, lif_synapses

    configure_brian()
    b2.prefs.codegen.target = "numpy"  # nothing runs here: spare the Cython compile of connect()
    try:
        _check_refusals(b2, LOIHI_SCHEDULE, lif_group, lif_synapses)
    finally:
        configure_brian()


def _check_refusals(b2, LOIHI_SCHEDULE, lif_group, lif_synapses):
    dt = 50 * b2.us
    a = lif_group(3, "fast_refuse_a", v_th=1.0, dt=dt, tau_v=3 * dt)
    b = lif_group(3, "fast_refuse_b", v_th=1.0, dt=dt)
    plastic = lif_synapses(a, b, "fast_refuse_plastic", weight=1.0, i=[0], j=[1], plastic=True)
    network = b2.Network(a, b, plastic)
    network.schedule = list(LOIHI_SCHEDULE)
    with pytest.raises(FastEngineError, match="fast_refuse_plastic are plastic"):
        compile_network(network)
    network.remove(plastic)
    delayed = lif_synapses(a, b, "fast_refuse_delayed", weight=1.0, i=[0], j=[1], delay_steps=2)
    network.add(delayed)
    with pytest.raises(FastEngineError, match="fast_refuse_delayed have delays"):
        compile_network(network)
    network.remove(delayed)
    other = b2.NeuronGroup(2, "dv/dt = (1 - v) / (10*ms) : 1", threshold="v > 0.5", reset="v = 0",
                           name="fast_refuse_other", dt=dt)
    network.add(other)
    with pytest.raises(FastEngineError, match="fast_refuse_other is neither"):
        compile_network(network)
    network.remove(other)
    network.schedule = None
    with pytest.raises(FastEngineError, match="schedule"):
        compile_network(network)
    network.schedule = list(LOIHI_SCHEDULE)
    compiled = compile_network(network)  # what is left is executable
    assert compiled.group_names == ["fast_refuse_a", "fast_refuse_b"]
    assert compiled.group_factor[0] == pytest.approx(np.exp(-1 / 3), rel=1e-15)
    assert compiled.group_factor[1] == 1.0
    for obj in (a, b, plastic, delayed, other):  # never meant to run: no "unused object" warning
        obj._network = network.id


def test_sweep_runner_gives_the_same_summary_as_the_brian2_runner():
    import models.loop.closed_loop as closed_loop
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
    from models.engine.fast_vision import closed_loop_trial
    from models.loop.trials import closed_loop_spec
    from models.loop.trials import closed_loop_trial as brian2_trial

    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=1200.0, spin_up_s=0.0),
                              duration_s=0.1, seed=2)
    params = closed_loop_spec("fast_runner", config).params
    original = closed_loop.run_closed_loop
    summary_f, traces_f = closed_loop_trial(dict(params))
    assert closed_loop.run_closed_loop is original  # the engine swap is undone
    summary_b, traces_b = brian2_trial(dict(params))
    for name in traces_b:
        np.testing.assert_array_equal(traces_f[name], traces_b[name], err_msg=name)
    summary_f.pop("wall_s"), summary_b.pop("wall_s")
    assert json.dumps(summary_f, sort_keys=True) == json.dumps(summary_b, sort_keys=True)  # NaN-safe


# ---------------------------------------------------------------- the kernel's shortcuts


def test_threshold_modes_follow_the_conditions_of_the_fused_pass():
    """MODE_FUSED only for refractory period 1 step, threshold >= 0 and decay factor in [0, 1)."""
    from models.engine.fast_vision import MODE_FUSED, MODE_SCAN
    from models.vision.hough_snn import HoughParameters

    def modes(network):
        c = network.compiled
        return {name: int(network.executor.group_mode[c.layer_group[k]]) for k, name in enumerate(c.layer_names)}

    fast = FastHoughNetwork(WIDTH, HEIGHT)
    assert modes(fast) == {"hough_layer": MODE_FUSED, "hough_readout": MODE_FUSED, "hough_cleanup": MODE_FUSED,
                           "hough_memory": MODE_FUSED, "hough_input": MODE_SCAN}
    slow = FastHoughNetwork(WIDTH, HEIGHT, params=HoughParameters(hough_refractory_steps=3, angle_threshold=-0.25))
    assert {name: mode for name, mode in modes(slow).items() if name != "hough_input"} == {
        "hough_layer": MODE_SCAN, "hough_readout": MODE_SCAN, "hough_cleanup": MODE_SCAN, "hough_memory": MODE_SCAN}


def test_negative_threshold_takes_the_general_path_and_equals_brian2(horizon_events):
    """Angle layers with v_th = -0.25 (MODE_SCAN): a compartment at rest (v = 0) fires, an inhibited
    one does not; each spike of each layer and its step as Brian2's."""
    from models.vision.hough_snn import HoughParameters

    params = HoughParameters(angle_threshold=-0.25)
    events = horizon_events[horizon_events["t"] < 15_000]
    layers = ("hough", "readout", "cleanup", "memory")
    brian = SpikingHoughNetwork(WIDTH, HEIGHT, params=params, monitor_layers=layers[:-1])
    estimate_angles_snn(events, WIDTH, HEIGHT, network=brian)
    fast = FastHoughNetwork(WIDTH, HEIGHT, params=params, monitor_layers=layers[:-1])
    estimate_angles_fast(events, WIDTH, HEIGHT, network=fast)
    for layer in layers:
        index_b, step_b = brian2_layer_spikes(brian, layer)
        index_f, step_f = fast.layer_spikes(layer)
        assert len(index_b) > 50
        np.testing.assert_array_equal(step_f, step_b)
        np.testing.assert_array_equal(index_f, index_b)
    # the negative threshold mattered: every read-out neuron fires at rest in every step (with a
    # threshold >= 0 a read-out spike needs a Hough spike of its θ), and the clean-up neurons that
    # the read-out inhibits below -0.25 do not
    _, readout_step = fast.layer_spikes("readout")
    np.testing.assert_array_equal(np.bincount(readout_step), np.full(fast.current_step, 90))
    _, cleanup_step = fast.layer_spikes("cleanup")
    per_step = np.bincount(cleanup_step, minlength=fast.current_step)[1:]
    assert per_step.min() >= 1 and per_step.max() < 90


def test_any_split_of_the_steps_into_calls_gives_the_same_spikes_and_v(horizon_events):
    """The fused pass is not applied across calls: 1-, 3-, 7- and 20-step calls, the same state."""
    events = horizon_events[horizon_events["t"] < 30_000]
    reference = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
    split = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
    bounds = np.searchsorted(events["t"], np.arange(0, 30_001, 1000), side="right")
    for k in range(30):
        reference.feed(events[bounds[k]:bounds[k + 1]])
        reference.advance(20)  # one call of 20 steps
        split.feed(events[bounds[k]:bounds[k + 1]])
        for n in (1, 3, 7, 9):  # four calls of 20 steps in all
            split.advance(n)
    assert split.current_step == reference.current_step == 600
    assert_same_run(split, reference)



def test_engine_network_computes_each_period_at_its_end_over_several_runs(horizon_events):
    """The engine's operation computes the steps up to the end of each 1 ms period it runs, run
    after run of its Network (its clock's counter read again at each run's start), with the
    same spikes as direct calls."""
    import brian2 as b2

    events = horizon_events[horizon_events["t"] < 30_000]
    bounds = np.searchsorted(events["t"], np.arange(0, 30_001, 1000), side="right")
    direct = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
    for k in range(30):
        direct.feed(events[bounds[k]:bounds[k + 1]])
        direct.advance(20)
    engine = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
    network = engine.engine_network
    fed = []

    def feed_at_start():  # the closed loop's order: the millisecond's events, then its steps
        k = len(fed)
        engine.feed(events[bounds[k]:bounds[k + 1]])
        fed.append(k)

    feeder = b2.NetworkOperation(feed_at_start, dt=1 * b2.ms, when="start", name="test_feeder")
    network.add(feeder)
    try:
        steps_after = []
        for duration_ms in (10, 5, 15):  # three runs of one Network
            network.run(duration_ms * b2.ms)
            steps_after.append(engine.current_step)
    finally:
        network.remove(feeder)
    assert steps_after == [200, 300, 600]
    assert_same_run(engine, direct)


def test_kernel_sum_is_numpy_sum_bit_for_bit():
    """The window's sums use NumPy's pairwise summation: equal to numpy.sum for every length."""
    from models.engine.fast_vision import numpy_sum

    rng = np.random.default_rng(11)
    lengths = list(range(0, 300)) + [511, 512, 1000, 4097]
    for n in lengths:
        values = np.sin(rng.uniform(-3.0, 3.0, n)) * 10.0 ** rng.uniform(-3.0, 3.0, n)
        assert numpy_sum(values) == np.sum(values), n
        if n:
            assert numpy_sum(values) / n == values.mean(), n
    assert str(numpy_sum(np.array([-0.0]))) == str(np.sum(np.array([-0.0])))  # the sign of zero too


def test_doubled_angle_mean_from_the_sums_equals_hough_geometry():
    """Random windows of memory indices: the kernel's table and sums give doubled_angle_mean exactly."""
    from models.vision import hough_geometry as geometry
    from models.engine.fast_vision import doubled_angle_mean_of_sums, numpy_sum

    n_angles = 90
    sin_table, cos_table = FastHoughNetwork(WIDTH, HEIGHT).executor._window_table  # the kernel's table
    rng = np.random.default_rng(12)
    for trial in range(2000):
        n = int(rng.integers(1, 201))
        if trial % 3 == 0:  # a memory holding one angle, then another: the usual window
            index = np.where(np.arange(n) < rng.integers(0, n + 1), rng.integers(0, 90), rng.integers(0, 90))
        else:
            index = rng.integers(0, n_angles, n)
        expected = geometry.doubled_angle_mean(geometry.angle_index_to_deg(index, n_angles))
        got = doubled_angle_mean_of_sums(numpy_sum(sin_table[index]), numpy_sum(cos_table[index]), n)
        assert got == expected, (trial, index)


def test_smoothed_angle_equals_the_base_class_every_millisecond(horizon_events):
    """The kernel's window against SpikingHoughNetwork.smoothed_angle_deg on the same state, each ms."""
    events = horizon_events[horizon_events["t"] < 60_000]
    fast = FastHoughNetwork(WIDTH, HEIGHT)
    bounds = np.searchsorted(events["t"], np.arange(0, 60_001, 1000), side="right")
    seen = 0
    for k in range(60):
        fast.feed(events[bounds[k]:bounds[k + 1]])
        fast.advance(20)
        expected = SpikingHoughNetwork.smoothed_angle_deg(fast)  # from the recorded memory spikes
        assert fast.smoothed_angle_deg() == expected, k
        seen += expected is not None
    assert seen > 50
    fast.reset()
    assert fast.smoothed_angle_deg() is None


def test_window_keeps_only_the_last_samples_of_recent_steps():
    """A window over sporadic spikes (input cells): the last n spikes, less those older than n steps."""
    from models.engine.fast_vision import NetworkExecutor, numpy_sum

    fast = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("input",))
    c = fast.compiled
    n_cells = fast.n_cells
    rng = np.random.default_rng(13)
    table = rng.uniform(-1.0, 1.0, (2, n_cells))
    counts = np.zeros_like(fast._counts)
    executor = NetworkExecutor(c, counts=counts, ring_steps=fast._ring_steps, record=["hough_input"],
                               chunk_steps=5, window=("hough_input", 6, table))
    for step in range(300):
        if rng.uniform() < 0.3:  # now and then one or two cells with an event
            for cell in rng.integers(0, n_cells, int(rng.integers(1, 3))):
                counts[(step % fast._ring_steps) * n_cells + cell] += 1
        executor.advance(1)
        index, steps = executor.spikes_of("hough_input")
        last = slice(max(len(index) - 6, 0), len(index))
        keep = steps[last] >= executor.step - 6
        window = index[last][keep]
        assert executor.window_sums == (numpy_sum(table[0][window]), numpy_sum(table[1][window]), len(window))


def test_feed_takes_other_event_layouts_with_the_same_checks():
    """Strided and other-dtype event arrays: the same queue, and an x that int16 would wrap is refused."""
    contiguous = make_events([0, 5, 100, 7], [0, 9, 50, 3], [0, 40, 60, 999], [1, 0, 1, 1])
    wide = np.zeros(4, dtype=[("t", np.int64), ("x", np.int32), ("y", np.int32), ("p", np.int8)])
    for name in ("t", "x", "y", "p"):
        wide[name] = contiguous[name]
    strided = np.repeat(contiguous, 2)[::2]
    queued = []
    for events in (contiguous, wide, strided):
        fast = FastHoughNetwork(WIDTH, HEIGHT)
        fast.feed(events)
        queued.append(fast._counts.copy())
    np.testing.assert_array_equal(queued[1], queued[0])
    np.testing.assert_array_equal(queued[2], queued[0])
    assert queued[0].sum() == 4
    wide["x"][2] = 65536 + 5  # 5 once cast to int16
    with pytest.raises(HoughNetworkError, match="x = 65541 px is outside the sensor"):
        fast.feed(wide)
    with pytest.raises(HoughNetworkError, match="must be an event array"):
        fast.feed([1, 2, 3])


def test_a_full_recording_grows_between_steps_and_changes_nothing(horizon_events):
    """A recording with room for few spikes: the kernel stops before it overflows, the executor makes
    room and goes on (also between a fused pass and the step after it): the same spikes and v."""
    events = horizon_events[horizon_events["t"] < 30_000]
    bounds = np.searchsorted(events["t"], np.arange(0, 30_001, 1000), side="right")
    runs = []
    for room in (None, 100):
        fast = FastHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
        if room is not None:
            fast.executor._rec = np.zeros((3, room), dtype=np.int64)
            fast.executor._bind()
        for k in range(30):
            fast.feed(events[bounds[k]:bounds[k + 1]])
            fast.advance(20)
        runs.append(fast)
    reference, grown = runs
    assert grown.executor._rec.shape[1] > 100 and grown.current_step == 600
    assert_same_run(grown, reference)


def test_feed_sums_the_wait_of_each_event_to_its_step():
    """fed_wait_us / fed_events: the delay SpikingVisionPath computes (ceil(t/dt)·dt - t), exactly."""
    rng = np.random.default_rng(14)
    t = np.sort(rng.integers(0, 3000, 500))
    events = make_events(rng.integers(0, WIDTH, 500), rng.integers(0, HEIGHT, 500), t, np.ones(500))
    fast = FastHoughNetwork(WIDTH, HEIGHT)
    fast.feed(events[:200])
    fast.feed(events[200:])
    with pytest.raises(HoughNetworkError):
        fast.feed(make_events([0], [0], [10_000_000], [1]))  # refused: not counted
    t_float = t.astype(float)
    expected = float(np.sum(np.ceil(t_float / 50.0) * 50.0 - t_float))  # models.loop.closed_loop's formula
    assert fast.fed_events == 500 and float(fast.fed_wait_us) == expected > 0
    shifted = FastHoughNetwork(WIDTH, HEIGHT, t0_us=20)  # steps start at 20 µs + k·50 µs
    shifted.feed(events[t >= 20])
    assert shifted.fed_wait_us == int(np.sum((20 - t[t >= 20]) % 50))
    fast.reset()
    assert fast.fed_events == fast.fed_wait_us == 0
