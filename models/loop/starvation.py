"""Is the vision starved of events? Counters kept during a closed-loop run, and their summary.

Four diagnostics per trial, over the trial's analysis window (the window of its RMSE):

``events_per_step``
    Percentiles 10/50/90 of the camera's events per 50 µs step of the spiking network (an event at
    ``t`` µs belongs to step ``ceil(t / 50)``, the step it enters the chip), of all events and of
    those on the horizon: pixel centre within :data:`ON_HORIZON_PX` of the true seen horizon at the
    event's time (the line of :mod:`plant.camera.scene` through the image centre, or, for a camera on a
    misaligned or vibrating rig (:class:`plant.disturbances.CameraOnMisalignedRig`), the general line
    ``(θ, r)`` its pinhole sees; angle and offset interpolated linearly between the plant's sub-step
    samples). The same events reach both paths, so the
    numbers apply to both. Counted in the loop, one compiled pass over each millisecond's events.
``hough_active_fraction``
    Spiking path: the share of the window's 50 µs steps in which the Hough layer fires (at least one
    of its compartments spikes). CPU path: the share of its 1 ms updates that fused a new Hough
    measurement (``CpuHoughEstimator.fresh``): the same question, whether the Hough stage found a
    line, at the CPU path's own rate (``hough_active_unit`` says which).
``stale_fraction``
    Share of the window's 1 kHz ticks whose estimate is older than :data:`STALE_AFTER_MS`: its newest
    evidence (spiking path: the last step in which the Hough layer fired; CPU path: the last update
    that fused a measurement) lies more than 5 ms before the newest input the vision had when the
    estimate was made (spiking: the tick; CPU: the data time of the update read). The fixed transport
    and processing times (USB, update period, pipeline) are latency, not staleness, and are left out;
    before any evidence the estimate counts as stale.
``relative_speed_deg_s``
    Percentiles 10/50/90 of ``|d(seen angle)/dt|`` (°/s), the true seen horizon (disk − drone) at the
    1 kHz ticks, differenced over 1 ms: how fast the image moves.

The spiking path's counters come from the network itself: on the compiled engine, two integer
counters in the kernel (steps in which the watched group fired, and the last such step), read at
each tick; on Brian2, a :class:`brian2.PopulationRateMonitor` on the Hough group (one value per
step), read after the run. Both give, per tick k, the Hough-active steps in [20(k-1), 20k) and the
last active step before 20k, so the two engines give the same numbers when their spikes are the
same.
"""

import math

import numpy as np

from plant.events import EVENT_DTYPE

from numba import njit

__all__ = [
    "ON_HORIZON_PX",
    "STALE_AFTER_MS",
    "PERCENTILES",
    "STEP_US",
    "EventStepCounter",
    "count_events_per_step",
    "hough_activity_from_rates",
    "evidence_age_ms",
    "starvation_summary",
    "DIAGNOSTIC_KEYS",
    "DIAGNOSTICS_HEADER",
    "diagnostics_cells",
]

#: Distance from the horizon within which an event counts as on it (px) [chosen: 2 px, the project's definition of the diagnostics].
ON_HORIZON_PX = 2.0
#: Age above which an estimate is stale (ms) [chosen: 5 ms, five loop periods].
STALE_AFTER_MS = 5.0
#: Percentiles reported [chosen: the project's definition of the diagnostics].
PERCENTILES = (10, 50, 90)
#: The spiking network's step (µs) [paper], the unit of ``events_per_step``.
STEP_US = 50
#: The keys :func:`starvation_summary` returns (and the closed-loop results carry).
DIAGNOSTIC_KEYS = ("events_per_step", "hough_active_fraction", "stale_fraction", "relative_speed_deg_s")

_LOOP_PERIOD_US = 1000
_STEPS_PER_TICK = _LOOP_PERIOD_US // STEP_US


@njit(cache=True, nogil=True)
def count_events_per_step(events, sample_t, sample_seen_deg, sample_offset_px, geometry, counts, counts_on):
    """Add each event to its step's count, and to the on-horizon count when near the horizon.

    Parameters
    ----------
    events : numpy.ndarray
        :data:`plant.events.EVENT_DTYPE` events (fields ``x``, ``y``, ``t`` µs), sorted by time.
    sample_t, sample_seen_deg, sample_offset_px : numpy.ndarray
        The true seen horizon at increasing times (µs, float64): its angle θ (°, continuous) and its
        signed offset ``r`` from the image centre (px, along the normal ``(−sin θ, cos θ)``, as
        :meth:`plant.camera.scene.DiskScene.signed_distance` has it; zeros for a line through the
        centre), linear in between; events outside the samples take the nearest end.
    geometry : numpy.ndarray
        float64 ``[cx, cy, max_distance_px, step_us, first_step]``: the image centre (px), where
        the horizon crosses, the on-horizon distance (px), the step (µs) and the step of
        ``counts[0]``.
    counts, counts_on : numpy.ndarray
        int32 per step; events whose step falls outside are not counted.

    Returns
    -------
    int
        Events outside the arrays' steps.
    """
    cx, cy, max_distance_px = geometry[0], geometry[1], geometry[2]
    step_us, first_step = np.int64(geometry[3]), np.int64(geometry[4])
    n_samples = sample_t.shape[0]
    j = 0
    outside = 0
    for e in range(events.shape[0]):
        te = np.int64(events[e].t)
        step = -((-te) // step_us) - first_step
        if step < 0 or step >= counts.shape[0]:
            outside += 1
            continue
        counts[step] += 1
        while j < n_samples - 2 and sample_t[j + 1] <= te:
            j += 1
        if n_samples == 1 or te <= sample_t[0]:
            angle = sample_seen_deg[0]
            offset = sample_offset_px[0]
        elif te >= sample_t[n_samples - 1]:
            angle = sample_seen_deg[n_samples - 1]
            offset = sample_offset_px[n_samples - 1]
        else:
            a = (te - sample_t[j]) / (sample_t[j + 1] - sample_t[j])
            angle = sample_seen_deg[j] + a * (sample_seen_deg[j + 1] - sample_seen_deg[j])
            offset = sample_offset_px[j] + a * (sample_offset_px[j + 1] - sample_offset_px[j])
        theta = math.radians(angle)
        u = events[e].x - cx
        v = cy - events[e].y
        if abs(-u * math.sin(theta) + v * math.cos(theta) - offset) <= max_distance_px:
            counts_on[step] += 1
    return outside


class EventStepCounter:
    """The camera's events per 50 µs step over a run, all and on the horizon (int32 arrays).

    Parameters
    ----------
    n_ticks : int
        Loop periods (1 ms) of the run.
    centre_xy : (float, float)
        Image centre (px), where a horizon with no offset crosses.
    horizon_line : callable, optional
        ``horizon_line(t_us, seen_deg) -> (theta_deg, offset_px)``: the line the camera sees for
        the seen horizon (disk − roll) at those times (a misaligned or vibrating rig's general
        line); None: the line through the centre at the seen angle.
    """

    def __init__(self, n_ticks, centre_xy, horizon_line=None):
        n_steps = int(n_ticks) * _STEPS_PER_TICK + 1
        # filled now (np.full writes every page): the run's memory is held from its start, not
        # taken page by page as the counts reach them
        self.counts = np.full(n_steps, 0, dtype=np.int32)
        self.counts_on = np.full(n_steps, 0, dtype=np.int32)
        self.cx, self.cy = float(centre_xy[0]), float(centre_xy[1])
        self.geometry = np.array([self.cx, self.cy, ON_HORIZON_PX, STEP_US, 0.0])
        self.horizon_line = horizon_line
        self.outside = 0
        self._no_offsets = np.zeros(0)  # a line through the centre: its offsets (px), kept for the next call

    @classmethod
    def for_camera(cls, n_ticks, camera):
        """A counter for a camera of the project (its scene's centre; the general line of a
        :class:`plant.disturbances.CameraOnMisalignedRig`) or any with ``width``/``height``."""
        from plant.disturbances import CameraOnMisalignedRig

        line = camera.horizon_line if isinstance(camera, CameraOnMisalignedRig) else None
        scene = getattr(camera, "scene", None)
        if scene is not None and hasattr(scene, "centre_xy"):
            return cls(n_ticks, scene.centre_xy, horizon_line=line)
        params = getattr(camera, "params", None)
        width = int(getattr(params, "width", getattr(camera, "width", 240)))
        height = int(getattr(params, "height", getattr(camera, "height", 180)))
        return cls(n_ticks, ((width - 1) / 2.0, (height - 1) / 2.0), horizon_line=line)

    def add(self, events, sample_t_us, sample_seen_deg):
        """Count one millisecond's events against the seen horizon (disk − roll, °) sampled over it."""
        if len(events) == 0:
            return
        if events.dtype != EVENT_DTYPE:
            events = np.asarray(events, dtype=EVENT_DTYPE)
        t = np.asarray(sample_t_us, dtype=np.float64)
        if self.horizon_line is None:
            theta = np.asarray(sample_seen_deg, dtype=np.float64)
            if self._no_offsets.shape != theta.shape:
                self._no_offsets = np.zeros(theta.shape)
            offset = self._no_offsets
        else:
            theta, offset = self.horizon_line(t, sample_seen_deg)
            theta = np.asarray(theta, dtype=np.float64)
            offset = np.asarray(offset, dtype=np.float64)
        self.outside += count_events_per_step(events, t, theta, offset, self.geometry, self.counts, self.counts_on)


def hough_activity_from_rates(rate_per_step, n_ticks):
    """Per tick k: the steps in [20(k-1), 20k) with a Hough spike, and the last such step before 20k.

    Parameters
    ----------
    rate_per_step : array_like
        Anything positive where the layer fired in that step (a PopulationRateMonitor's rate).
    n_ticks : int

    Returns
    -------
    active_steps : numpy.ndarray
        int64, per tick (tick 0: 0).
    last_active_step : numpy.ndarray
        int64, per tick, -1 before any.
    """
    n_ticks = int(n_ticks)
    active = np.zeros(n_ticks * _STEPS_PER_TICK, dtype=bool)
    rate = np.asarray(rate_per_step, dtype=float)[:len(active)]
    active[:len(rate)] = rate > 0
    per_tick = active.reshape(n_ticks, _STEPS_PER_TICK).sum(axis=1)
    active_steps = np.zeros(n_ticks, dtype=np.int64)
    active_steps[1:] = per_tick[:-1]
    last = np.where(active, np.arange(len(active)), -1)
    last = np.maximum.accumulate(last) if len(last) else last
    last_active = np.full(n_ticks, -1, dtype=np.int64)
    if n_ticks > 1:
        last_active[1:] = last[_STEPS_PER_TICK - 1:(n_ticks - 1) * _STEPS_PER_TICK:_STEPS_PER_TICK]
    return active_steps, last_active


def evidence_age_ms(last_active_step, n_ticks):
    """Age (ms) at each tick k of the newest evidence: 20k·50 µs minus the end of the last active
    step; infinite before any."""
    k = np.arange(int(n_ticks))
    last = np.asarray(last_active_step, dtype=np.int64)
    age = (k * _STEPS_PER_TICK - (last + 1)) * (STEP_US / 1000.0)
    return np.where(last >= 0, age, np.inf)


def _percentiles(values):
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return None
    return {f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(values, PERCENTILES))}


def starvation_summary(result, window_s):
    """The four diagnostics (module docstring) of a closed-loop result over its last ``window_s``.

    Parameters
    ----------
    result : models.loop.closed_loop.ClosedLoopResult
        With ``diagnostics`` as the loop fills it (``events_per_step``, ``events_on_horizon_per_step``,
        ``hough_active``, ``hough_units_per_tick``, ``hough_active_unit``, ``evidence_age_ms``); parts
        that are missing give None with a reason in ``diagnostics_notes``.
    window_s : float
        Analysis window (s), at the end of the run.

    Returns
    -------
    dict
        :data:`DIAGNOSTIC_KEYS` and ``diagnostics_notes`` (why a value is None, what a value means).
    """
    diag = getattr(result, "diagnostics", None) or {}
    n = len(result.t_s)
    n_window = max(1, min(n, int(round(float(window_s) * 1000.0))))
    first_tick = n - n_window
    notes = {}
    out = {}
    counts = diag.get("events_per_step")
    if counts is None:
        out["events_per_step"] = None
        notes["events_per_step"] = "no camera on this path"
    else:
        # steps of the window's ticks: 20·first_tick + 1 .. 20·n (the events of tick k's millisecond)
        lo, hi = first_tick * _STEPS_PER_TICK + 1, n * _STEPS_PER_TICK + 1
        overall = _percentiles(counts[lo:hi])
        overall["on_horizon"] = _percentiles(diag["events_on_horizon_per_step"][lo:hi])
        out["events_per_step"] = overall
    active = diag.get("hough_active")
    if active is None:
        out["hough_active_fraction"] = None
        notes["hough_active_fraction"] = diag.get("hough_note", "the vision reports no Hough activity")
    else:
        units = int(diag["hough_units_per_tick"])
        # tick k holds the activity of the millisecond before it: the window's are ticks first+1 .. n-1
        window = np.asarray(active[first_tick + 1:n])
        out["hough_active_fraction"] = float(window.sum() / (units * len(window))) if len(window) else None
        notes["hough_active_fraction"] = f"share of the window's {diag['hough_active_unit']} with Hough activity"
    age = diag.get("evidence_age_ms")
    if age is None:
        out["stale_fraction"] = None
        notes["stale_fraction"] = diag.get("hough_note", "the vision reports no estimate age")
    else:
        out["stale_fraction"] = float(np.mean(np.asarray(age[first_tick:n]) > STALE_AFTER_MS))
    seen = np.degrees(np.unwrap(np.radians(np.asarray(result.seen_true_deg[first_tick:n], dtype=float))))
    dt_s = float(result.t_s[1] - result.t_s[0]) if n > 1 else 1e-3
    out["relative_speed_deg_s"] = _percentiles(np.abs(np.diff(seen)) / dt_s) if len(seen) > 1 else None
    out["diagnostics_notes"] = notes
    return out


#: Column titles of :func:`diagnostics_cells` (report tables).
DIAGNOSTICS_HEADER = ("events/step p10/50/90", "on horizon p10/50/90", "Hough active (%)", "stale (%)",
                      "seen horizon speed p10/50/90 (°/s)")


def _triple(percentiles, digits=0):
    if not percentiles:
        return "—"
    return "/".join(f"{percentiles[f'p{q}']:.{digits}f}" for q in PERCENTILES)


def _share(value):
    return "—" if value is None or not math.isfinite(value) else f"{100.0 * value:.2f}"


def diagnostics_cells(row):
    """The cells of :data:`DIAGNOSTICS_HEADER` for a result row holding :data:`DIAGNOSTIC_KEYS`."""
    events = row.get("events_per_step")
    return [_triple(events), _triple(events.get("on_horizon") if events else None),
            _share(row.get("hough_active_fraction")), _share(row.get("stale_fraction")),
            _triple(row.get("relative_speed_deg_s"))]
