"""The checker on networks written as Brian2 users write them (tests/brian2_networks.py).

Each verdict is checked: fits; refused, naming the group and the term that Loihi cannot express;
or (plasticity) what the learning check says. Through the command line's own builder call, so
that identifiers resolve in the builder's local variables as ``run()`` would resolve them.
"""

import re

import numpy as np
import pytest

import brian2_networks
from loihi_constraints import chip
from loihi_constraints.checker import check_description
from loihi_constraints.cli import _run_builder, main
from loihi_constraints.describe import describe_network


@pytest.fixture(scope="module", autouse=True)
def numpy_target(numpy_brian_target):
    """Nothing here runs: the NumPy target (see conftest.py)."""


def checked(name, **kwargs):
    built, namespace = _run_builder(getattr(brian2_networks, name), name, kwargs)
    return check_description(describe_network(built, label=name, namespace=namespace))


def cx(result):
    """Brian2 numbers automatic names across builds: the (one) compartment group's name."""
    (group,) = result.description.compartment_groups
    return group.name


def refusals(result):
    return [(f["group"], f["value"], f["message"]) for f in result.findings if f["resource"] == "inexpressible"]


def test_poisson_onto_plain_leaky_neurons_fits():
    result = checked("poisson_leaky")
    assert result.fits and refusals(result) == []
    g = result.description.groups[cx(result)]
    assert not g.is_input and g.n == 10
    np.testing.assert_allclose(g.tau_v_s, 20e-3)
    np.testing.assert_allclose(g.v_th, 1.0)
    (inputs,) = result.description.input_groups
    assert inputs.is_input and result.host_io["per_input"][inputs.name]["mean_per_step"] == pytest.approx(100 * 20 * 1e-4)
    syn = result.description.synapses[0]
    np.testing.assert_allclose(np.unique(syn.w), [0.05, 0.06, 0.07, 0.08])
    assert int(result.quantization.groups[cx(result)].decay_v[0]) == round(4096 * (1 - np.exp(-0.1 / 20)))


def test_classic_cuba_is_refused_for_its_two_current_time_constants():
    result = checked("cuba")
    assert not result.fits
    (group, term, message), = refusals(result)
    assert group == cx(result) and term == "ge + gi"
    assert "two currents with different time constants" in message and "dendritic join" in message


def test_cuba_with_one_time_constant_fits_with_a_decaying_current():
    result = checked("cuba_one_current")
    assert refusals(result) == []
    g = result.description.groups[cx(result)]
    np.testing.assert_allclose(g.tau_u_s, 5e-3)
    np.testing.assert_allclose(g.v_th, 10e-3)  # v read as v - v_r: threshold -50 mV - (-60 mV)
    assert not [f for f in result.findings if f["resource"] == "weights_zeroed"]  # 1.62 mV·dt/τ still has 3+ bits
    q = result.quantization.groups[cx(result)]
    assert int(q.decay_u[0]) == round(4096 * (1 - np.exp(-0.1 / 5)))  # δu < 4096: the current has memory
    # shifted rest: the leak's target El - v_r = 11 mV becomes the bias, (11 mV / τ)·τ(1 - e^(-dt/τ)) per step
    np.testing.assert_allclose(g.bias, 11e-3 * (1 - np.exp(-0.1 / 20)), rtol=1e-9)


def test_140_cores_of_plain_leaky_neurons_need_two_chips():
    result = checked("many_leaky")
    assert result.fits and result.cores_used == 140 and result.chips_used == 2


def test_conductance_exponential_run_regularly_and_subtractive_reset_are_refused_by_name():
    expected = {
        "coba": ("-ge*v/taum", "conductance"),
        "exponential_if": ("exp(v/DeltaT)", "non-linear"),
        "run_regularly_noise": ("_run_regularly", "run_regularly"),
        "subtractive_reset": ("v -= 1", "reset"),
    }
    for name, (term, why) in expected.items():
        result = checked(name)
        found = refusals(result)
        assert not result.fits, name
        assert any(g == cx(result) and term in str(t) and why in m for g, t, m in found), (name, found)


def test_a_synaptic_addition_that_reads_the_target_voltage_is_refused_by_name():
    """The second statement of ``on_pre`` is read too: ``v_post += 0.5*v_post`` is no stored weight."""
    result = checked("voltage_dependent_synapse")
    found = refusals(result)
    assert not result.fits
    assert any("0.5*v_post" in str(term) and "v_post" in message and "target's own state" in message
               for _, term, message in found), found


def test_a_weight_that_reads_the_source_or_the_target_voltage_is_refused_once_by_name():
    """The source's changing voltage is a graded spike; the target's own voltage is no stored
    weight even as the only addition: each refused with one finding naming the term and why."""
    for name, kwargs, term, why in (("presynaptic_voltage_weight", {}, "v_pre", "changes during the run"),
                                    ("voltage_dependent_synapse", {"after_a_weight": False}, "v_post",
                                     "target's own state")):
        result = checked(name, **kwargs)
        found = [(t, m) for _, t, m in refusals(result) if term in m]
        assert not result.fits, name
        assert len(found) == 1 and term in str(found[0][0]) and why in found[0][1], (name, refusals(result))


def test_constant_drive_per_neuron_becomes_biases_and_the_reset_a_shifted_rest():
    result = checked("shifted_rest_with_drive")
    assert result.fits and refusals(result) == []
    g = result.description.groups[cx(result)]
    assert g.refractory_steps == 20  # 2 ms at 0.1 ms
    rest = (np.arange(100) / 99) * 20e-3  # v0 - v_r
    np.testing.assert_allclose(g.bias, rest * (1 - np.exp(-0.1 / 10)), rtol=1e-9)
    q = result.quantization.groups[cx(result)]
    assert np.unique(q.bias_effective).size > 50 and np.all(np.abs(q.bias_mantissa) <= chip.BIAS_MANT_MAX)


def test_poisson_input_and_a_magic_network():
    result = checked("poisson_input_magic")
    assert result.fits
    drive = [g for g in result.description.input_groups if g.kind == "PoissonInput"][0]
    assert drive.n == 200 * 50
    assert result.host_io["per_input"][drive.name]["mean_per_step"] == pytest.approx(200 * 50 * 5 * 1e-4)
    assert "v >= θ read as v > θ" in result.description.groups[cx(result)].role


def test_pair_based_stdp_is_read_as_plastic():
    result = checked("stdp")
    (entry,) = [e for e in result.learning if not e["synapses"].startswith("paper")]
    assert result.description.synapses[0].plastic
    assert entry["rule"] == "dw = x0*y1 + y0*x1" and entry["expressible"]
    # both traces decay with τ = 20 ms at dt = 0.1 ms: δ = round(4096·(1 − e^(−1/200))) = 20
    assert "x1 = apre: τ = 20 ms, δ = 20" in entry["reason"] and "y1 = apost" in entry["reason"]


def test_command_line_on_plain_networks(tmp_path, capsys):
    assert main(["report", "brian2_networks:poisson_leaky", "--out", str(tmp_path / "a")]) == 0
    assert main(["report", "brian2_networks:cuba", "--format", "json", "--out", str(tmp_path / "b")]) == 1
    assert re.search(r"cuba: does not fit \(Loihi cannot express neurongroup(_\d+)?: ge \+ gi\)", capsys.readouterr().out)
    assert main(["report", "brian2_networks:poisson_input_magic", "--out", str(tmp_path / "c")]) == 0


def test_integer_twin_of_a_plain_network_with_a_shifted_rest():
    """The twin runs plain groups too: bias from the drive, reset 0 after the shift. Neuron 99
    (v0 = -45 mV) crosses -50 mV after τ·ln(20/5) = 138.6 steps; the float group fires at step 138,
    the twin (δv = 41 for 40.75: a 0.6 % faster leak) one step later, then drifts by ~1.5 steps
    per period."""
    import brian2 as b2

    from loihi_constraints.compartment import LOIHI_SCHEDULE
    from loihi_constraints.integer import add_integer_twin

    built, namespace = _run_builder(brian2_networks.shifted_rest_with_drive, "shifted_rest_with_drive")
    built.schedule = LOIHI_SCHEDULE
    twin = add_integer_twin(built, namespace=namespace)
    built.run(30 * b2.ms, namespace=namespace)
    (name,) = twin.groups
    fi, fs = twin.spikes(name, integer=False)
    ii, is_ = twin.spikes(name)
    assert fs[fi == 99][0] == 138 and is_[ii == 99][0] == 139
    assert set(fi.tolist()) == set(ii.tolist())  # the same neurons reach threshold (v0 > -50 mV)
    assert min(fi) >= 75  # v0 = -65 + 20·i/99 mV > -50 mV from i = 75 on: none below fires
