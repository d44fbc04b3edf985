"""The three calibration targets of the rig (paper): delay 100–150 ms, 1200 °/s, ~20° with 125 g.

The [chosen] constants of plant/rig.py were fitted to these; everything else (the tracking lag,
the RMSE, the exact errors per set point) comes out of the model and is only bounded here.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from models.control.controller_cpu import CpuPD, SetPoints
from models.loop.pd_loop import run_pd_loop
from plant.disk import ConstantSpeedDisk
from plant.dualcopter import measure_command_step_delay
from plant.rig import PAPER_EXTRA_MASS_KG, RigParameters

RIG = RigParameters()


def best_shift_rmse(result, t_from_s=5.0, max_shift_ms=300):
    """RMSE of drone vs disk over t ≥ t_from_s after removing the best delay (0..300 ms), deg."""
    idx = np.nonzero(result.window(t_from_s))[0]
    best = (math.inf, 0)
    for shift in range(max_shift_ms + 1):
        diff = result.target_deg[idx - shift] - result.roll_deg[idx]
        best = min(best, (float(np.sqrt(np.mean(diff ** 2))), shift))
    return best


def test_command_step_delay_is_within_the_papers_100_to_150_ms():
    delay = measure_command_step_delay(RIG, u_step=1000.0)
    assert 0.100 <= delay <= 0.150
    # The same for a negative step and a large one (the motor lag is linear below saturation).
    assert measure_command_step_delay(RIG, u_step=-3000.0) == pytest.approx(delay, abs=RIG.substep_s)


@pytest.fixture(scope="module")
def tracking_1200():
    """CPU PD (3000/900) on encoder feedback of drone and disk; disk at 1200 °/s after spin-up; 10 s."""
    return run_pd_loop(ConstantSpeedDisk(1200.0), 10.0, controller=CpuPD(3000.0, 900.0),
                       measurement="encoder", measure_target=True, seed=0)


def test_cpu_pd_follows_the_disk_at_1200_deg_s(tracking_1200):
    result = tracking_1200
    rmse, shift_ms = best_shift_rmse(result)
    print(f"1200 deg/s: RMSE after the best shift {rmse:.2f} deg at a shift of {shift_ms} ms")
    assert rmse < 3.0  # "a few degrees" (measured: 0.35° at a 24 ms shift)
    last = result.window(5.0)
    speed = (result.roll_deg[last][-1] - result.roll_deg[last][0]) / (result.t_s[last][-1] - result.t_s[last][0])
    assert speed == pytest.approx(1200.0, rel=0.01)
    assert np.max(np.abs(result.u[last])) < 0.9 * RIG.u_max  # u does not sit at saturation


def test_tracking_lag_matches_the_drag_law(tracking_1200):
    # Steady tracking: u = K_P e balances the drag, so e = (b ω + c ω²) / (K · K_P) (within 0.5°).
    result = tracking_1200
    omega = math.radians(1200.0)
    drag_units = -RIG.drag_torque_n_m(omega) / RIG.torque_per_thrust_unit_n_m
    expected_deg = math.degrees(drag_units / 3000.0)
    error = result.target_deg - result.roll_deg
    assert np.mean(error[result.window(8.0)]) == pytest.approx(expected_deg, abs=0.5)


def mass_equilibrium_error_deg(set_point_deg, kp=3000.0):
    """Steady error e where K_P e · K = m g L cos(set point − e) (the analytic equilibrium), deg."""
    k_n = RIG.newton_per_thrust_unit
    m_g = PAPER_EXTRA_MASS_KG * RIG.gravity_m_s2

    def balance(e):
        return kp * e * k_n - m_g * math.cos(math.radians(set_point_deg) - e)

    return math.degrees(brentq(balance, 0.0, 1.5))


@pytest.mark.parametrize("set_point_deg", [0.0, 20.0, -20.0])
def test_125_g_leaves_about_20_deg_of_steady_state_error(set_point_deg):
    result = run_pd_loop(SetPoints([0.0], [set_point_deg]), 8.0, extra_mass_kg=PAPER_EXTRA_MASS_KG,
                         roll0_deg=set_point_deg, measurement="encoder", seed=1)
    error = result.target_deg - result.roll_deg
    steady = float(np.mean(error[result.window(5.0)]))
    print(f"set point {set_point_deg:+.0f} deg with 125 g: steady-state error {steady:.2f} deg")
    assert 15.0 <= steady <= 25.0  # paper: "roughly 20°"
    assert steady == pytest.approx(mass_equilibrium_error_deg(set_point_deg), abs=0.25)  # encoder 0.2°
    assert np.std(error[result.window(5.0)]) < 0.3  # it holds still (no limit cycle)


def test_without_the_mass_pd_holds_the_set_point():
    # b_T cancels the rig's built-in imbalance, so plain PD has no steady error without the mass.
    result = run_pd_loop(SetPoints([0.0], [20.0]), 8.0, roll0_deg=20.0, measurement="encoder", seed=2)
    assert abs(np.mean((result.target_deg - result.roll_deg)[result.window(5.0)])) < 0.25
