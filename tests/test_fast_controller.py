"""The spiking PD on the compiled kernel against Brian2: every spike of every group, every weight.

Both engines run the same network (:mod:`models.control.controller_snn`) on the same host inputs, in the
adaptation experiment's loop (plant, encoder, set points, the 125 g weight), long enough for both
reward populations to fire and both plastic pathways to move. Brian2 runs on the suite's target
(NumPy unless ``NEURODRONE_TARGET`` says otherwise): on this network it adds the same numbers in
the same order per target neuron as the Cython code (one-hot inputs; the layers with several
inputs per step receive integers), so the comparison is exact on either.
"""

import brian2 as b2
import numpy as np
import pytest

from models.experiments import adaptation as ad
from models.control.controller_snn import build_controller_network
from models.engine.fast_controller import FastPDController, compile_controller
from models.engine.common import FastEngineError
from plant.rig import PAPER_EXTRA_MASS_KG

GROUPS = ["error", "rate", "tonic", "sum", "command", "r_plus", "r_minus", "ff_plus", "ff_minus", "b", "f"]
#: Long enough for R+ (error above 2°) and, after the set point changes sign, R− to fire.
TRIAL = dict(set_points_deg=(20.0, -30.0), segment_s=0.12, lead_in_s=0.0)


@pytest.fixture(scope="module")
def both_trials():
    from models.brian_setup import configure_brian

    configure_brian()
    reference = build_controller_network()
    monitors = {key: b2.SpikeMonitor(reference.groups[key], name=f"test_spikes_{key}") for key in GROUPS}
    reference.network.add(*monitors.values())
    fast = FastPDController(record_groups=GROUPS)
    trace_ref = ad.run_snn_trial(PAPER_EXTRA_MASS_KG,
                                 controller=reference, **TRIAL)
    trace_fast = ad.run_snn_trial(PAPER_EXTRA_MASS_KG,
                                  controller=fast, **TRIAL)
    spikes = {key: (np.asarray(monitors[key].i), np.asarray(monitors[key].t / b2.second)) for key in GROUPS}
    return reference, fast, trace_ref, trace_fast, spikes


@pytest.mark.parametrize("group", GROUPS)
def test_every_spike_of_every_group_equals_brian2(both_trials, group):
    _, fast, _, _, spikes = both_trials
    index, t_s = spikes[group]
    fast_index, fast_step = fast.spikes_of(group)
    assert len(fast_index) == len(index)
    assert np.array_equal(fast_index, index)
    assert np.allclose(fast_step * fast.compiled.dt_s, t_s, rtol=0, atol=1e-9)


def test_the_trial_exercises_the_reward_channel(both_trials):
    _, _, trace, _, spikes = both_trials
    assert len(spikes["r_plus"][0]) >= 2 and len(spikes["r_minus"][0]) >= 1
    assert trace.w_plus.max() >= 2 and trace.w_minus.min() <= -1


def test_weights_commands_and_plant_equal_brian2(both_trials):
    reference, fast, trace_ref, trace_fast, _ = both_trials
    for key in ("ff_plus_b", "ff_minus_b"):  # every plastic weight at the end
        name = reference.synapses[key].name
        assert np.array_equal(np.asarray(reference.synapses[key].w), fast.plastic_weights()[name])
    assert np.array_equal(trace_ref.w_plus, trace_fast.w_plus) and np.array_equal(trace_ref.w_minus, trace_fast.w_minus)
    assert np.allclose(trace_ref.w_t_s, trace_fast.w_t_s, rtol=0, atol=1e-12)
    assert np.array_equal(trace_ref.u, trace_fast.u)
    assert np.array_equal(trace_ref.roll_deg, trace_fast.roll_deg)
    assert np.array_equal(trace_ref.b_count, trace_fast.b_count)
    assert np.allclose(trace_ref.b_t_s, trace_fast.b_t_s, rtol=0, atol=1e-12)
    assert np.array_equal(trace_ref.r_plus_t_s, trace_fast.r_plus_t_s)
    for key in ("sum", "command", "r_plus", "r_minus", "b", "f"):  # the voltages at the end
        g = fast._gid[key]
        lo, hi = fast.compiled.groups[g, 0], fast.compiled.groups[g, 1]
        assert np.array_equal(np.asarray(reference.groups[key].v), fast._v[lo:hi]), key


def test_the_host_interface_is_the_base_classs():
    """Inside host operations (where the loop reads them) both engines answer the same."""
    answers = {}

    def host_of(controller, seen):
        def host():
            seen.append((controller.command_index(), controller.command(-1.0), controller.b_count_now(),
                         controller.feed_forward_now(), controller.input_indices()))
            controller.set_input(np.radians(2.0 * len(seen) - 5.0), np.radians(10.0 - len(seen)))
        return host

    for engine in ad.ENGINES:
        controller = ad.build_controller(engine=engine, record=False)
        controller.add_host_operation(host_of(controller, answers.setdefault(engine, [])))
        controller.run(0.006)
    assert answers["fast"] == answers["brian2"]
    assert len(answers["fast"]) == 6 and answers["fast"][-1][0] >= 0


def test_a_network_without_plasticity_runs_too():
    fast = FastPDController(adaptive=False, record=False)
    fast.set_input(np.radians(3.0), 0.0)
    fast.run(0.01)
    assert fast.command() == fast.expected_command(np.radians(3.0), 0.0)


def test_compile_refuses_what_the_kernel_does_not_execute():
    from models.brian_setup import configure_brian
    from loihi_constraints.compartment import LOIHI_SCHEDULE, lif_group, lif_synapses

    configure_brian()
    dt = 0.25 * b2.ms
    a = lif_group(2, "refuse_a", v_th=0.5, dt=dt, tau_v=1 * b2.ms)
    b = lif_group(2, "refuse_b", v_th=0.5, dt=dt, tau_v=1 * b2.ms, extra_equations="x : 1")
    other = lif_synapses(a, b, "refuse_other", weight=1.0, plastic=True, extra_on_pre="w = w * 2")
    net = b2.Network(a, b, other)
    net.schedule = list(LOIHI_SCHEDULE)
    with pytest.raises(FastEngineError, match="refuse_other"):
        compile_controller(net)
    delayed = lif_synapses(a, b, "refuse_delayed", weight=1.0, delay_steps=0)
    delayed.delay = 1 * b2.ms
    net = b2.Network(a, b, delayed)
    net.schedule = list(LOIHI_SCHEDULE)
    with pytest.raises(FastEngineError, match="refuse_delayed"):
        compile_controller(net)
    odd = b2.NeuronGroup(2, "dv/dt = -v / (3*ms) : 1", threshold="v > 1", reset="v = 0", dt=dt, name="refuse_odd")
    net = b2.Network(odd)
    net.schedule = list(LOIHI_SCHEDULE)
    with pytest.raises(FastEngineError, match="refuse_odd"):
        compile_controller(net)
    lasting = lif_group(2, "refuse_current", v_th=0.5, dt=dt, tau_v=1 * b2.ms, tau_u=1 * b2.ms)
    net = b2.Network(a, lasting, lif_synapses(a, lasting, "refuse_into_current", weight=1.0))
    net.schedule = list(LOIHI_SCHEDULE)
    with pytest.raises(FastEngineError, match="refuse_current.*decaying current"):
        compile_controller(net)


def test_adaptation_engines_are_a_configuration_value():
    assert ad.ENGINES[0] == "fast"
    assert isinstance(ad.build_controller(record=False), FastPDController)
    with pytest.raises(ad.AdaptationError, match="engine"):
        ad.build_controller(engine="loihi")


@pytest.mark.parametrize("path", ["encoder", pytest.param("snn", marks=pytest.mark.slow)])
def test_closed_loop_with_the_spiking_pd_equals_brian2(path):
    """The closed loop (spiking PD on the drone's encoder, or behind the spiking vision) on both
    engines: every 1 kHz trace equal; the fast parts run no Brian2 controller network."""
    from models.brian_setup import configure_brian
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, build_parts, run_closed_loop
    from models.engine.fast_vision import build_fast_parts

    configure_brian()
    disk = DiskSpec(kind="constant", speed_deg_s=600.0, spin_up_s=0.0) if path == "snn" else DiskSpec()
    config = ClosedLoopConfig(path=path, controller="snn_pd", disk=disk, duration_s=0.08, seed=3,
                              extra_mass_kg=PAPER_EXTRA_MASS_KG)
    result_b = run_closed_loop(config, parts=build_parts(config))
    parts_f = build_fast_parts(config)
    assert isinstance(parts_f.controller.controller, FastPDController)
    result_f = run_closed_loop(config, parts=parts_f)
    for name in result_b.TRACE_NAMES:
        np.testing.assert_array_equal(getattr(result_f, name), getattr(result_b, name), err_msg=name)
    assert np.count_nonzero(result_b.command_u) > 40
    assert parts_f.controller.controller.step == 4 * 80
