"""Tests of the spiking Hough network (models.vision.hough_snn, models.vision.hough_geometry).

One 240×180 network (and one 346×260) is built per module and reset between experiments. The
tests run on Brian2's NumPy target unless NEURODRONE_TARGET says otherwise: nothing to compile, so
the file takes about 35 s even with a cold cache (compiling the Cython network takes minutes on a
shared 2-core machine); the slow test checks that the Cython target gives the same spikes.
Every expected value is computed here independently of the module: the connection formula, the
angle convention, the Loihi step order (a layer answers one step after its input), the paper's
250 µs latency.
"""

import os

import numpy as np
import pytest

b2 = pytest.importorskip("brian2")

from models.brian_setup import configure_brian  # noqa: E402
from models.vision import hough_geometry as geometry  # noqa: E402
from models.vision.hough_snn import (  # noqa: E402
    HoughNetworkError,
    HoughParameters,
    SpikingHoughNetwork,
    build_vision_network,
    estimate_angles_snn,
)
from loihi_constraints.compartment import LOIHI_SCHEDULE, parameters_of  # noqa: E402
from plant.angles import axial_difference  # noqa: E402
from plant.events import make_events  # noqa: E402
from horizon_events import static_line_events  # noqa: E402

DT_US = 50
WIDTH, HEIGHT = 240, 180


def line_pixels(angle_deg, width=WIDTH, height=HEIGHT, spacing=1.0, half_length=400.0):
    """Pixels of the line through the sensor centre at ``angle_deg`` (screen convention), each once."""
    s = np.arange(-half_length, half_length, spacing)
    a = np.deg2rad(angle_deg)
    x = np.rint((width - 1) / 2.0 + s * np.cos(a)).astype(int)
    y = np.rint((height - 1) / 2.0 - s * np.sin(a)).astype(int)
    inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    pixels = np.unique(np.stack([x[inside], y[inside]], axis=1), axis=0)
    return pixels[:, 0], pixels[:, 1]


def burst(angle_deg, t_us=0, repeat=1, width=WIDTH, height=HEIGHT):
    """All pixels of a line at once (``repeat`` events each), at time ``t_us``."""
    x, y = line_pixels(angle_deg, width, height)
    x, y = np.repeat(x, repeat), np.repeat(y, repeat)
    return make_events(x, y, np.full(len(x), t_us), np.ones(len(x)))


def random_line_events(angle_deg, rate_hz, duration_us, seed, width=WIDTH, height=HEIGHT):
    """Events at random points of a static line through the centre, uniform random times."""
    return static_line_events(angle_deg, rate_hz, 0, duration_us, seed, width=width, height=height)


def spikes_by_step(monitor):
    """{step: sorted neuron indices} of a SpikeMonitor."""
    steps = np.rint(np.asarray(monitor.t_) / (DT_US * 1e-6)).astype(int)
    index = np.asarray(monitor.i[:])
    out = {}
    for s, i in zip(steps, index):
        out.setdefault(int(s), []).append(int(i))
    return {s: sorted(v) for s, v in out.items()}


def run_steps(snn, n_steps):
    snn.network.run(n_steps * DT_US * b2.us)


@pytest.fixture(scope="module")
def target():
    """Brian2 code-generation target of this module's networks; restored afterwards."""
    previous = b2.prefs.codegen.target
    yield configure_brian(os.environ.get("NEURODRONE_TARGET", "numpy"))
    b2.prefs.codegen.target = previous


@pytest.fixture(scope="module")
def snn(target):
    """The 240×180 network with every layer's spikes recorded (built once)."""
    return SpikingHoughNetwork(WIDTH, HEIGHT, monitor_layers=("input", "hough", "readout", "cleanup"))


@pytest.fixture(scope="module")
def burst_run(snn):
    """A line at 30° appearing at once at t = 0 (3 events per pixel), then 300 silent steps."""
    snn.reset()
    snn.feed(burst(30.0, t_us=0))
    run_steps(snn, 300)
    return {layer: spikes_by_step(m) for layer, m in snn.monitors.items()}, snn.raw_output()


# ---------------------------------------------------------------- geometry, against the formulas
def test_input_layer_size_follows_the_sensor():
    assert geometry.input_shape(240, 180) == (60, 45)
    assert geometry.input_shape(346, 260) == (87, 65)  # ceil(346/4), ceil(260/4)
    assert geometry.input_shape(241, 181) == (61, 46)
    cells = geometry.input_cell_of_event([0, 3, 4, 239, 7], [0, 3, 0, 179, 9], 240)
    np.testing.assert_array_equal(cells, [0, 0, 1, 44 * 60 + 59, 2 * 60 + 1])


def test_hough_connections_equal_the_formula(snn):
    """Every (cell, θ) pair has a synapse exactly to the r bin of r = x·cos θ + y·sin θ (exact)."""
    syn = snn.synapses["input_to_hough"]
    built = set(zip(np.asarray(syn.i[:]).tolist(), np.asarray(syn.j[:]).tolist()))
    expected = set()
    for cy in range(45):
        for cx in range(60):
            x = 4 * cx + 1.5 - 119.5  # cell centre from the sensor centre, full-resolution px
            y = 4 * cy + 1.5 - 89.5   # row axis down
            for k in range(90):
                theta = np.deg2rad(-90.0 + 2.0 * k)
                r = x * np.cos(theta) + y * np.sin(theta)
                b = int(np.floor((r + 200.0) / 10.0))
                assert 0 <= b < 40  # the 240×180 image lies inside |r| < 150
                expected.add((cy * 60 + cx, k * 40 + b))
    assert len(built) == len(syn.i[:]) == 60 * 45 * 90 == 243_000
    assert built == expected
    assert np.all(np.asarray(syn.w[:]) == 1.0)  # binary


def test_larger_sensor_drops_only_connections_beyond_r_200():
    """346×260: cells whose r falls outside [-200, 200) have no synapse for that θ; all others one."""
    pre, post = geometry.hough_connections(346, 260)
    x, y = geometry.input_cell_centres(346, 260)
    theta = np.deg2rad(-90.0 + 2.0 * np.arange(90))
    r = x[:, None] * np.cos(theta) + y[:, None] * np.sin(theta)
    inside = (r >= -200.0) & (r < 200.0)
    assert len(pre) == int(inside.sum())
    assert 0 < (~inside).sum() < 0.02 * inside.size  # a few corner cells only
    np.testing.assert_array_equal(np.bincount(pre, minlength=87 * 65), inside.sum(axis=1))


def test_index_decoding_follows_the_project_angle_convention():
    n = 90
    np.testing.assert_allclose(geometry.angle_index_to_deg([0, 1, 45, 89]), [-90.0, -88.0, 0.0, 88.0])
    assert np.isnan(geometry.angle_index_to_deg(np.nan))
    for k in range(n):
        theta = np.deg2rad(-90.0 + 2.0 * k)
        m = int(geometry.angle_index_of_theta_index(k))
        phi = np.deg2rad(geometry.angle_index_to_deg(m))
        # the line's direction on screen (cos φ, sin φ) is (cos φ, -sin φ) in image axes (row down)
        # and must be perpendicular to the Hough normal (cos θ, sin θ) of image axes
        assert abs(np.cos(phi) * np.cos(theta) - np.sin(phi) * np.sin(theta)) < 1e-12
        assert -90.0 <= np.rad2deg(phi) < 90.0
    # θ = 0: normal along +x, a vertical line (-90°); θ = -90°: a horizontal line (0°)
    assert geometry.angle_index_of_theta_index(45) == 0
    assert geometry.angle_index_of_theta_index(0) == 45
    # one angle neuron per θ
    assert sorted(geometry.angle_index_of_theta_index(np.arange(n)).tolist()) == list(range(n))


def test_readout_connects_all_r_of_one_theta(snn):
    syn = snn.synapses["hough_to_readout"]
    i, j = np.asarray(syn.i[:]), np.asarray(syn.j[:])
    assert len(i) == 3600
    np.testing.assert_array_equal(j, geometry.angle_index_of_theta_index(i // 40))


def test_angle_layers_are_one_group_each_and_their_synapses_cleanup_memory_and_self_excitation(snn):
    """One group per layer (read-out, clean-up, memory: 90 each) and one Synapses object per pair:
    read-out m → clean-up m (+1), read-out m' → clean-up m (-1) for every better-ranked m',
    clean-up m → memory m (+1) and → every other memory neuron (-2), memory m → memory m (+1)."""
    from loihi_constraints.compartment import role_of

    assert sorted(snn.groups) == ["cleanup", "hough", "input", "memory", "readout"]
    for layer, role in (("readout", "angle read-out"), ("cleanup", "clean-up"), ("memory", "memory")):
        assert len(snn.groups[layer]) == 90 and snn.groups[layer].name == f"hough_{layer}"
        assert role_of(snn.groups[layer]).startswith(role + ":")
    assert sorted(snn.synapses) == ["cleanup_to_memory", "hough_to_readout", "input_to_hough", "memory_self",
                                    "readout_to_cleanup"]
    rank = geometry.cleanup_priority_rank(90)
    expected = {"readout_to_cleanup": {}, "cleanup_to_memory": {}, "memory_self": {}}
    for m in range(90):
        expected["readout_to_cleanup"][(m, m)] = 1.0
        for better in np.nonzero(rank < rank[m])[0]:
            expected["readout_to_cleanup"][(int(better), m)] = -1.0
        for k in range(90):
            expected["cleanup_to_memory"][(m, k)] = 1.0 if k == m else -2.0
        expected["memory_self"][(m, m)] = 1.0
    for key, pairs in expected.items():
        syn = snn.synapses[key]
        assert syn.name == f"hough_{key}"
        built = {(int(i), int(j)): float(w) for i, j, w in zip(syn.i[:], syn.j[:], syn.w[:])}
        assert built == pairs, key


def test_cleanup_weights_leave_one_winner_for_any_active_set():
    """NumPy reference: for random active read-out sets, exactly the best-ranked member passes."""
    pre, post, w = geometry.cleanup_connections(90, 1.0, 1.0)
    weights = np.zeros((90, 90))
    weights[pre, post] = w
    rank = geometry.cleanup_priority_rank(90)
    assert sorted(rank.tolist()) == list(range(90))
    rng = np.random.default_rng(1)
    for size in (1, 2, 3, 5, 11, 40, 90):
        for _ in range(50):
            active = rng.choice(90, size, replace=False)
            spikes = np.zeros(90)
            spikes[active] = 1.0
            passing = np.nonzero(spikes @ weights > 0.5)[0]
            assert passing.tolist() == [active[np.argmin(rank[active])]]


def test_doubled_angle_average_is_the_plain_mean_away_from_the_wrap_and_wraps():
    assert geometry.doubled_angle_mean([10.0, 20.0]) == pytest.approx(15.0, abs=1e-9)
    assert geometry.doubled_angle_mean([89.0, -89.0]) == pytest.approx(-90.0, abs=1e-9)  # not 0
    assert geometry.doubled_angle_mean([88.0, -86.0, np.nan]) == pytest.approx(-89.0, abs=1e-9)
    assert np.isnan(geometry.doubled_angle_mean([np.nan]))
    raw = np.full(400, np.nan)
    raw[100:] = 30.0
    raw[300:] = 40.0
    out = geometry.doubled_angle_moving_average(raw, window=200, stride=20)
    assert len(out) == 20
    assert np.all(np.isnan(out[:5]))  # windows ending at 20..100 hold no sample
    assert out[5] == pytest.approx(30.0)
    # window [200, 400) at j = 19: 100 samples of 30° and 100 of 40°
    assert out[19] == pytest.approx(35.0, abs=1e-9)


def test_parameters_are_the_papers_and_refuse_bad_values(snn):
    p = HoughParameters()
    assert (p.dt_us, p.n_theta, p.n_r, p.r_bin_px, p.downsample_shift) == (50, 90, 40, 10.0, 2)
    assert p.hough_threshold == 20.0 * p.hough_weight
    assert p.moving_average_samples == 200 and p.output_stride_steps == 20
    lif = parameters_of(snn.groups["hough"])
    assert float(lif.tau_v / b2.us) == pytest.approx(150.0)  # decay of 3 steps: τ = 3·dt
    assert lif.v_th == 20.0
    assert list(snn.network.schedule) == list(LOIHI_SCHEDULE)
    for layer in ("hough", "readout", "cleanup", "memory"):
        assert parameters_of(snn.groups[layer]) is not None
    for layer in ("readout", "cleanup", "memory"):
        assert parameters_of(snn.groups[layer]).v_th == 0.5
    for name, syn in snn.synapses.items():
        assert parameters_of(syn) is not None, name
    with pytest.raises(HoughNetworkError, match="n_theta"):
        HoughParameters(n_theta=91)
    with pytest.raises(HoughNetworkError, match="dt"):
        HoughParameters(dt=12.5 * b2.us)
    with pytest.raises(HoughNetworkError, match="width"):
        SpikingHoughNetwork(0, 180)


# ---------------------------------------------------------------- the running network
def test_several_events_of_one_cell_in_one_step_all_count(snn):
    """21 events of one cell in one step fire its 90 Hough neurons (v = 21 > 20); 20 do not."""
    snn.reset()
    x, y = np.full(21, 121), np.full(21, 90)  # cell (30, 22)
    snn.feed(make_events(x, y, np.zeros(21, int), np.ones(21)))  # step 0
    snn.feed(make_events(x[:20], y[:20], np.full(20, 10 * DT_US), np.ones(20)))  # step 10
    run_steps(snn, 20)
    hough = spikes_by_step(snn.monitors["hough"])
    inputs = spikes_by_step(snn.monitors["input"])
    cell = 22 * 60 + 30
    assert inputs == {0: [cell], 10: [cell]}
    syn = snn.synapses["input_to_hough"]
    targets = sorted(np.asarray(syn.j[:])[np.asarray(syn.i[:]) == cell].tolist())
    assert list(hough) == [1] and hough[1] == targets and len(targets) == 90


def test_first_output_within_five_steps_of_a_line_appearing(burst_run):
    """Fig. 3: events → angle in 250 µs. Step 0 input, 1 Hough, 2 read-out, 3 clean-up, 4 memory."""
    spikes, (t_us, raw) = burst_run
    assert min(spikes["input"]) == 0
    assert min(spikes["hough"]) == 1
    assert min(spikes["readout"]) == 2
    assert min(spikes["cleanup"]) == 3
    first = min(spikes["memory"])
    assert first <= 5
    assert first == 4
    assert np.all(np.isnan(raw[:first])) and np.isfinite(raw[first])
    assert t_us[first] == 250  # ready at the end of step 4


def test_cleanup_picks_one_winner_when_several_readout_neurons_fire(burst_run):
    spikes, _ = burst_run
    readout, cleanup = spikes["readout"], spikes["cleanup"]
    rank = geometry.cleanup_priority_rank(90)
    assert max(len(v) for v in readout.values()) >= 5  # the test did drive several at once
    assert set(cleanup) == {s + 1 for s in readout}
    for step, active in readout.items():
        assert cleanup[step + 1] == [min(active, key=lambda m: rank[m])]


def test_memory_holds_the_last_angle_without_input(burst_run):
    spikes, (t_us, raw) = burst_run
    memory, cleanup = spikes["memory"], spikes["cleanup"]
    last_input_step = max(spikes["input"])
    last_winner_step = max(cleanup)
    assert last_winner_step < 20 and last_input_step == 0
    held = cleanup[last_winner_step]
    # one memory neuron every step from the first output to the end, the last winner from then on
    assert sorted(memory) == list(range(4, 300))
    assert all(len(v) == 1 for v in memory.values())
    assert all(memory[s] == held for s in range(last_winner_step + 1, 300))
    assert np.all(raw[last_winner_step + 1:] == geometry.angle_index_to_deg(held[0]))


def test_a_new_winner_overwrites_the_memory_at_once(snn):
    snn.reset()
    snn.feed(burst(30.0, t_us=0))
    second = burst(-60.0, t_us=100 * DT_US)

    def feed_second_line():  # every 1 ms, as the closed loop does; the line appears at step 100
        if snn.current_step == 100:
            snn.feed(second)

    operation = b2.NetworkOperation(feed_second_line, dt=1 * b2.ms, when="start")
    snn.network.add(operation)
    try:
        run_steps(snn, 200)
    finally:
        snn.network.remove(operation)
    memory = spikes_by_step(snn.monitors["memory"])
    cleanup = spikes_by_step(snn.monitors["cleanup"])
    assert all(len(v) == 1 for v in memory.values())  # never two stored angles
    assert min(s for s in cleanup if s > 100) == 103
    new = cleanup[max(cleanup)]
    assert memory[104] == cleanup[103]
    assert all(memory[s] == new for s in range(max(cleanup) + 1, 200))
    assert new != memory[99]  # the stored angle changed to the new line's winner


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, -60.0, 45.0, 88.0, -89.0, 89.5])
def test_estimate_of_a_static_line_within_2_degrees(snn, angle_deg):
    """Random events on a line through the centre (300 k events/s, 100 ms): the 1 kHz estimate,
    averaged over its last 50 ms, is within 2° (mod 180°) of the line's angle."""
    events = random_line_events(angle_deg, 300e3, 100_000, seed=int(angle_deg * 10) % 1000)
    t20, raw, t1, smooth = estimate_angles_snn(events, WIDTH, HEIGHT, network=snn)
    assert len(t20) == len(raw) and len(t1) == len(smooth) == len(raw) // 20
    assert np.all(np.diff(t1) == 1000) and np.all(np.diff(t20) == DT_US)
    late = smooth[len(smooth) // 2:]
    assert np.all(np.isfinite(late))
    error = axial_difference(geometry.doubled_angle_mean(late), angle_deg)
    assert abs(error) <= 2.0, f"estimate off by {error:.2f}°"
    assert np.all((smooth[np.isfinite(smooth)] >= -90.0) & (smooth[np.isfinite(smooth)] < 90.0))


def test_feeding_while_running_equals_the_offline_run(snn):
    """A network operation feeding each millisecond's events during one run gives the same raw
    output as estimate_angles_snn on the whole file (one code path), and late events enter next."""
    events = random_line_events(-20.0, 250e3, 20_000, seed=7)
    t20, raw, _, _ = estimate_angles_snn(events, WIDTH, HEIGHT, network=snn)
    t0_us = int(t20[0]) - DT_US
    snn.reset(t0_us=t0_us)
    t_us = np.asarray(events["t"])
    seen = []

    def every_millisecond():
        now_us = t0_us + snn.current_step * DT_US
        chunk = events[(t_us >= now_us) & (t_us < now_us + 1000)]
        snn.feed(chunk)
        seen.append(snn.smoothed_angle_deg())

    operation = b2.NetworkOperation(every_millisecond, dt=1 * b2.ms, when="start")
    snn.network.add(operation)
    try:
        run_steps(snn, len(raw))
    finally:
        snn.network.remove(operation)
    t_live, raw_live = snn.raw_output()
    np.testing.assert_array_equal(t_live, t20)
    np.testing.assert_array_equal(raw_live, raw)
    assert seen[0] is None and seen[-1] == pytest.approx(
        geometry.doubled_angle_mean(raw_live[len(raw_live) - 20 - 200:len(raw_live) - 20]), abs=1e-9)
    # an event for a step already computed enters at the next step
    before = snn.late_events
    snn.feed(make_events([121] * 21, [90] * 21, [0] * 21, [1] * 21))
    assert snn.late_events == before + 21


def test_feed_refuses_bad_events(snn):
    snn.reset()
    with pytest.raises(HoughNetworkError, match="x = 240 px is outside"):
        snn.feed(make_events([240], [0], [0], [1]))
    with pytest.raises(HoughNetworkError, match="horizon"):
        snn.feed(make_events([0], [0], [64 * DT_US + 1], [1]))
    with pytest.raises(HoughNetworkError, match="fields"):
        snn.feed(np.zeros(3))


def test_other_sensor_size_runs_and_estimates(target):
    """A 346×260 sensor (DAVIS346): 87×65 input cells; the output comes at step 4 and the estimate
    of a static line is within 2°."""
    net = build_vision_network(346, 260)
    assert net.n_cells == 87 * 65
    t20, raw, _, _ = estimate_angles_snn(burst(-30.0, width=346, height=260), 346, 260, network=net)
    assert np.isnan(raw[3]) and np.isfinite(raw[4])
    events = random_line_events(-30.0, 300e3, 60_000, seed=3, width=346, height=260)
    _, _, _, smooth = estimate_angles_snn(events, 346, 260, network=net)
    error = axial_difference(geometry.doubled_angle_mean(smooth[len(smooth) // 2:]), -30.0)
    assert abs(error) <= 2.0, f"estimate off by {error:.2f}°"


@pytest.mark.slow
def test_cython_and_numpy_targets_give_the_same_spikes(target):
    """The Cython implementation of the input buffer and the compiled network reproduce the NumPy
    target's output exactly (20 ms of a turning line at 500 k events/s). Compiles: minutes when cold."""
    rng = np.random.default_rng(11)
    t = np.sort(rng.integers(0, 20_000, 10_000))
    angle = np.deg2rad(1200.0 * t * 1e-6)
    s = rng.uniform(-160.0, 160.0, len(t))
    x, y = np.rint(119.5 + s * np.cos(angle)), np.rint(89.5 - s * np.sin(angle))
    inside = (x >= 0) & (x < WIDTH) & (y >= 0) & (y < HEIGHT)
    events = make_events(x[inside], y[inside], t[inside], np.ones(int(inside.sum())))
    outputs = {}
    for name in ("numpy", "cython"):
        configure_brian(name)
        net = SpikingHoughNetwork(WIDTH, HEIGHT, monitor_layers=("hough",))
        outputs[name] = estimate_angles_snn(events, WIDTH, HEIGHT, network=net), np.asarray(net.monitors["hough"].i[:])
    configure_brian(target)
    (numpy_out, numpy_hough), (cython_out, cython_hough) = outputs["numpy"], outputs["cython"]
    assert len(numpy_hough) > 1000
    np.testing.assert_array_equal(numpy_hough, cython_hough)
    for a, b in zip(numpy_out, cython_out):
        np.testing.assert_array_equal(a, b)


def test_building_the_network_keeps_the_callers_target(monkeypatch, tmp_path):
    """A caller that chose NumPy (the Loihi checker: it builds and runs nothing) keeps it: the
    network's constructor sets the project's cache, never the target (on Cython every code object
    of the build compiles, minutes on a cold cache)."""
    import brian2 as b2

    import models.brian_setup as setup
    from models.vision.hough_snn import SpikingHoughNetwork

    previous = (b2.prefs.codegen.target, b2.prefs.codegen.runtime.cython.cache_dir)
    monkeypatch.delenv("NEURODRONE_TARGET", raising=False)  # a user's shell: configure_brian() would pick Cython
    monkeypatch.setattr(setup, "CACHE_DIR", tmp_path)
    monkeypatch.setattr("models.vision.hough_snn.CACHE_DIR", tmp_path)
    try:
        b2.prefs.codegen.target = "numpy"
        b2.prefs.codegen.runtime.cython.cache_dir = None  # as in a process that never configured Brian2
        SpikingHoughNetwork(width=24, height=18)
        assert b2.prefs.codegen.target == "numpy"
        assert b2.prefs.codegen.runtime.cython.cache_dir == str(tmp_path / "cython")
    finally:
        b2.prefs.codegen.target, b2.prefs.codegen.runtime.cython.cache_dir = previous
