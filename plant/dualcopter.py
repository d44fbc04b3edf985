"""The 1-DoF dual-copter: roll dynamics, two lagging motors, the command path's dead time.

Model (all constants in :class:`plant.rig.RigParameters`):

* The controller output ``u`` (thrust units) is turned into two motor thrust commands by the
  paper's Eq. 2 with its saturation (:mod:`plant.thrust`). The flight controller takes the last
  command at each command period (1 ms); it reaches the motors after the dead time (an integer
  number of periods).
* Each motor's thrust ``T`` follows its command with a first-order lag of time constant τ_m
  (solved exactly within each sub-step, over which the command is constant).
* Roll: ``(J + m L²) θ̈ = K (T_A − T_B − imbalance) − b θ̇ − c θ̇ |θ̇| − m g L cos θ`` with
  ``K = newton_per_thrust_unit · arm_length_m`` and ``m`` the optional extra mass at the end of
  the arm of motor A, the motor whose thrust turns the roll positively (roll 0 = arms
  horizontal; at roll θ the mass sits at ``L (cos θ, sin θ)``, so gravity pulls the roll
  negative with ``−m g L cos θ``; the drone's own centre of mass is on the axis unless the
  mount imbalance of :class:`plant.disturbances.RigDisturbances` is on, which adds
  ``−m_b g r cos(θ + φ)``; both are written ``−(A cos θ − B sin θ)``). Integrated by the explicit
  midpoint rule (RK2) at the fixed sub-step (50 µs). The roll is unbounded (the rig turns
  through 360°).

Speed: one call of :meth:`DualCopter.step` is one call of a compiled kernel
(:func:`_integrate`, Numba, no ``fastmath``) that takes the command into the dead-time line
(Eq. 2 and its saturation, as :func:`plant.thrust.motor_thrust_commands`) and integrates the
sub-steps; its arithmetic is the same, operation for operation, as the plain-Python form it
replaced (kept as ``tests/dualcopter_reference.py``; the tests compare them bit for bit), and its
``cos`` is the C library's, as Python's ``math.cos``.
"""

import math

import numpy as np
from numba import njit

from plant.errors import ParameterError, PlantStateError
from plant.rig import RigParameters
from plant.thrust import motor_thrust_commands

__all__ = ["DualCopter", "measure_command_step_delay"]

_RAD_TO_DEG = 180.0 / math.pi

# Layout of DualCopter._store, the one float64 array the kernel reads and updates (one array
# argument keeps the compiled call cheap): constants fixed at construction, the integrator's and
# the motors' state, the counters (whole numbers, exact as floats), then the dead-time line, a
# ring of entries (sub-step at which it reaches the motors, saturated u, thrust commands of motor
# A and B) in arrival order.
(_H, _DECAY, _DECAY_HALF, _K_UNIT, _IMBALANCE, _DRAG_B, _DRAG_C, _GRAV, _GRAV_SIN, _INV_J, _U_MIN, _U_MAX,
 _BIAS, _BASELINE, _TOP, _PER, _DEAD,
 _THETA, _OMEGA, _THRUST_A, _THRUST_B, _CMD_A, _CMD_B, _U_APPLIED,
 _N, _HEAD, _COUNT, _CAPACITY, _LINE) = range(29)
_ENTRY = 4  # values per line entry: arrival, u, T_A command, T_B command


@njit(cache=True)
def _integrate(u, n_sub, store, rolls, start, noise):  # pragma: no cover - compiled
    """Enqueue ``u``, integrate ``n_sub`` sub-steps; the roll (deg) after each goes to
    ``rolls[start + j]``. ``store`` is updated in place; returns the sub-step index at the start.
    ``noise``: the thrust-difference noise (thrust units) of each command period, held over its
    sub-steps (empty: none)."""
    c = store
    # --- the command into the dead-time line (Eq. 2 with its saturation, plant.thrust) ---
    u_max, u_min = c[_U_MAX], c[_U_MIN]
    u_sat = u_max if u > u_max else u_min if u < u_min else u
    half = u_sat / 2.0 + c[_BIAS]
    t_a = c[_BASELINE] + half
    t_b = c[_BASELINE] - half
    top = c[_TOP]
    # min(max(x, 0.0), top) as Python's builtins: max keeps its first argument unless the second is
    # larger, min unless the second is smaller
    t_a = 0.0 if 0.0 > t_a else t_a
    t_a = top if top < t_a else t_a
    t_b = 0.0 if 0.0 > t_b else t_b
    t_b = top if top < t_b else t_b
    u_line = t_a - t_b - 2.0 * c[_BIAS]
    n0 = int(c[_N])
    per = int(c[_PER])
    tick = -(-n0 // per) * per  # the next command tick at or after now
    arrival = float(tick + int(c[_DEAD]))
    capacity = int(c[_CAPACITY])
    head, count = int(c[_HEAD]), int(c[_COUNT])
    last = _LINE + _ENTRY * ((head + count - 1) % capacity)
    if count > 0 and c[last] == arrival:
        slot = last  # a newer command within the same period replaces the older
    else:
        if count == capacity:
            raise RuntimeError("DualCopter: the dead-time line overflowed")
        slot = _LINE + _ENTRY * ((head + count) % capacity)
        count += 1
    c[slot] = arrival
    c[slot + 1] = u_line
    c[slot + 2] = t_a
    c[slot + 3] = t_b
    # --- the sub-steps (explicit midpoint rule; the motors' lag solved exactly) ---
    h = c[_H]
    decay, decay_half = c[_DECAY], c[_DECAY_HALF]
    k_unit, imbalance = c[_K_UNIT], c[_IMBALANCE]
    drag_b, drag_c = c[_DRAG_B], c[_DRAG_C]
    grav, grav_sin, inv_j = c[_GRAV], c[_GRAV_SIN], c[_INV_J]
    theta, omega = c[_THETA], c[_OMEGA]
    thrust_a, thrust_b = c[_THRUST_A], c[_THRUST_B]
    cmd_a, cmd_b = c[_CMD_A], c[_CMD_B]
    u_applied = c[_U_APPLIED]
    half_h = 0.5 * h
    n_noise = noise.shape[0]
    for j in range(n_sub):
        i = n0 + j
        while count > 0 and c[_LINE + _ENTRY * head] <= i:
            entry = _LINE + _ENTRY * head
            u_applied, cmd_a, cmd_b = c[entry + 1], c[entry + 2], c[entry + 3]
            head = (head + 1) % capacity
            count -= 1
        diff_cmd = cmd_a - cmd_b - imbalance
        diff0 = thrust_a - thrust_b - imbalance
        diff_half = diff_cmd + (diff0 - diff_cmd) * decay_half
        if n_noise > 0:
            jitter = noise[i // per]
            diff0 = diff0 + jitter
            diff_half = diff_half + jitter
        acc1 = (k_unit * diff0 - drag_b * omega - drag_c * omega * abs(omega)
                - (grav * math.cos(theta) - grav_sin * math.sin(theta))) * inv_j
        theta_m = theta + half_h * omega
        omega_m = omega + half_h * acc1
        acc2 = (k_unit * diff_half - drag_b * omega_m - drag_c * omega_m * abs(omega_m)
                - (grav * math.cos(theta_m) - grav_sin * math.sin(theta_m))) * inv_j
        theta += h * omega_m
        omega += h * acc2
        thrust_a = cmd_a + (thrust_a - cmd_a) * decay
        thrust_b = cmd_b + (thrust_b - cmd_b) * decay
        rolls[start + j] = theta * _RAD_TO_DEG
    c[_THETA], c[_OMEGA] = theta, omega
    c[_THRUST_A], c[_THRUST_B] = thrust_a, thrust_b
    c[_CMD_A], c[_CMD_B] = cmd_a, cmd_b
    c[_U_APPLIED] = u_applied
    c[_N] = float(n0 + n_sub)
    c[_HEAD], c[_COUNT] = float(head), float(count)
    return n0


@njit(cache=True)
def _step_samples(u, n_sub, store, noise):  # pragma: no cover - compiled
    """:func:`_integrate` with its samples: a fresh (2, n_sub + 1) array of times (s) and rolls
    (deg), the start included."""
    out = np.empty((2, n_sub + 1))
    out[1, 0] = store[_THETA] * _RAD_TO_DEG
    n0 = _integrate(u, n_sub, store, out[1], 1, noise)
    h = store[_H]
    for j in range(n_sub + 1):
        out[0, j] = float(n0 + j) * h
    return out


@njit(cache=True)
def _step_into(u, n_sub, store, rolls, start, noise):  # pragma: no cover - compiled
    """:func:`_integrate` writing only the rolls after each sub-step into ``rolls[start:]``."""
    _integrate(u, n_sub, store, rolls, start, noise)


class DualCopter:
    """The dual-copter on its roll axis.

    Parameters
    ----------
    params : RigParameters, optional
        Constants of the rig.
    extra_mass_kg : float, optional
        Mass at the end of motor A's arm, kg (0.125 in the paper's adaptation experiment). It adds
        the gravity torque ``−m g L cos(roll)`` and the inertia ``m L²``.
    roll0_deg : float, optional
        Initial roll angle, deg.
    rate0_deg_s : float, optional
        Initial roll rate, deg/s.
    disturbances : plant.disturbances.RigDisturbances, optional
        The rig's disturbances; those that act on the drone are applied (the mount imbalance's
        gravity torque, the motors' thrust noise). Default: none.
    noise_seed : int, optional
        Seed of the thrust noise.

    Notes
    -----
    At the start the motors and the dead-time line hold the command ``u = 0`` (each motor at its
    steady thrust for ``u = 0``), so with no extra mass the drone keeps its initial rate (minus
    drag).
    """

    def __init__(self, params=None, extra_mass_kg=0.0, roll0_deg=0.0, rate0_deg_s=0.0, disturbances=None,
                 noise_seed=0):
        from plant.disturbances import RigDisturbances

        self.params = params = RigParameters() if params is None else params
        self.disturbances = disturbances = RigDisturbances() if disturbances is None else disturbances
        if not isinstance(disturbances, RigDisturbances):
            raise ParameterError(
                f"DualCopter.disturbances: must be a RigDisturbances (got {type(disturbances).__name__})")
        for name, value in (("extra_mass_kg", extra_mass_kg), ("roll0_deg", roll0_deg),
                            ("rate0_deg_s", rate0_deg_s)):
            if not math.isfinite(float(value)):
                raise ParameterError(f"DualCopter.{name}: must be finite (got {value!r})")
        if not 0.0 <= extra_mass_kg <= params.extra_mass_max_kg:
            raise ParameterError(
                f"DualCopter.extra_mass_kg: must be in [0, {params.extra_mass_max_kg}] kg (got {extra_mass_kg!r})")
        self.extra_mass_kg = float(extra_mass_kg)
        self._h = h = params.substep_s
        self._substeps_per_command = params.substeps_per_command
        self._dead_substeps = params.dead_time_periods * self._substeps_per_command
        inertia = params.inertia_kg_m2 + self.extra_mass_kg * params.arm_length_m ** 2
        # the line holds at most one entry per command tick up to the dead time ahead, plus the
        # one a newer command may replace
        capacity = params.dead_time_periods + 2
        store = np.zeros(_LINE + _ENTRY * capacity)
        store[_H] = h
        store[_DECAY] = math.exp(-h / params.motor_time_constant_s)
        store[_DECAY_HALF] = math.exp(-0.5 * h / params.motor_time_constant_s)
        store[_K_UNIT] = params.torque_per_thrust_unit_n_m
        store[_IMBALANCE] = params.imbalance_thrust_units
        store[_DRAG_B] = params.drag_linear_n_m_s
        store[_DRAG_C] = params.drag_quadratic_n_m_s2
        store[_GRAV] = self.extra_mass_kg * params.gravity_m_s2 * params.arm_length_m
        if disturbances.mount_imbalance_on:  # −m g r cos(θ + φ) = −(m g r cos φ · cos θ − m g r sin φ · sin θ)
            mgr = disturbances.mount_gravity_n_m(params.gravity_m_s2)
            phase = math.radians(disturbances.mount_phase_deg)
            store[_GRAV] += mgr * math.cos(phase)
            store[_GRAV_SIN] = mgr * math.sin(phase)
        store[_INV_J] = 1.0 / inertia
        store[_U_MIN], store[_U_MAX] = params.u_min, params.u_max
        store[_BIAS] = params.thrust_bias_units
        store[_BASELINE] = params.thrust_baseline_units
        store[_TOP] = params.thrust_max_units
        store[_PER] = self._substeps_per_command
        store[_DEAD] = self._dead_substeps
        t_a, t_b = motor_thrust_commands(0.0, params)
        store[_THETA] = math.radians(roll0_deg)
        store[_OMEGA] = math.radians(rate0_deg_s)
        store[_THRUST_A] = store[_CMD_A] = t_a
        store[_THRUST_B] = store[_CMD_B] = t_b
        store[_U_APPLIED] = 0.0
        store[_N] = 0.0  # sub-steps done; time = n · h (no drift)
        store[_CAPACITY] = capacity
        self._store = store
        self._substeps_of = {}  # duration_s -> whole number of sub-steps, checked once
        # the thrust noise of each command period so far (empty when off), extended as time goes on
        self._thrust_noise = disturbances.thrust_noise_generator(params.command_period_s, noise_seed)
        self._noise = np.empty(0)
        self._buffer_checked = None  # the last roll_out of step_into found fit

    # --- state ---------------------------------------------------------------------------------
    @property
    def roll_deg(self):
        """Roll angle, deg (unwrapped)."""
        return math.degrees(self._store[_THETA])

    @property
    def rate_deg_s(self):
        """Roll rate, deg/s."""
        return math.degrees(self._store[_OMEGA])

    @property
    def time_s(self):
        """Simulated time, s."""
        return int(self._store[_N]) * self._h

    @property
    def thrusts_n(self):
        """The two motors' actual thrusts (A, B), N."""
        k = self.params.newton_per_thrust_unit
        return float(self._store[_THRUST_A]) * k, float(self._store[_THRUST_B]) * k

    @property
    def applied_command(self):
        """The (saturated) controller output now reaching the motors, thrust units."""
        return float(self._store[_U_APPLIED])

    def angular_momentum(self):
        """Angular momentum about the roll axis, kg m²/s."""
        return float(self._store[_OMEGA]) / float(self._store[_INV_J])

    # --- dynamics ------------------------------------------------------------------------------
    def step(self, u, duration_s=1e-3):
        """Hold the command ``u`` for ``duration_s`` and integrate.

        Parameters
        ----------
        u : float
            Controller output, thrust units (saturated to ``[u_min, u_max]``). Positive ``u``
            accelerates the roll positively (after the dead time).
        duration_s : float, optional
            How long to hold it, s: a whole number of sub-steps (default one command period).

        Returns
        -------
        t_s : numpy.ndarray
            Sample times, s: the start time, every sub-step, and the end time (``n + 1`` values).
        roll_deg : numpy.ndarray
            Roll angle at those times, deg.

        Raises
        ------
        plant.errors.ParameterError
            If ``duration_s`` is not a positive whole number of sub-steps.
        plant.errors.PlantStateError
            If ``u`` is not finite, or the integration diverged (the message names the time).
        """
        u, n_sub = self._checked(u, duration_s)
        out = _step_samples(u, n_sub, self._store, self._noise_for(n_sub))
        self._check_state(u)
        return out[0], out[1]

    def step_into(self, u, duration_s, roll_out, start=0):
        """:meth:`step` without the sample arrays: the roll after each sub-step goes into ``roll_out``.

        For callers that gather many steps' samples in one buffer (the closed loop).

        Parameters
        ----------
        u : float
            Controller output, thrust units (as :meth:`step`).
        duration_s : float
            How long to hold it, s: a whole number ``n`` of sub-steps.
        roll_out : numpy.ndarray
            One-dimensional, contiguous float64 array; ``roll_out[start:start + n]`` receives the
            roll angle (deg) at the end of each sub-step (the values ``step`` returns after its
            first, bit for bit).
        start : int, optional
            Where the first value goes.

        Returns
        -------
        int
            ``n``, the number of sub-steps (values written).

        Raises
        ------
        plant.errors.ParameterError
            As :meth:`step`, or if ``roll_out`` has no room for the ``n`` values.
        """
        u, n_sub = self._checked(u, duration_s)
        start = int(start)
        if roll_out is not self._buffer_checked:  # (a caller passes the same buffer again and again)
            if not (isinstance(roll_out, np.ndarray) and roll_out.dtype == np.float64 and roll_out.ndim == 1
                    and roll_out.flags.c_contiguous and roll_out.flags.writeable):
                raise ParameterError("DualCopter.step_into: roll_out must be a writeable, contiguous 1-D float64 "
                                     f"array (got {type(roll_out).__name__} {getattr(roll_out, 'dtype', '')})")
            self._buffer_checked = roll_out
        if start < 0 or start + n_sub > len(roll_out):
            raise ParameterError(f"DualCopter.step_into: roll_out[{start}:{start + n_sub}] is outside its "
                                 f"{len(roll_out)} values")
        _step_into(u, n_sub, self._store, roll_out, start, self._noise_for(n_sub))
        self._check_state(u)
        return n_sub

    def _noise_for(self, n_sub):
        """The noise array, long enough for the command periods of the next ``n_sub`` sub-steps."""
        if self._thrust_noise is None:
            return self._noise
        needed = (int(self._store[_N]) + n_sub - 1) // self._substeps_per_command + 1
        if needed > len(self._noise):
            more = max(needed - len(self._noise), 1000)
            self._noise = np.concatenate([self._noise, self._thrust_noise.next_values(more)])
        return self._noise

    @property
    def thrust_noise_units(self):
        """The thrust-difference noise (motor A − motor B, thrust units) of each command period
        drawn so far (a copy; empty when the thrust noise is off)."""
        return self._noise.copy()

    def _check_state(self, u):
        """Stop when the integration has left the finite numbers (it diverged)."""
        store = self._store
        if not (math.isfinite(store[_THETA]) and math.isfinite(store[_OMEGA])):
            raise PlantStateError(
                f"DualCopter.step at t = {self.time_s:.6f} s: the integration diverged (roll = "
                f"{math.degrees(store[_THETA])!r} deg, rate = {math.degrees(store[_OMEGA])!r} deg/s, "
                f"command u = {u!r})")

    def _checked(self, u, duration_s):
        """``u`` as a finite float and ``duration_s`` as a whole number of sub-steps, or raise."""
        u = float(u)
        if not math.isfinite(u):
            raise PlantStateError(f"DualCopter.step at t = {self.time_s:.6f} s: command u = {u!r} is not finite "
                                  "(u must be finite)")
        try:
            n_sub = self._substeps_of.get(duration_s)
        except TypeError:  # an unhashable duration (a 0-d array): checked every time
            n_sub = None
        if n_sub is None:
            h = self._h
            count = duration_s / h
            n_sub = int(round(count))
            if n_sub < 1 or abs(count - n_sub) > 1e-6 * max(1.0, count):
                raise ParameterError(
                    f"DualCopter.step: duration_s must be a positive multiple of the sub-step {h!r} s "
                    f"(got {duration_s!r})")
            if len(self._substeps_of) < 64 and isinstance(duration_s, float):  # the few a caller uses
                self._substeps_of[duration_s] = n_sub
        return u, n_sub


def measure_command_step_delay(params=None, u_step=1000.0, settle_s=0.05, duration_s=0.4):
    """Measure the delay of a command step on the model, s.

    From rest with ``u = 0``, the command jumps to ``u_step`` at ``settle_s``; the delay is the
    time from the step until the motors' thrust difference (proportional to the roll
    acceleration the motors cause) has made 50 % of its change, interpolated linearly between
    sub-steps.

    Parameters
    ----------
    params : RigParameters, optional
    u_step : float, optional
        Size of the step, thrust units (within the range where the thrusts do not saturate).
    settle_s, duration_s : float, optional
        Time before the step and total simulated time, s.

    Returns
    -------
    float
        The delay, s (compare ``params.command_step_delay_s``).
    """
    params = RigParameters() if params is None else params
    drone = DualCopter(params)
    period = params.command_period_s
    times, diffs = [], []
    n_periods = int(round(duration_s / period))
    step_period = int(round(settle_s / period))
    for k in range(n_periods):
        u = u_step if k >= step_period else 0.0
        per = params.substeps_per_command
        for _ in range(per):
            drone.step(u, params.substep_s)
            t_a, t_b = drone.thrusts_n
            times.append(drone.time_s)
            diffs.append(t_a - t_b)
    times, diffs = np.asarray(times), np.asarray(diffs)
    start = step_period * period
    before = diffs[times <= start + 1e-12][-1]
    after = diffs[-1]
    half = before + 0.5 * (after - before)
    idx = int(np.argmax((diffs - half) * np.sign(after - before) >= 0))
    t0, t1, d0, d1 = times[idx - 1], times[idx], diffs[idx - 1], diffs[idx]
    t_half = t0 + (half - d0) * (t1 - t0) / (d1 - d0)
    return float(t_half - start)
