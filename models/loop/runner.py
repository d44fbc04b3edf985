"""The runner of the closed loop: one long Brian2 ``run()`` with a 1 ms network operation
(:func:`run_closed_loop`), the state of one run (:class:`_Loop`) and its result
(:class:`ClosedLoopResult`). :mod:`models.loop.closed_loop` describes what one tick does.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from models.loop.config import LOOP_PERIOD_US, ClosedLoopConfig, ClosedLoopConfigError, SetPoint
from models.loop.parts import build_parts
from plant.angles import axial_difference, full_difference, wrap_full

__all__ = ["ClosedLoopResult", "run_closed_loop"]


@dataclass
class ClosedLoopResult:
    """Traces of one run, sampled at 1 kHz at the loop's ticks t_k = k ms (before each step).

    Attributes
    ----------
    config : ClosedLoopConfig
    t_s : numpy.ndarray
        Tick times (s).
    drone_encoder_deg, disk_encoder_deg : numpy.ndarray
        Encoder readings (°) of the drone and the disk (on the encoder path: the exact reference).
    drone_true_deg, disk_true_deg : numpy.ndarray
        True angles (°), continuous (not wrapped).
    seen_true_deg : numpy.ndarray
        True seen horizon, disk - drone, wrapped to (-180°, 180°].
    estimate_deg : numpy.ndarray
        The error the controller used (°), NaN before the vision's first estimate.
    estimate_rate_deg_s : numpy.ndarray
        Its rate (°/s), NaN when none.
    command_u : numpy.ndarray
        Controller output u computed at each tick (thrust-difference units, saturated).
    latencies : dict
        Latencies measured in the run (ms) and update rates (Hz); see :func:`run_closed_loop`.
    n_events : int
        Camera events generated.
    wall_s : float
        Wall-clock time of the run (s).
    diagnostics : dict
        The starvation counters of the run (:func:`models.loop.starvation.starvation_summary` reads
        them): ``events_per_step`` and ``events_on_horizon_per_step`` (int32 per 50 µs step, where
        there is a camera) and the vision's ``hough_active``, ``hough_units_per_tick``,
        ``hough_active_unit``, ``evidence_age_ms`` (per tick), or ``hough_note`` where it has none.
    """

    config: ClosedLoopConfig
    t_s: np.ndarray
    drone_encoder_deg: np.ndarray
    disk_encoder_deg: np.ndarray
    drone_true_deg: np.ndarray
    disk_true_deg: np.ndarray
    seen_true_deg: np.ndarray
    estimate_deg: np.ndarray
    estimate_rate_deg_s: np.ndarray
    command_u: np.ndarray
    latencies: dict = field(default_factory=dict)
    n_events: int = 0
    wall_s: float = 0.0
    diagnostics: dict = field(default_factory=dict)

    TRACE_NAMES = ("t_s", "drone_encoder_deg", "disk_encoder_deg", "drone_true_deg", "disk_true_deg",
                   "seen_true_deg", "estimate_deg", "estimate_rate_deg_s", "command_u")

    def traces(self):
        """The 1 kHz traces as a dict of arrays (for ``numpy.savez``)."""
        return {name: getattr(self, name) for name in self.TRACE_NAMES}


def _pure_disk_types():
    """Disks whose ``angle_deg`` is a pure, element-by-element function of time: the angle at a
    time is the same whichever array (or float) it is asked in, so it may be evaluated ahead."""
    from plant.disk import ConstantSpeedDisk, HandTurnsDisk
    from plant.disturbances import RipplingDisk

    return (ConstantSpeedDisk, HandTurnsDisk, SetPoint, RipplingDisk)


class _DiskOnSubstepGrid:
    """The disk's angle at the plant's sub-step times, evaluated a block of ticks at a time.

    With the project's :class:`plant.dualcopter.DualCopter` (started at t = 0) the camera's
    samples of a tick are the sub-step times ``j · substep_us`` (µs), ``j = k·m … (k+1)·m`` with
    ``m`` sub-steps per tick: the times the per-tick form rounds the plant's times to. This
    evaluates the (pure) disk at those times for :data:`BLOCK_TICKS` ticks in one call and hands
    out each tick's window: the same numbers as one call per tick, without its overhead.

    Parameters
    ----------
    disk : object
        A disk of :func:`_pure_disk_types`.
    substep_us : int
        The plant's sub-step (µs).
    per_tick : int
        Sub-steps per loop period.
    """

    #: Ticks evaluated per call of the disk [chosen]: 250 (0.25 s, 5001 sub-step times, 40 kB),
    #: long enough that the call's overhead is spread thin, short enough to stay in cache.
    BLOCK_TICKS = 250

    def __init__(self, disk, substep_us, per_tick):
        self.disk = disk
        self.substep_us = int(substep_us)
        self.per_tick = int(per_tick)
        self._span = self.BLOCK_TICKS * self.per_tick
        self._first_tick = -self.BLOCK_TICKS  # (no block yet)
        self._t_rows = self._angle_rows = self._t_us = self._angles = None

    @classmethod
    def for_parts(cls, drone, disk, n_ticks):
        """The grid for these parts, or None where the samples are not the sub-step grid."""
        from plant.dualcopter import DualCopter

        if type(drone) is not DualCopter or type(disk) not in _pure_disk_types() or drone.time_s != 0.0:
            return None
        h_us = drone.params.substep_s * 1e6
        substep_us = int(round(h_us))
        if substep_us < 1 or LOOP_PERIOD_US % substep_us:
            return None
        per_tick = LOOP_PERIOD_US // substep_us
        # the per-tick form rounds n·h (µs) to the nearest µs: that is n·substep_us while the
        # accumulated difference stays below half a µs
        if abs(h_us - substep_us) * (n_ticks + 1) * per_tick >= 0.25:
            return None
        return cls(disk, substep_us, per_tick)

    def window(self, k):
        """(times µs, disk angles °) at tick ``k``'s ``per_tick + 1`` sub-step times: a fresh copy
        of the times (they go to the camera) and a view of the angles."""
        i = k - self._first_tick
        if not 0 <= i < self.BLOCK_TICKS:
            self._fill(k)
            i = 0
        return self._t_rows[i].copy(), self._angle_rows[i]

    def _fill(self, k):
        j0 = k * self.per_tick
        j = np.arange(j0, j0 + self._span + 1, dtype=np.int64)
        t_us = (j * self.substep_us).astype(float)
        angles = np.asarray(self.disk.angle_deg(t_us * 1e-6), dtype=float)
        # the ticks' windows as rows of overlapping views (consecutive windows share their end sample)
        shape, stride = (self.BLOCK_TICKS, self.per_tick + 1), self.per_tick * t_us.strides[0]
        self._t_rows = np.lib.stride_tricks.as_strided(t_us, shape, (stride, t_us.strides[0]), writeable=False)
        self._angle_rows = np.lib.stride_tricks.as_strided(angles, shape, (stride, angles.strides[0]),
                                                           writeable=False)
        self._t_us, self._angles = t_us, angles  # (the views' bases)
        self._first_tick = k


class _Loop:
    """State of one run; :meth:`tick` is the body of the 1 ms network operation.

    The traces are written into preallocated arrays. Where the parts allow it, the per-tick work
    is cut without changing a number:

    * a pure disk (:func:`_pure_disk_types`) is asked for the tick's angle as a float (its fast
      scalar form) and, with the project's dual-copter, for the camera's samples a block at a time
      (:class:`_DiskOnSubstepGrid`);
    * the project's :class:`plant.encoders.Encoder` is a fixed function of the angle, so the
      tick-start readings are taken from the true angles after the run, in one call each; the
      true seen horizon is wrapped then too;
    * on the grid, :meth:`tick` is :meth:`_tick_on_grid`: the same steps with the parts' methods
      bound once, the disk's tick angle read from the grid and the plant stepped inline (the
      per-tick Python the loop adds to the parts' own calls, measured by ``python -m benchmarks
      closed_loop``).

    Any other part (the tests' stand-ins, a stateful encoder) is called at each tick as before.
    """

    def __init__(self, config, parts, progress):
        from plant.encoders import Encoder

        self.config = config
        self.parts = parts
        self.progress = progress
        n = config.n_ticks
        self.n = n
        self.k = 0
        self.readout_us = int(round(config.readout_latency_s * 1e6))
        self.u_applied = 0.0
        self.queue = []  # (t_effective_us, u, t_issued_us), in time order
        self.last_error = None
        self.n_events = 0
        self.applied_delay_sum_us = 0.0
        self.applied_count = 0
        self.rec = rec = {name: np.full(n, np.nan) for name in ClosedLoopResult.TRACE_NAMES}
        rec["t_s"] = np.arange(n) * (LOOP_PERIOD_US * 1e-6)
        self.report_every = max(1, n // 100)
        self.reference_is_exact = config.path == "encoder"
        self.observe_plant = getattr(parts.vision, "observe_plant", None)
        self.scalar_disk = type(parts.disk) in _pure_disk_types()
        self.grid = None
        if parts.camera is not None and self.observe_plant is None:
            self.grid = _DiskOnSubstepGrid.for_parts(parts.drone, parts.disk, n)
        self.drone_encoder_after = type(parts.drone_encoder) is Encoder
        self.disk_encoder_after = self.reference_is_exact or type(parts.disk_encoder) is Encoder
        self._rolls = np.empty(self.grid.per_tick + 1) if self.grid is not None else None
        self._drone_true, self._disk_true = rec["drone_true_deg"], rec["disk_true_deg"]
        self._estimate, self._estimate_rate = rec["estimate_deg"], rec["estimate_rate_deg_s"]
        self._command = rec["command_u"]
        self.step_counter = None
        self._no_events = None  # the millisecond's events without a camera: one empty array for every tick
        if parts.camera is None:
            from plant.events import empty_events

            self._no_events = empty_events()
        if parts.camera is not None:
            from models.loop.starvation import EventStepCounter

            self.step_counter = EventStepCounter.for_camera(n, parts.camera)
        if self.grid is not None:
            self._bind_grid_tick()

    def _bind_grid_tick(self):
        """Take :meth:`_tick_on_grid` as :meth:`tick`, with the parts' methods looked up once."""
        parts = self.parts
        self._camera_events = parts.camera.events_until
        self._step_into = parts.drone.step_into
        self._vision_read = parts.vision.read
        self._vision_observe = parts.vision.observe
        self._controller_command = parts.controller.command
        self._window = self.grid.window
        self._count_events = self.step_counter.add
        self.tick = self._tick_on_grid

    def _disk_deg(self, t_s):
        return np.asarray(self.parts.disk.angle_deg(np.asarray(t_s, dtype=float)), dtype=float)

    def tick(self):
        parts, k = self.parts, self.k
        if k >= self.n:
            return
        t_us = k * LOOP_PERIOD_US
        t_s = t_us * 1e-6
        drone_deg = float(parts.drone.roll_deg)
        disk_deg = float(parts.disk.angle_deg(t_s)) if self.scalar_disk else float(self._disk_deg(t_s))
        self._record_and_command(k, t_us, drone_deg, disk_deg, parts.vision.read, parts.controller.command)

        # 3-5. the plant one millisecond on; the camera's millisecond, handed to the vision
        # (with a grid, :meth:`_tick_on_grid` is the tick: this one never sees one)
        t_end_us = t_us + LOOP_PERIOD_US
        seen_end = None
        samples = self._samples_after(self._advance_plant(t_us, t_end_us), t_us)
        if self.observe_plant is not None:
            self.observe_plant(*samples)
        if parts.camera is not None:
            t_cam_us, seen_cam = self._camera_samples(t_us, t_end_us, drone_deg, samples)
            events = parts.camera.events_until(t_cam_us, seen_cam)
            self.n_events += len(events)
            seen_end = float(seen_cam[-1])
            self.step_counter.add(events, t_cam_us, seen_cam)
        else:
            events = self._no_events
        parts.vision.observe(events, t_end_us, seen_end)
        self._tick_done(k)

    def _record_and_command(self, k, t_us, drone_deg, disk_deg, vision_read, controller_command):
        """The start of tick ``k`` at ``t_us`` (µs), the same in both ticks: the true angles (°) and a
        stateful encoder's readings recorded; the estimate available now, read with ``vision_read``;
        the command from ``controller_command`` recorded and queued for the motors after the
        read-out latency."""
        self._drone_true[k] = drone_deg
        self._disk_true[k] = disk_deg
        # (seen_true_deg and the project's encoders' readings: in finish())
        if not self.drone_encoder_after:
            self.rec["drone_encoder_deg"][k] = self.parts.drone_encoder.read(drone_deg)
        if not self.disk_encoder_after:
            self.rec["disk_encoder_deg"][k] = self.parts.disk_encoder.read(disk_deg)

        # 1-2. the estimate available now, the controller, the command's way to the motors
        error, rate = vision_read(t_us)
        if error is not None:
            self.last_error = (error, rate)
        if self.last_error is None:
            u = 0.0
        else:
            error, rate = self.last_error
            self._estimate[k] = error
            if rate is not None:
                self._estimate_rate[k] = rate
            u = controller_command(error, rate)
        self._command[k] = u
        self.queue.append((t_us + self.readout_us, u, t_us))

    def _tick_done(self, k):
        """Count tick ``k`` done and report the progress (simulated s, of the run's s) every hundredth of the run."""
        self.k = k = k + 1
        if self.progress is not None and (k % self.report_every == 0 or k == self.n):
            self.progress(k * LOOP_PERIOD_US * 1e-6, self.n * LOOP_PERIOD_US * 1e-6)

    def _tick_on_grid(self):
        """:meth:`tick` for the project's dual-copter, a pure disk and a camera (:class:`_DiskOnSubstepGrid`):
        the same steps in the same order, the same numbers, with the parts' methods bound once,
        the disk's tick angle taken from the grid (the same value as its scalar form, the
        grid's first sample being the tick's time) and the plant stepped inline."""
        k = self.k
        if k >= self.n:
            return
        t_us = k * LOOP_PERIOD_US
        drone_deg = float(self.parts.drone.roll_deg)
        t_cam_us, disk_cam = self._window(k)
        self._record_and_command(k, t_us, drone_deg, float(disk_cam[0]), self._vision_read, self._controller_command)

        # 3. the plant one millisecond on (as _advance_plant, with step_into into the rolls buffer)
        t_end_us = t_us + LOOP_PERIOD_US
        rolls = self._rolls
        rolls[0] = drone_deg
        step_into = self._step_into
        pos = 1
        for u, duration_s in self._commands_over(t_us, t_end_us):
            pos += step_into(u, duration_s, rolls, pos)
        if pos != len(rolls):
            raise RuntimeError(f"run_closed_loop: the plant gave {pos - 1} sub-steps in the tick at {t_us} µs, "
                               f"expected {len(rolls) - 1}")

        # 4-5. the camera's millisecond, counted, handed to the vision
        seen_cam = disk_cam - rolls
        events = self._camera_events(t_cam_us, seen_cam)
        self.n_events += len(events)
        self._count_events(events, t_cam_us, seen_cam)
        self._vision_observe(events, t_end_us, float(seen_cam[-1]))
        self._tick_done(k)

    def _advance_plant(self, t_us, t_end_us):
        """Step the drone from ``t_us`` to ``t_end_us``, switching u at the queued times.

        Returns the ``(t_s, roll_deg)`` of each ``drone.step`` call, in order (on the grid,
        :meth:`_tick_on_grid` steps the plant inline with ``drone.step_into``).
        """
        step = self.parts.drone.step
        return [step(u, duration_s=duration_s) for u, duration_s in self._commands_over(t_us, t_end_us)]

    def _commands_over(self, t_us, t_end_us):
        """The motors' commands from ``t_us`` to ``t_end_us`` (µs): ``(u, duration_s)`` for each
        stretch of one command, in order, with the queued commands due before ``t_end_us`` taken
        from the queue (a late one from ``t_us``) and their delays counted."""
        queue = self.queue
        stretches = []
        cursor = t_us
        while queue and queue[0][0] < t_end_us:
            t_eff, u_new, t_issued = queue.pop(0)
            if t_eff < cursor:
                t_eff = cursor
            if t_eff > cursor:
                stretches.append((self.u_applied, (t_eff - cursor) * 1e-6))
                cursor = t_eff
            self.u_applied = u_new
            self.applied_delay_sum_us += t_eff - t_issued
            self.applied_count += 1
        if t_end_us > cursor:
            stretches.append((self.u_applied, (t_end_us - cursor) * 1e-6))
        return stretches

    @staticmethod
    def _samples_after(pieces, t_us):
        """The plant's samples in (t_us, t_end]: the pieces joined, each time once (start samples dropped)."""
        # (concatenate gives a new array: no second copy where it is float64 already)
        t_cat = np.concatenate([np.atleast_1d(ts) for ts, _ in pieces]).astype(float, copy=False)
        r_cat = np.concatenate([np.atleast_1d(rs) for _, rs in pieces]).astype(float, copy=False)
        later = t_cat > t_us * 1e-6 + 1e-9  # drop a start sample if the plant returns one
        # each piece after the first starts with the previous piece's end sample: one of them only
        later[1:] &= np.diff(t_cat) > 1e-9
        return t_cat[later], r_cat[later]

    def _camera_samples(self, t_us, t_end_us, drone_deg, samples):
        """The camera's (times µs, seen horizon °) of the millisecond, from any plant's samples."""
        sample_t_s, sample_roll = samples
        t_all_us = np.concatenate([[float(t_us)], np.rint(np.asarray(sample_t_s) * 1e6)])
        t_all_us[-1] = float(t_end_us)
        roll_all = np.concatenate([[drone_deg], np.asarray(sample_roll, dtype=float)])
        seen_all = self._disk_deg(t_all_us * 1e-6) - roll_all
        keep = np.concatenate([[True], np.diff(t_all_us) > 0])
        return t_all_us[keep], seen_all[keep]

    def finish(self):
        """Fill the traces left for after the run (wrapped seen horizon, the project's encoders)."""
        rec = self.rec
        rec["seen_true_deg"][:] = wrap_full(rec["disk_true_deg"] - rec["drone_true_deg"])
        if self.drone_encoder_after:
            rec["drone_encoder_deg"][:] = self.parts.drone_encoder.read(rec["drone_true_deg"])
        if self.reference_is_exact:
            # on the encoder path the "disk" is the reference itself, known exactly
            rec["disk_encoder_deg"][:] = rec["disk_true_deg"]
        elif self.disk_encoder_after:
            rec["disk_encoder_deg"][:] = self.parts.disk_encoder.read(rec["disk_true_deg"])

    def diagnostics(self):
        """The starvation counters (:attr:`ClosedLoopResult.diagnostics`)."""
        out = {}
        if self.step_counter is not None:
            out["events_per_step"] = self.step_counter.counts
            out["events_on_horizon_per_step"] = self.step_counter.counts_on
        vision_counters = getattr(self.parts.vision, "diagnostics", None)
        if vision_counters is None:
            out["hough_note"] = ("no Hough stage on the encoder path" if self.config.path == "encoder"
                                 else "the vision reports no Hough activity")
        else:
            out.update(vision_counters(self.n))
        return out


def _clock_with_period(network, period_s):
    """A clock of ``network``'s objects whose step is ``period_s`` (the first by name), or None."""
    for obj in sorted(network.objects, key=lambda obj: obj.name):
        clock = getattr(obj, "clock", None)
        if clock is not None and float(clock.dt_) == period_s:
            return clock
    return None


def _estimate_delay_ms(result, max_shift_ms=50):
    """Delay (ms) of the estimate behind the true seen horizon: the shift that best aligns them."""
    est = result.estimate_deg
    truth = result.seen_true_deg
    axial = result.config.path == "snn"
    n = len(est)
    start = n // 2
    best, best_shift = np.inf, float("nan")
    for shift in range(0, min(max_shift_ms, n - start - 1) + 1):
        a = est[start + shift:] if shift else est[start:]
        b = truth[start:n - shift]
        ok = np.isfinite(a)
        if ok.sum() < 10:
            continue
        d = axial_difference(a[ok], b[ok]) if axial else full_difference(a[ok], b[ok])
        rmse = float(np.sqrt(np.mean(np.square(d))))
        if rmse < best:
            best, best_shift = rmse, float(shift)
    return best_shift, best


def run_closed_loop(config, progress=None, parts=None):
    """Run one closed-loop experiment in one long Brian2 ``run()``.

    Parameters
    ----------
    config : ClosedLoopConfig
    progress : callable, optional
        ``progress(simulated_s, total_s)``, called about 100 times during the run.
    parts : LoopParts, optional
        The objects to couple; default :func:`build_parts` ``(config)``.

    Returns
    -------
    ClosedLoopResult
        With ``latencies`` (all measured in the run): ``event_to_vision_ms`` (mean time from an
        event to its entry into the vision: USB latency + wait for the next update, or the wait for
        the next 50 µs step), ``vision_processing_ms``, ``vision_update_rate_hz``,
        ``readout_ms`` (mean time from a command's computation to the motors),
        ``estimate_delay_ms`` and ``estimate_rmse_deg`` (shift, 0-50 ms, that best aligns the
        estimate with the true seen horizon over the second half, and the error left),
        ``command_period_ms``.
    """
    import brian2 as b2

    from models.brian_setup import collector_frozen, configure_brian

    if not isinstance(config, ClosedLoopConfig):
        raise ClosedLoopConfigError(f"run_closed_loop.config: must be a ClosedLoopConfig (got {type(config).__name__})")
    configure_brian()
    b2.seed(int(config.seed))
    if parts is None:
        parts = build_parts(config)
    loop = _Loop(config, parts, progress)
    # The loop's Network: the (first) spiking network itself, with the objects of any other
    # (the spiking PD beside the spiking vision) and the loop's operation added; or a Network
    # holding only the operation when nothing spikes.
    if parts.networks:
        network = parts.networks[0]
        for other in parts.networks[1:]:
            network.add(*[obj for obj in other.objects if obj not in network.objects])
    else:
        network = b2.Network()
    # The operation runs on a clock of the network with the loop's period where there is one (the
    # compiled vision's engine): Brian2 then steps one clock instead of two in step (same times,
    # same order of the operations, a third of its per-step cost).
    period = LOOP_PERIOD_US * b2.us
    clock = _clock_with_period(network, float(period))
    if clock is None:
        operation = b2.NetworkOperation(loop.tick, dt=period, when="start", name="closed_loop_tick")
    else:
        operation = b2.NetworkOperation(loop.tick, clock=clock, when="start", name="closed_loop_tick")
    network.add(operation)
    # the vision's own Brian2 objects for the run (the Hough activity monitor on Brian2)
    extra = list(getattr(parts.vision, "brian_objects", lambda: [])())
    if extra:
        network.add(*extra)
    wall0 = time.perf_counter()
    try:
        # the objects alive now (the network, the camera's state, ...) stay out of the cyclic
        # collector's passes during the run, Brian2's gc.collect() at its start included
        with collector_frozen():
            network.run(config.n_ticks * LOOP_PERIOD_US * b2.us)
    finally:
        network.remove(operation)
        if extra:
            network.remove(*extra)
    if loop.k != loop.n:
        raise RuntimeError(f"run_closed_loop: the loop ran {loop.k} of {loop.n} ticks")
    loop.finish()
    wall = time.perf_counter() - wall0
    rec = loop.rec
    result = ClosedLoopResult(config=config, n_events=loop.n_events, wall_s=wall, diagnostics=loop.diagnostics(),
                              **rec)
    latencies = dict(parts.vision.latencies())
    latencies["readout_ms"] = (loop.applied_delay_sum_us / loop.applied_count / 1000.0) if loop.applied_count else 0.0
    latencies["command_period_ms"] = LOOP_PERIOD_US / 1000.0
    if config.path != "encoder":
        delay, rmse = _estimate_delay_ms(result)
        latencies["estimate_delay_ms"] = delay
        latencies["estimate_rmse_deg"] = rmse
    result.latencies = latencies
    return result
