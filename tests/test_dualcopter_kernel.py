"""The compiled dual-copter (plant.dualcopter) against its previous plain-Python formulation.

``tests/dualcopter_reference.py`` holds the formulation the kernel replaced, unchanged. The kernel
does the same operations in the same order, and its ``cos`` is the C library's, so every test
here demands equality to the bit (tolerance 0), on trajectories that cross every branch: the
command's saturation and the motors' (``thrust_max_units``), the dead-time line replacing a
command within a period, steps shorter and longer than a period, the extra mass, other rigs.
"""

import dataclasses
import math

import numpy as np
import pytest

from dualcopter_reference import ReferenceDualCopter
from plant.dualcopter import DualCopter
from plant.errors import ParameterError
from plant.rig import RigParameters

RIG = RigParameters()

#: Rigs beside the default: motors that saturate inside the command range, a longer dead time
#: with a shorter lag, a finer sub-step (40 per period) and an ideal frame.
RIGS = {
    "default": RIG,
    "weak_motors": dataclasses.replace(RIG, thrust_max_units=4000.0),
    "slow_path": dataclasses.replace(RIG, dead_time_s=0.120, motor_time_constant_s=0.010),
    "fine_substep": dataclasses.replace(RIG, substep_s=25e-6, imbalance_thrust_units=0.0),
}


def _state(drone):
    return (drone.roll_deg, drone.rate_deg_s, drone.time_s, drone.thrusts_n, drone.applied_command,
            drone.angular_momentum())


def _drive(drone, rng, n_calls, substep_s):
    """Random commands (a seventh of them 0, some beyond the ±3700 limit) held for random whole
    numbers of sub-steps (1 up to 3 periods); returns every sample and the state after each call."""
    samples, states = [], []
    for k in range(n_calls):
        u = 0.0 if k % 7 == 0 else float(rng.uniform(-5000.0, 5000.0))
        n_sub = int(rng.choice([1, 2, 5, 10, 19, 20, 21, 40, 60]))
        t_s, roll_deg = drone.step(u, duration_s=n_sub * substep_s)
        samples.append((t_s, roll_deg))
        states.append(_state(drone))
    return samples, states


@pytest.mark.parametrize("rig_name", sorted(RIGS))
@pytest.mark.parametrize("extra_mass_kg", [0.0, 0.125])
def test_compiled_step_equals_the_previous_formulation_bit_for_bit(rig_name, extra_mass_kg):
    params = RIGS[rig_name]
    compiled = DualCopter(params, extra_mass_kg=extra_mass_kg, roll0_deg=5.0, rate0_deg_s=-30.0)
    reference = ReferenceDualCopter(params, extra_mass_kg=extra_mass_kg, roll0_deg=5.0, rate0_deg_s=-30.0)
    samples_c, states_c = _drive(compiled, np.random.default_rng(7), 1500, params.substep_s)
    samples_r, states_r = _drive(reference, np.random.default_rng(7), 1500, params.substep_s)
    for (t_c, roll_c), (t_r, roll_r) in zip(samples_c, samples_r):
        np.testing.assert_array_equal(t_c, t_r)
        np.testing.assert_array_equal(roll_c, roll_r)
    assert states_c == states_r
    rolls = np.concatenate([roll for _, roll in samples_c])
    assert np.ptp(rolls) > 1.0  # the trajectory went somewhere (degrees)


def test_step_into_writes_the_rolls_that_step_returns():
    by_step, by_into = DualCopter(extra_mass_kg=0.125), DualCopter(extra_mass_kg=0.125)
    buffer = np.full(45, np.nan)
    rng = np.random.default_rng(3)
    for _ in range(400):
        u = float(rng.uniform(-4000.0, 4000.0))
        first = int(rng.integers(1, 20)) * RIG.substep_s
        _, roll_a = by_step.step(u, duration_s=first)
        _, roll_b = by_step.step(-u, duration_s=1e-3 - first)
        n_a = by_into.step_into(u, first, buffer, 1)
        n_b = by_into.step_into(-u, 1e-3 - first, buffer, 1 + n_a)
        assert n_a + n_b == RIG.substeps_per_command
        np.testing.assert_array_equal(buffer[1:1 + n_a + n_b], np.concatenate([roll_a[1:], roll_b[1:]]))
        assert np.isnan(buffer[0]) and np.all(np.isnan(buffer[1 + n_a + n_b:]))  # nothing else written
    assert _state(by_step) == _state(by_into)


@pytest.mark.parametrize("buffer, start, words", [
    (np.zeros(20, dtype=np.float32), 0, ["roll_out", "float32"]),
    (np.zeros((2, 20)), 0, ["roll_out", "1-D"]),
    (np.zeros(40)[::2], 0, ["roll_out", "contiguous"]),
    (np.zeros(19), 0, ["roll_out[0:20]", "19 values"]),
    (np.zeros(30), 11, ["roll_out[11:31]", "30 values"]),
    (np.zeros(30), -1, ["roll_out[-1:19]"]),
])
def test_step_into_refuses_a_buffer_it_cannot_fill(buffer, start, words):
    drone = DualCopter()
    with pytest.raises(ParameterError) as info:
        drone.step_into(100.0, 1e-3, buffer, start)
    for word in words:
        assert word in str(info.value)
    assert drone.time_s == 0.0  # refused before anything moved


def test_many_commands_within_each_period_keep_the_dead_time_line_in_bounds():
    """One command per sub-step for 0.5 s: each replaces the previous one of its period, so the
    line holds at most dead time + 1 entries; the result equals the reference to the bit."""
    compiled, reference = DualCopter(), ReferenceDualCopter()
    rng = np.random.default_rng(11)
    for _ in range(10000):
        u = float(rng.uniform(-3000.0, 3000.0))
        np.testing.assert_array_equal(compiled.step(u, RIG.substep_s)[1], reference.step(u, RIG.substep_s)[1])
    assert _state(compiled) == _state(reference)


def test_checked_durations_are_remembered_but_still_refused_when_bad():
    drone = DualCopter()
    drone.step(0.0, duration_s=1e-3)
    drone.step(0.0, duration_s=np.asarray(1e-3))  # an unhashable duration is checked each time
    for _ in range(2):  # the second time from the memory of checked durations, still refused
        with pytest.raises(ParameterError, match="duration_s"):
            drone.step(0.0, duration_s=1.23e-5)
    assert drone.time_s == pytest.approx(2e-3, abs=1e-15)
    with pytest.raises(ParameterError, match="u must be finite"):
        drone.step_into(math.inf, 1e-3, np.zeros(20))
