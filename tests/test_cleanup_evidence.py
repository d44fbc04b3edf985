"""Tests of the evidence clean-up of the spiking Hough network (``cleanup_rule="evidence"``).

The clean-up picks, each step, the angle with the most votes: the Hough spikes of the newest step
and the read-out spikes of the ``evidence_window_steps - 1`` steps before, within
``±evidence_half_width`` angles, twice within ``±evidence_inner_half_width``
(:func:`models.vision.hough_geometry.evidence_cleanup_connections`), the better ruler rank among equals.
The reference here is that rule written directly in NumPy (``expected_winners``), independently of
the connection matrices; the network (executed by the compiled kernel, spike for spike equal to
Brian2, which one test checks again here on Brian2's NumPy target) must match it spike for spike.
One 240×180 evidence network is built per module (and checked against Loihi's limits, about 10 s).
The ruler clean-up (the default) is tested in tests/test_hough_snn.py; the evidence rule's accuracy
sweep against the CPU baseline is the slow test in tests/test_vision_accuracy.py.
"""

import os

import numpy as np
import pytest

b2 = pytest.importorskip("brian2")

from models.vision import hough_geometry as geometry  # noqa: E402
from models.brian_setup import configure_brian  # noqa: E402
from models.engine.fast_vision import FastHoughNetwork, brian2_layer_spikes, estimate_angles_fast  # noqa: E402
from models.vision.hough_snn import HoughNetworkError, HoughParameters, SpikingHoughNetwork  # noqa: E402
from loihi_constraints.compartment import LOIHI_SCHEDULE, parameters_of  # noqa: E402
from plant.angles import axial_difference  # noqa: E402
from plant.events import make_events  # noqa: E402
from horizon_events import static_line_events  # noqa: E402

WIDTH, HEIGHT = 240, 180
DT_US = 50
LAYERS = ("input", "hough", "readout", "cleanup", "memory")
EVIDENCE = HoughParameters(cleanup_rule="evidence")


# ---------------------------------------------------------------- the rule, written directly
def expected_winners(hough_index, hough_step, n_steps, n_theta=90, n_r=40, half_width=4, window_steps=6,
                     inner_half_width=2):
    """Clean-up winner of each step from the Hough layer's spikes, by the rule itself.

    Votes for angle m counted at step t (the levels' step): the Hough spikes of step t - 1 in the θ
    columns of angles m - k .. m + k, plus one vote per angle of that window whose θ column fired
    at all in each of the steps t - 2 .. t - window_steps; every vote counts twice from the angles
    m - inner .. m + inner. The winner fires at step t + 1: the angle with the most votes (capped
    at ``(2k + 1 + 2·inner + 1) · window_steps``), ties to the better ruler rank; its clean-up
    neuron is ``(votes - 1) · n_theta + m``.

    Returns
    -------
    dict
        ``{step: clean-up neuron}`` for every step before ``n_steps`` with a winner. Its attribute
        ``ties`` (a set) holds the steps whose winner won a tie on the ruler's rank.
    """
    angle = geometry.angle_index_of_theta_index(np.asarray(hough_index) // n_r, n_theta)
    counts = np.zeros((n_steps + 2, n_theta))
    np.add.at(counts, (np.asarray(hough_step), angle), 1)
    active = counts > 0
    rank = geometry.cleanup_priority_rank(n_theta)
    cap = (2 * half_width + 1 + (2 * inner_half_width + 1 if inner_half_width >= 0 else 0)) * window_steps
    out = _Winners()
    for t in range(1, n_steps - 1):  # winners of steps 2 .. n_steps - 1
        per_angle = counts[t - 1].copy()
        for back in range(2, window_steps + 1):
            if t - back >= 0:
                per_angle += active[t - back]
        votes = sum((1 + (abs(d) <= inner_half_width)) * np.roll(per_angle, -d)
                    for d in range(-half_width, half_width + 1))
        votes = np.minimum(votes, cap)
        if votes.max() <= 0:
            continue
        candidates = np.flatnonzero(votes == votes.max())
        best = min(candidates, key=lambda m: rank[m])
        if len(candidates) > 1:
            out.ties.add(t + 1)
        out[t + 1] = int((votes[best] - 1) * n_theta + best)
    return out


class _Winners(dict):
    """``{step: clean-up neuron}`` with the set ``ties`` of the steps decided by the ruler's rank."""

    def __init__(self):
        super().__init__()
        self.ties = set()


def by_step(index, steps):
    out = {}
    for i, s in zip(index, steps):
        out.setdefault(int(s), []).append(int(i))
    return out


def line_events(angle_deg, rate_hz, t_from_us, t_to_us, seed):
    """Events at random points of a static line through the centre, uniform random times."""
    return static_line_events(angle_deg, rate_hz, t_from_us, t_to_us, seed, width=WIDTH, height=HEIGHT)


def line_burst(angle_deg, t_us=0, repeat=3):
    """Every pixel of a line through the centre at once (``repeat`` events each)."""
    s = np.arange(-400.0, 400.0, 1.0)
    a = np.deg2rad(angle_deg)
    x = np.rint((WIDTH - 1) / 2.0 + s * np.cos(a)).astype(int)
    y = np.rint((HEIGHT - 1) / 2.0 - s * np.sin(a)).astype(int)
    inside = (x >= 0) & (x < WIDTH) & (y >= 0) & (y < HEIGHT)
    pixels = np.unique(np.stack([x[inside], y[inside]], axis=1), axis=0)
    x, y = np.repeat(pixels[:, 0], repeat), np.repeat(pixels[:, 1], repeat)
    return make_events(x, y, np.full(len(x), t_us), np.ones(len(x)))


def run_fast(net, events, n_steps, period=20):
    """Feed 1 ms (``period`` steps) of events at a time and compute it, as the closed loop does."""
    net.reset()
    t = events["t"]
    for first in range(0, n_steps, period):
        chunk = events[(t >= first * DT_US) & (t < (first + period) * DT_US)]
        if len(chunk):
            net.feed(chunk)
        net.advance(min(period, n_steps - first))
    return {layer: net.layer_spikes(layer) for layer in LAYERS}


# ---------------------------------------------------------------- the connections alone (NumPy)
def simulate_angle_layers(connections, layout, hough_spikes_per_step, n_r, readout_pre, readout_post):
    """Memoryless threshold-0.5 layers driven by given Hough spikes, from the connection lists.

    Returns the clean-up's active neurons per step (list of arrays).
    """
    from scipy import sparse

    size = layout["any"][1]
    start = {name: first for name, (first, _) in layout.items()}
    routes = {"history_to_history": ("history", "history"), "history_to_levels": ("history", "levels"),
              "awake_self": ("awake", "awake"), "awake_to_levels": ("awake", "levels"),
              "levels_to_winners": ("levels", "cleanup"), "levels_to_any": ("levels", "any")}
    pre = np.concatenate([connections[k][0] + start[a] for k, (a, _) in routes.items()])
    post = np.concatenate([connections[k][1] + start[b] for k, (_, b) in routes.items()])
    w = np.concatenate([connections[k][2] for k in routes])
    angles_w = sparse.csr_matrix((w, (pre, post)), shape=(size, size))
    h_pre, h_post, h_w = connections["hough_to_levels"]
    n_hough = len(readout_pre)
    hough_w = sparse.csr_matrix((np.concatenate([h_w, np.ones(n_hough)]),
                                 (np.concatenate([h_pre, readout_pre]),
                                  np.concatenate([h_post + start["levels"], readout_post]))),
                                shape=(n_hough, size))
    fired = np.zeros(size, bool)
    previous_hough = np.zeros(n_hough)
    out = []
    for step, hough in enumerate(hough_spikes_per_step):
        v = angles_w.T @ fired.astype(float) + hough_w.T @ previous_hough
        if step == 0:
            v[layout["awake"][0]] += 1.0  # an input event of the step before wakes it
        fired = v > 0.5
        winners = np.flatnonzero(fired[slice(*layout["cleanup"])])
        assert fired[layout["any"][0]] == (len(winners) > 0)  # *any* fires exactly with a winner
        out.append(winners)
        previous_hough = np.zeros(n_hough)
        np.add.at(previous_hough, hough, 1.0)
    return out


@pytest.mark.parametrize("n_theta, n_r, half_width, window_steps, inner",
                         [(12, 3, 1, 3, -1), (12, 2, 2, 1, 0), (12, 3, 2, 3, 1), (90, 40, 4, 6, 2)])
def test_connections_leave_exactly_the_angle_with_most_votes(n_theta, n_r, half_width, window_steps, inner):
    """Random Hough activity (seeded) through the connection lists: one winner per step, the rule's."""
    rng = np.random.default_rng(n_theta + half_width + window_steps + inner)
    connections = geometry.evidence_cleanup_connections(n_theta, n_r, half_width, window_steps, inner)
    levels = geometry.evidence_levels(half_width, window_steps, inner)
    rows = max(window_steps - 1, 1)
    layout = {"history": (0, rows * n_theta), "levels": (rows * n_theta, (rows + levels) * n_theta)}
    layout["cleanup"] = (layout["levels"][1], layout["levels"][1] + levels * n_theta)
    layout["awake"] = (layout["cleanup"][1], layout["cleanup"][1] + 1)
    layout["any"] = (layout["awake"][1], layout["awake"][1] + 1)
    readout_pre, readout_post = geometry.readout_connections(n_theta, n_r)
    n_steps = 60 if n_theta == 90 else 300
    hough_steps = []
    for step in range(n_steps):
        # a cluster of active θ around a drifting centre, plus now and then a stray one, and silent
        # steps; none at step 0 (the Hough layer answers one step after the input)
        if step % 17 == 5 or step == 0:
            hough_steps.append(np.zeros(0, np.int64))
            continue
        centre = (step // 7) % n_theta
        k = (centre + rng.integers(-3, 4, rng.integers(1, 8))) % n_theta
        if rng.random() < 0.2:
            k = np.append(k, rng.integers(n_theta))
        hough_steps.append(k * n_r + rng.integers(0, n_r, len(k)))
    winners = simulate_angle_layers(connections, layout, hough_steps, n_r, readout_pre, readout_post)
    index = np.concatenate(hough_steps)
    steps = np.concatenate([np.full(len(h), s) for s, h in enumerate(hough_steps)])
    expected = expected_winners(index, steps, n_steps, n_theta, n_r, half_width, window_steps, inner)
    assert all(len(w) <= 1 for w in winners)
    got = {s: int(w[0]) for s, w in enumerate(winners) if len(w)}
    assert len(got) > n_steps // 2  # the test drove the layers
    assert len([s for s in expected.ties if s < n_steps]) >= 5  # ... and it had ties for the ruler to break
    assert got == {s: w for s, w in expected.items() if s < n_steps}


def test_levels_and_weights_are_small_integers():
    """Loihi: every weight an integer in [-83, 2] for the default window (8-bit with sign)."""
    connections = geometry.evidence_cleanup_connections(90, 40, 4, 6, 2)
    weights = np.concatenate([c[2] for c in connections.values()])
    np.testing.assert_array_equal(weights, np.rint(weights))
    assert geometry.evidence_levels(4, 6, 2) == (9 + 5) * 6 == 84
    assert weights.min() == -83 and weights.max() == 2


def test_memory_overwrite_by_own_winner_and_any():
    """Every (stored, winner) case through the memory's weights: exactly the new winner (or the held
    angle when there is none) passes the 0.5 threshold."""
    n, levels = 6, 3
    parts = geometry.evidence_memory_connections(n, levels, 3.0, 2.0)
    pre, post, w = parts["cleanup_to_memory"]
    assert np.all(post == pre % n) and np.all(w == 3.0)
    for stored in range(n):
        for winner in [None] + [(l, m) for l in range(levels) for m in range(n)]:
            v = np.zeros(n)
            v[stored] += 1.0  # self-excitation, weight 1
            if winner is not None:
                index = winner[0] * n + winner[1]
                v[post[pre == index]] += w[pre == index]
                v[parts["any_to_memory"][1]] += parts["any_to_memory"][2]
            expected = stored if winner is None else winner[1]
            assert np.flatnonzero(v > 0.5).tolist() == [expected]


def test_the_ruler_stays_the_default():
    """The paper-sized ruler clean-up is the default; the evidence rule is a choice."""
    p = HoughParameters()
    assert p.cleanup_rule == "ruler" and p.as_dict()["cleanup_rule"] == "ruler"
    assert (p.memory_input_weight, p.evidence_memory_input_weight) == (1.0, 3.0)
    assert EVIDENCE.cleanup_rule == "evidence"


def test_bad_cleanup_parameters_are_refused_with_their_name():
    with pytest.raises(geometry.HoughGeometryError, match="inner_half_width in -1..half_width"):
        geometry.evidence_cleanup_connections(90, 40, 2, 6, 3)
    with pytest.raises(HoughNetworkError, match=r"cleanup_rule: must be one of ruler, evidence \(got 'votes'\)"):
        HoughParameters(cleanup_rule="votes")
    with pytest.raises(HoughNetworkError, match=r"evidence_half_width: must be <= 44 \(n_theta 90\) \(got 45\)"):
        HoughParameters(evidence_half_width=45)
    with pytest.raises(HoughNetworkError, match=r"evidence_window_steps: must be an integer >= 1 \(got 0\)"):
        HoughParameters(evidence_window_steps=0)
    with pytest.raises(HoughNetworkError, match="evidence_inner_half_width: must be an integer in -1..evidence_half_w"):
        HoughParameters(evidence_inner_half_width=5)


# ---------------------------------------------------------------- the network (compiled kernel)
@pytest.fixture(scope="module")
def fast():
    configure_brian()
    return FastHoughNetwork(WIDTH, HEIGHT, params=EVIDENCE, monitor_layers=LAYERS[:-1])


def test_network_layout_and_memory_inputs(fast):
    """One group per layer: the read-out and its 4 delayed copies, 84 vote levels and 84 clean-up
    levels of 90 angles, the memory, the awake and the any neuron; the memory hears exactly every
    clean-up winner (l, m) → memory m (+3), any → every memory neuron (-2), memory m → itself (+1)."""
    levels = geometry.evidence_levels(4, 6, 2)
    assert levels == 84
    sizes = {"readout": 90, "delayed": 4 * 90, "levels": 84 * 90, "cleanup": 84 * 90, "memory": 90, "awake": 1,
             "any": 1}
    assert {layer: len(fast.groups[layer]) for layer in sizes} == sizes
    assert sorted(fast.groups) == sorted([*sizes, "input", "hough"])
    for layer in sizes:
        assert parameters_of(fast.groups[layer]).v_th == 0.5
    assert list(fast.network.schedule) == list(LOIHI_SCHEDULE)
    assert sorted(fast.synapses) == ["any_to_memory", "awake_self", "awake_to_levels", "cleanup_to_memory",
                                     "delayed_to_delayed", "delayed_to_levels", "hough_to_levels", "hough_to_readout",
                                     "input_to_awake", "input_to_hough", "levels_to_any", "levels_to_cleanup",
                                     "memory_self", "readout_to_delayed", "readout_to_levels"]
    for name, syn in fast.synapses.items():
        assert parameters_of(syn) is not None, name
        built = {(int(i), int(j)) for i, j in zip(syn.i[:], syn.j[:])}
        assert len(built) == len(syn.i[:]), name  # no duplicate pair
    into_memory = {}
    for key in ("cleanup_to_memory", "any_to_memory", "memory_self"):
        syn = fast.synapses[key]
        into_memory.update({(key, int(i), int(j)): float(w) for i, j, w in zip(syn.i[:], syn.j[:], syn.w[:])})
    expected = {}
    for m in range(90):
        expected[("memory_self", m, m)] = 1.0
        expected[("any_to_memory", 0, m)] = -2.0
        for level in range(levels):
            expected[("cleanup_to_memory", level * 90 + m, m)] = 3.0
    assert into_memory == expected
    # the delayed copies: read-out m → copy 1 of m, copy d of m → copy d + 1 of m
    chain = {(int(i), int(j)) for i, j in zip(fast.synapses["readout_to_delayed"].i[:],
                                               fast.synapses["readout_to_delayed"].j[:])}
    assert chain == {(m, m) for m in range(90)}
    chain = {(int(i), int(j)) for i, j in zip(fast.synapses["delayed_to_delayed"].i[:],
                                               fast.synapses["delayed_to_delayed"].j[:])}
    assert chain == {(d * 90 + m, (d + 1) * 90 + m) for d in range(3) for m in range(90)}


def test_loihi_checker_accepts_the_evidence_network(fast):
    """python -m loihi_constraints's check: fits one chip of the Kapoho Bay, 25 cores (ruler: 5),
    the paper's 5 steps (250 µs), 19,262 compartments and every synapse counted."""
    from loihi_constraints import check

    result = check(fast, board="kapoho_bay_2", label="vision")
    assert result.fits, result.errors
    assert result.chips_used == 1 and result.cores_used == 25
    assert result.latency_steps == 5 and result.latency_us == pytest.approx(250.0)
    rows = result.core_table()
    assert sum(r["resources"]["compartments"]["used"] for r in rows) == 3600 + (5 + 84 + 84 + 1) * 90 + 2
    assert sum(r["synapses"] for r in rows) == sum(len(s.i[:]) for s in fast.synapses.values())


@pytest.fixture(scope="module")
def burst_run(fast):
    """A line at 30° appearing at once at t = 0, then 300 silent steps."""
    return run_fast(fast, line_burst(30.0), 300)


def test_first_output_within_five_steps_of_a_line_appearing(burst_run, fast):
    """Fig. 3's 250 µs: step 0 input, 1 Hough, 2 votes, 3 clean-up, 4 memory (ready at 250 µs)."""
    spikes = {k: by_step(*v) for k, v in burst_run.items()}
    assert (min(spikes["input"]), min(spikes["hough"]), min(spikes["cleanup"]), min(spikes["memory"])) == (0, 1, 3, 4)
    t_us, raw = fast.raw_output()
    assert np.all(np.isnan(raw[:4])) and np.isfinite(raw[4]) and t_us[4] == 250
    # A whole line in one step fires the Hough columns of 35-90 θ at once (the layer cannot place a
    # one-step burst; the ruler clean-up was as arbitrary there), so the first angle is checked
    # against the rule, not against the line.
    expected = expected_winners(*burst_run["hough"], 300)
    assert by_step(*burst_run["cleanup"]) == {s: [w] for s, w in expected.items() if s < 300}
    assert raw[4] == geometry.angle_index_to_deg(expected[3] % 90)


def test_memory_holds_the_last_angle_without_input(burst_run):
    spikes = {k: by_step(*v) for k, v in burst_run.items()}
    memory, cleanup = spikes["memory"], spikes["cleanup"]
    last = max(cleanup)
    assert last < 20  # the votes of one burst last the window (6 steps) and no more
    assert sorted(memory) == list(range(4, 300))
    assert all(len(v) == 1 for v in memory.values())
    held = cleanup[last][0] % 90
    assert all(memory[s] == [held] for s in range(last + 1, 300))


def test_spikes_follow_the_rule_on_a_line_that_jumps(fast):
    """300 k events/s on a line at 20°, then at -70° from step 200: winners are the rule's, spike for spike."""
    events = np.concatenate([line_events(20.0, 300e3, 0, 200 * DT_US, seed=1),
                             line_events(-70.0, 300e3, 200 * DT_US, 400 * DT_US, seed=2)])
    spikes = run_fast(fast, events, 400)
    hough_index, hough_step = spikes["hough"]
    expected = expected_winners(hough_index, hough_step, 400)
    cleanup = by_step(*spikes["cleanup"])
    assert all(len(v) == 1 for v in cleanup.values())
    assert {s: v[0] for s, v in cleanup.items()} == expected
    memory = by_step(*spikes["memory"])
    assert all(len(v) == 1 for v in memory.values())
    # the new line is stored one step after each winner: memory(s + 1) = winner(s)
    for s, v in cleanup.items():
        if s + 1 in memory:
            assert memory[s + 1] == [v[0] % 90]
    late = [memory[s][0] for s in range(260, 400)]
    err = axial_difference(geometry.angle_index_to_deg(np.array(late)), -70.0)
    # every estimate within one angle neuron (2°) of the line, 1.5° on average (the ruler clean-up:
    # 4.7° on average, up to 10°)
    assert np.max(np.abs(err)) <= 2.0
    assert np.mean(np.abs(err)) <= 1.5


@pytest.mark.parametrize("angle_deg", [0.0, 45.0, -60.0, 89.0, -89.0])
def test_raw_estimate_of_a_static_line_is_within_the_grid(fast, angle_deg):
    """300 k events/s for 60 ms: the raw 20 kHz estimates of the last 40 ms are within one angle
    neuron (2°) of the line on average and 99 % within three (6°), across the ±90° wrap (measured
    0.1-1.4° and 2-5°; the ruler clean-up: 2.7-5.5° and 6-13°)."""
    events = line_events(angle_deg, 300e3, 0, 60_000, seed=int(abs(angle_deg)) + 7)
    t20, raw, _, _ = estimate_angles_fast(events, WIDTH, HEIGHT, network=fast)
    late = raw[t20 > t20[0] + 20_000]
    err = np.abs(axial_difference(late, angle_deg))
    assert np.all(np.isfinite(late))
    assert np.mean(err) <= 2.0
    assert np.percentile(err, 99) <= 6.0


def test_brian2_gives_the_same_spikes_as_the_kernel(burst_run):
    """The description is Brian2's: one short run of the burst on Brian2 (NumPy target), every spike equal."""
    previous = b2.prefs.codegen.target
    configure_brian(os.environ.get("NEURODRONE_TARGET", "numpy"))
    try:
        snn = SpikingHoughNetwork(WIDTH, HEIGHT, params=EVIDENCE, monitor_layers=LAYERS[:-1])
        snn.feed(line_burst(30.0))
        snn.network.run(60 * DT_US * b2.us)
    finally:
        b2.prefs.codegen.target = previous
    for layer in LAYERS:
        index_b, step_b = brian2_layer_spikes(snn, layer)
        index_f, step_f = burst_run[layer]
        keep = step_f < 60
        np.testing.assert_array_equal(step_b, step_f[keep])
        np.testing.assert_array_equal(index_b, index_f[keep])

