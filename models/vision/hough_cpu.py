"""The CPU baseline: Dimitrova et al.'s event-based Hough transform and Kalman filter.

Dimitrova et al. (ICRA 2020), as Vitale et al. (ICRA 2021) describe it: a Hough transform over
the events of a sliding 3 ms window, updated every 1 ms, gives the orientation of the horizon
line; a Kalman filter smooths it; the state (angle and rate) goes to the PD controller at 1 kHz.
The vote layout, the resolution, the peak extraction and the Kalman noise levels are not
published; each value chosen here is marked ``[chosen]`` in :class:`CpuHoughParameters` with its
reason.

Geometry (project convention, :mod:`plant.angles`): angles are counter-clockwise on screen from
the image's +x axis, row 0 at the top. A line of axial angle ``α`` has the direction
``d = (cos α, −sin α)`` in (column, row) coordinates and the normal ``n = (sin α, cos α)``; the
Hough transform votes, for every event and every ``α`` of the grid, for the distance
``r = (x − cx)·sin α + (y − cy)·cos α`` of the line from the image centre ``(cx, cy)``.

Timing: each update fuses the Hough measurement at the update time, the end of the window,
although the line it finds is the one of the window's middle, 1.5 ms earlier. Nothing published
says Dimitrova et al. corrected for that; the constant-velocity filter does not (it has no lag of
its own for a constant rate), so the baseline lags by about 1.5 ms plus the sensor's latency,
which :mod:`models.experiments.vision_accuracy` measures.

Full angle from polarity: the horizon's full angle ``φ`` has the dark half on the left of ``d``
(on screen). When the pattern turns counter-clockwise (rate > 0), the half-line from the hub
along ``+d`` sweeps into the dark half's former place, and its pixels turn *brighter*: ON events;
the opposite half-line makes OFF events. Turning clockwise swaps them. So the sign of the
correlation between an event's position along ``d`` and its polarity (+1 ON, −1 OFF), times the
sign of the rate, tells whether ``φ = α`` (positive) or ``φ = α + 180°`` (negative). The
correlation needs no knowledge of where the hub is.

Everything per event is vectorised NumPy: a table holds for every pixel and angle the
accumulator bin of its ``r`` (filled the first time a pixel has an event); each millisecond's events are counted per pixel, their table
rows counted into the ``(angle, r)`` accumulator with :func:`numpy.bincount`; the sliding window
adds the newest millisecond's votes and subtracts those of the millisecond that leaves it. The
table takes ``width · height · 180 · 4`` bytes (31 MB for 240×180).

The parameters, the accumulator's geometry, the trace and the error type are shared with the
compiled engine (:mod:`models.vision.hough_cpu_compiled`) in :mod:`models.vision.hough_cpu_types`;
they are importable from here under the same names.
"""

from collections import deque

import numpy as np

from models.vision.hough_cpu_compiled import CompiledCpuHoughEstimator
from models.vision.hough_cpu_types import CPU_ENGINES, CpuHoughError, CpuHoughGeometry, CpuHoughParameters, CpuHoughTrace
from models.vision.kalman import AngleRateKalman
from plant.angles import axial_difference, full_difference, wrap_axial
from plant.events import EVENT_DTYPE

# CpuHoughError, CpuHoughParameters, CpuHoughTrace and CPU_ENGINES are importable from here too
# (models.vision.hough_cpu_types, where the API reference documents them once)
__all__ = ["CpuHoughEstimator", "cpu_estimator", "run_cpu_estimator", "estimate_angles_cpu"]


class CpuHoughEstimator:
    """Incremental event-based Hough transform with a constant-velocity Kalman filter.

    Call :meth:`update` once per period (1 ms) with that period's events; the estimator keeps the
    3 ms window itself.

    Parameters
    ----------
    width, height : int
        Sensor size (pixels). Events must have ``0 <= x < width`` and ``0 <= y < height``.
    params : CpuHoughParameters, optional
        The parameters (defaults: :class:`CpuHoughParameters`).

    Attributes
    ----------
    theta_deg : numpy.ndarray
        Axial angles of the accumulator's rows (deg, in [−90, 90)).
    fresh : bool
        Whether the last :meth:`update` fused a new Hough measurement.
    measured_axial_deg : float
        The last Hough measurement (deg, axial; NaN if the last update had none).
    peak_votes : int
        Votes in the best bin at the last update.
    """

    def __init__(self, width=240, height=180, params=None):
        self.params = params if params is not None else CpuHoughParameters()
        p = self.params
        self.geometry = geometry = CpuHoughGeometry.of(width, height, p)
        self.width, self.height = geometry.width, geometry.height
        self.centre_x, self.centre_y = geometry.centre_x, geometry.centre_y
        self.theta_deg = geometry.theta_deg
        n_theta = len(self.theta_deg)
        self._sin, self._cos = geometry.sin32, geometry.cos32
        self.r_max_px, self.n_r = geometry.r_max_px, geometry.n_r
        self._row_offset = (np.arange(n_theta, dtype=np.int64) * self.n_r)[None, :]
        self._halfwidth_bins = geometry.halfwidth_bins
        self._table = np.empty((self.width * self.height, n_theta), dtype=np.int32)
        self._table_filled = np.zeros(self.width * self.height, dtype=bool)
        self.kalman = AngleRateKalman(p.measurement_noise_deg, p.acceleration_noise_deg2_s3, p.initial_rate_std_deg_s)
        self.reset()

    def reset(self):
        """Forget every event and the filter's state."""
        self._accumulator = np.zeros(len(self.theta_deg) * self.n_r, dtype=np.int64)
        self._chunks = deque()
        self.kalman.state[:] = np.nan
        self._t_last_us = None
        self._t_last_measurement_us = None
        self._rejections = 0
        self._side_known = False
        self._side_disagreements = 0
        self._angle_history = deque()
        self.fresh = False
        self.measured_axial_deg = np.nan
        self.peak_votes = 0

    # -- Hough transform -------------------------------------------------------------------
    def _table_rows(self, pixels):
        """Rows of the (pixel, angle) → accumulator-bin table for these pixel indices (int32).

        The table is filled lazily, a pixel's row the first time the pixel has an event, so a
        recording that touches a few pixels (a crop, a small pattern) never pays for the rest.
        """
        new = pixels[~self._table_filled[pixels]]
        if len(new):
            rows, columns = np.divmod(new, self.width)
            dx = (columns - self.centre_x).astype(np.float32)
            dy = (rows - self.centre_y).astype(np.float32)
            r = dx[:, None] * self._sin[None, :] + dy[:, None] * self._cos[None, :]
            r_index = np.rint((r + np.float32(self.r_max_px)) / np.float32(self.params.r_step_px)).astype(np.int32)
            self._table[new] = r_index + self._row_offset.astype(np.int32)
            self._table_filled[new] = True
        return self._table[pixels]

    def _votes(self, x, y):
        """Histogram over the flattened (angle, r) accumulator of the votes of events at pixels (x, y).

        Events on the same pixel are counted first, so each pixel's row of the table is read once
        (a moving edge makes several events per pixel); the counts are then added level by level
        (all pixels with at least 1 event, at least 2, ...), which keeps the votes integer.
        """
        size = self._accumulator.size
        if len(x) == 0:
            return np.zeros(size, dtype=np.int64)
        pixel = np.asarray(y, np.int64) * self.width + np.asarray(x, np.int64)
        used, counts = np.unique(pixel, return_counts=True)
        rows = self._table_rows(used)
        votes = np.bincount(rows.ravel(), minlength=size)
        for level in range(2, int(counts.max()) + 1):
            votes += np.bincount(rows[counts >= level].ravel(), minlength=size)
        return votes

    def _peak(self):
        """Best line of the accumulator: (axial angle unwrapped near its bin, r (px), votes)."""
        votes = self._accumulator.reshape(len(self.theta_deg), self.n_r)
        profile = votes.max(axis=1)
        k = int(np.argmax(profile))
        peak = int(profile[k])
        if peak < self.params.min_peak_votes:
            return None, None, peak
        floor = self.params.peak_fraction * peak
        n = len(profile)
        offsets = [0]
        for direction in (-1, 1):
            for step in range(1, self._halfwidth_bins + 1):
                if profile[(k + direction * step) % n] < floor:
                    break
                offsets.append(direction * step)
        offsets = np.array(offsets)
        weights = profile[(k + offsets) % n] - floor
        centroid_bins = float(np.sum(weights * offsets) / np.sum(weights))
        angle = self.theta_deg[k] + centroid_bins * self.params.theta_step_deg
        r_peak = -self.r_max_px + int(np.argmax(votes[k])) * self.params.r_step_px
        return angle, r_peak, peak

    def _side_correlation(self, angle_deg, r_px):
        """Correlation of position along the line (+d) with polarity, for events near the line."""
        if not self._chunks:
            return 0.0
        dx = np.concatenate([c[1] for c in self._chunks])
        dy = np.concatenate([c[2] for c in self._chunks])
        q = np.concatenate([c[3] for c in self._chunks])
        a = np.deg2rad(angle_deg)
        near = np.abs(dx * np.sin(a) + dy * np.cos(a) - r_px) <= self.params.inlier_band_px
        if np.count_nonzero(near) < 3:
            return 0.0
        along = dx[near] * np.cos(a) - dy[near] * np.sin(a)
        sign = q[near]
        if np.std(along) == 0 or np.std(sign) == 0:
            return 0.0
        return float(np.corrcoef(along, sign)[0, 1])

    # -- the 1 ms step ---------------------------------------------------------------------
    def update(self, events, t_now_us):
        """Take one period's events and return the state at ``t_now_us``.

        Parameters
        ----------
        events : numpy.ndarray
            Events of :data:`plant.events.EVENT_DTYPE` that arrived since the last call (those
            with ``t < t_now_us``); any order.
        t_now_us : int
            Current time (µs), not earlier than the previous call's.

        Returns
        -------
        angle_deg : float or None
            Full horizon angle (deg, in (−180, 180], dark half on the left), or None before the
            first measurement.
        rate_deg_s : float or None
            Its rate (deg/s, counter-clockwise positive), or None before the first measurement.
        """
        p = self.params
        t_now_us = int(t_now_us)
        if self._t_last_us is not None and t_now_us < self._t_last_us:
            raise CpuHoughError(
                f"CpuHoughEstimator.update: t_now_us must not go back in time "
                f"(got {t_now_us} µs after {self._t_last_us} µs)"
            )
        self._add_events(events, t_now_us)
        angle, r_peak, self.peak_votes = self._peak()
        self.fresh = False
        self.measured_axial_deg = np.nan if angle is None else float(wrap_axial(angle))
        kf = self.kalman
        if kf.initialised:
            kf.predict((t_now_us - self._t_last_us) * 1e-6)
        self._t_last_us = t_now_us
        if angle is not None:
            self._fuse(angle, r_peak, t_now_us)
        elif (
            kf.initialised
            and self._t_last_measurement_us is not None
            and t_now_us - self._t_last_measurement_us >= p.still_after_us
            and kf.rate_deg_s != 0.0
        ):
            kf.set_rate(0.0, p.side_min_rate_deg_s)
        if not kf.initialised:
            return None, None
        return kf.angle_deg, kf.rate_deg_s

    def run(self, events, grid, bounds):
        """Updates at the times ``grid`` with the events ``bounds[k]:bounds[k + 1]`` (a recording).

        Parameters
        ----------
        events : numpy.ndarray
            Events of :data:`plant.events.EVENT_DTYPE`, sorted by ``t``.
        grid : numpy.ndarray of int64
            Update times (µs), non-decreasing.
        bounds : numpy.ndarray of int64
            ``len(grid) + 1`` indices into ``events``: update ``k`` takes ``events[bounds[k]:bounds[k + 1]]``.

        Returns
        -------
        CpuHoughTrace
            One row per update.
        """
        n = len(grid)
        angle, rate = np.full(n, np.nan), np.full(n, np.nan)
        fresh, measured = np.zeros(n, dtype=bool), np.full(n, np.nan)
        for k in range(n):
            a, w = self.update(events[bounds[k]:bounds[k + 1]], grid[k])
            if a is not None:
                angle[k], rate[k] = a, w
            fresh[k] = self.fresh
            measured[k] = self.measured_axial_deg
        return CpuHoughTrace(np.asarray(grid, dtype=np.int64), angle, rate, fresh, measured)

    def _add_events(self, events, t_now_us):
        if len(events):
            x = events["x"]
            y = events["y"]
            if x.min() < 0 or x.max() >= self.width or y.min() < 0 or y.max() >= self.height:
                raise CpuHoughError(
                    f"CpuHoughEstimator.update: event coordinates must lie in [0, {self.width}) × [0, {self.height}) "
                    f"(got x in [{x.min()}, {x.max()}], y in [{y.min()}, {y.max()}])"
                )
        dx = (events["x"].astype(np.float32) - np.float32(self.centre_x)) if len(events) else np.zeros(0, np.float32)
        dy = (events["y"].astype(np.float32) - np.float32(self.centre_y)) if len(events) else np.zeros(0, np.float32)
        q = (2 * events["p"].astype(np.int8) - 1).astype(np.float32) if len(events) else np.zeros(0, np.float32)
        votes = self._votes(events["x"], events["y"]) if len(events) else self._votes((), ())
        self._accumulator += votes
        self._chunks.append((t_now_us, dx, dy, q, votes))
        while self._chunks and self._chunks[0][0] <= t_now_us - self.params.window_us:
            self._accumulator -= self._chunks.popleft()[4]

    def _fuse(self, angle, r_peak, t_now_us):
        """Fuse one Hough measurement (axial angle unwrapped near its bin) into the filter."""
        p = self.params
        kf = self.kalman
        correlation = self._side_correlation(angle, r_peak)
        if not kf.initialised:
            kf.reset(angle)
            self._accept(angle, t_now_us)
            return
        innovation = kf.innovation(angle, axial=True)
        gate = max(p.gate_deg, 3.0 * np.sqrt(kf.covariance[0, 0] + kf.measurement_variance))
        if abs(innovation) > gate:
            self._rejections += 1
            if self._rejections < p.max_consecutive_rejections:
                return
            # The line is really elsewhere: restart on the measurement, keeping the side nearest
            # to the old track (a jump of more than 90° cannot be told from a side change).
            nearest = angle if abs(full_difference(angle, kf.angle_deg)) <= 90 else angle + 180.0
            kf.reset(nearest)
            self._side_known = False
            self._angle_history.clear()
        else:
            kf.update(angle, axial=True)
        self._accept(angle, t_now_us)
        turning = self._turning_rate(t_now_us)
        # The sign of the rate is trusted only where the 1 ms rate and the 20 ms turning agree
        # (just after a reversal they do not: the polarity has already flipped, the turning not).
        sure = abs(turning) >= p.side_min_rate_deg_s and turning * kf.rate_deg_s > 0
        if sure and abs(correlation) >= p.side_min_correlation:
            implied = angle if correlation * turning > 0 else angle + 180.0
            agrees = abs(full_difference(implied, kf.angle_deg)) < 90.0
            if not self._side_known:
                if not agrees:
                    kf.flip_side()
                self._side_known = True
                self._side_disagreements = 0
            elif agrees:
                self._side_disagreements = 0
            else:
                self._side_disagreements += 1
                if self._side_disagreements >= p.side_flip_after:
                    kf.flip_side()
                    self._side_disagreements = 0

    def _turning_rate(self, t_now_us):
        """Rate (deg/s) over the last ``side_rate_baseline_us`` of the filtered angle (0 if unknown).

        The Kalman rate of one update is too noisy at low speed for its sign to be trusted; the
        axial change of the filtered angle over a longer baseline is not (and it is unaffected by
        a side flip in between).
        """
        history = self._angle_history
        history.append((t_now_us, self.kalman.angle_deg))
        while len(history) > 1 and history[1][0] <= t_now_us - self.params.side_rate_baseline_us:
            history.popleft()
        t_then, angle_then = history[0]
        if t_now_us - t_then < self.params.side_rate_baseline_us // 2:
            return 0.0
        return float(axial_difference(self.kalman.angle_deg, angle_then)) / ((t_now_us - t_then) * 1e-6)

    def _accept(self, angle, t_now_us):
        self._rejections = 0
        self._t_last_measurement_us = t_now_us
        self.fresh = True


def cpu_estimator(width=240, height=180, params=None):
    """The CPU baseline's estimator on the engine of ``params.engine``.

    Returns
    -------
    CpuHoughEstimator or models.vision.hough_cpu_compiled.CompiledCpuHoughEstimator
        Either: the same ``update(events, t_now_us)``, ``run(events, grid, bounds)``, ``fresh``,
        ``measured_axial_deg``, ``peak_votes``.
    """
    params = params if params is not None else CpuHoughParameters()
    engine = CompiledCpuHoughEstimator if params.engine == "compiled" else CpuHoughEstimator
    return engine(width, height, params)


def _check_events(events, where):
    if not isinstance(events, np.ndarray) or events.dtype.names is None or not set(EVENT_DTYPE.names) <= set(events.dtype.names):
        raise CpuHoughError(f"{where}: events must be a structured array with fields x, y, t, p (got {type(events).__name__})")


def run_cpu_estimator(events, width=240, height=180, params=None, t_start_us=None, t_end_us=None):
    """Run the CPU baseline over a whole recording at its update rate.

    Parameters
    ----------
    events : numpy.ndarray
        Events of :data:`plant.events.EVENT_DTYPE`, sorted by ``t``.
    width, height : int
        Sensor size (pixels).
    params : CpuHoughParameters, optional
        The parameters.
    t_start_us, t_end_us : int, optional
        First and last update time grid limits (µs); default: the first event's time rounded down
        to the update period, and the last event's time rounded up.

    Returns
    -------
    CpuHoughTrace
        One row per update, at ``t_start_us + k · update_period_us``, k = 1, 2, ...
    """
    _check_events(events, "run_cpu_estimator")
    estimator = cpu_estimator(width, height, params)
    period = estimator.params.update_period_us
    t = events["t"]
    if t_start_us is None:
        t_start_us = (int(t[0]) // period) * period if len(t) else 0
    if t_end_us is None:
        t_end_us = -(-(int(t[-1]) + 1) // period) * period if len(t) else t_start_us
    grid = np.arange(int(t_start_us) + period, int(t_end_us) + 1, period, dtype=np.int64)
    bounds = np.searchsorted(t, np.concatenate([[int(t_start_us)], grid]), side="left")
    return estimator.run(events, grid, bounds)


def estimate_angles_cpu(events, width=240, height=180, params=None):
    """Angle of the horizon at 1 kHz by the CPU baseline (offline).

    Parameters
    ----------
    events : numpy.ndarray
        Events of :data:`plant.events.EVENT_DTYPE`, sorted by ``t``.
    width, height : int
        Sensor size (pixels).
    params : CpuHoughParameters, optional
        The parameters.

    Returns
    -------
    t_us : numpy.ndarray of int64
        Update times (µs), every ``update_period_us``.
    angle_deg : numpy.ndarray
        Full horizon angle (deg, (−180, 180]); NaN before the first measurement.
    rate_deg_s : numpy.ndarray
        Rate (deg/s); NaN before the first measurement.
    """
    trace = run_cpu_estimator(events, width, height, params)
    return trace.t_us, trace.angle_deg, trace.rate_deg_s
