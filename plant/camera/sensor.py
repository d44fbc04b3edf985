"""The event camera itself: :class:`EventCamera`, the pixels' state, the noise, and which kernel runs.

The sensor model is described in :mod:`plant.camera`; its values in
:mod:`plant.camera.parameters`; the per-pixel arithmetic in :mod:`plant.camera.pixel`.
"""

import math

import numpy as np

from plant.angles import wrap_full
from plant.camera import kernel_segments, readout, step, trajectory
from plant.camera.bands import build_bands
from plant.camera.kernel_one_pass import PIXEL_INT_COLUMNS, start_one_pass
from plant.camera.parameters import CameraParameters
from plant.camera.scene import EDGE_RAMP_WIDTH_PX, DiskScene
from plant.errors import ParameterError
from plant.events import EVENT_DTYPE

__all__ = ["EventCamera", "NOISE_BLOCK_US", "MAX_SEGMENT_DEG"]

#: Length of the time blocks the noise is drawn in, µs [chosen]: one random generator per block
#: (about 30 µs to create) costs 0.3 % of real time; any chunking of the calls gives the same noise.
NOISE_BLOCK_US = 10_000
#: Largest angle one internal trajectory segment spans, degrees [chosen]: a segment must span
#: less than 90° so that a pixel meets the horizon at most once in it (pieces are then cut
#: exactly where a pixel's intensity turns); 45° leaves margin and costs nothing.
MAX_SEGMENT_DEG = 45.0

# Independent random streams drawn from the seed.
_STREAM_THRESHOLDS = 1
_STREAM_NOISE = 2
_STREAM_HOT_PIXELS = 3
_STREAM_HOT_EVENTS = 4
# Offset that keeps block indices of negative times non-negative in a SeedSequence.
_BLOCK_OFFSET = 1 << 40
_NO_NOISE = (np.empty(0, dtype=np.float64), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int8))


def _cache_line_aligned_rows(n_rows, n_columns):
    """A zeroed float64 array of shape ``(n_rows, n_columns)`` whose first row starts a 64-byte cache line."""
    per_line = 64 // 8
    buffer = np.zeros(n_rows * n_columns + per_line)
    skip = (-buffer.ctypes.data % 64) // 8
    return buffer[skip:skip + n_rows * n_columns].reshape(n_rows, n_columns)


def _float_entry(index):
    """A property kept in the camera's ``_floats`` at ``index`` (None before the first call)."""

    def get(camera):
        return None if camera._time_us is None else float(camera._floats[index])

    def set(camera, value):
        camera._floats[index] = value

    return property(get, set)


class EventCamera:
    """The event camera: events of the next interval, given the seen horizon angle over it.

    Parameters
    ----------
    params : CameraParameters, optional
        The sensor model; default :class:`CameraParameters` ().
    seed : int, optional
        Seed of the per-pixel thresholds and of the noise.
    scene : plant.camera.scene.DiskScene, optional
        The scene; default the disk with the chosen reflectances, at the sensor's size.
    horizon_through_centre : bool, optional
        True (default): the coaxial rig, whose horizon always crosses the image centre (the
        compiled kernels of :mod:`plant.camera.step`). False: the horizon is a general line,
        given to :meth:`events_until` with its offset from the centre (``offset_px``), for a rig
        whose axes are not collinear (:mod:`plant.camera.kernel_line`: the same pixel model,
        slower). The thresholds and the noise are the same draws either way.

    Attributes
    ----------
    width, height : int
        Sensor size, pixels.
    threshold_on, threshold_off : numpy.ndarray
        Per-pixel contrast thresholds, log units, shape ``(height, width)`` (read only).

    Examples
    --------
    >>> cam = EventCamera(seed=0)
    >>> t_us = np.arange(0, 1001, 1000)                  # one 1 ms interval
    >>> events = cam.events_until(t_us, 1.2 * t_us / 1000)   # horizon at 0° -> 1.2°
    >>> cam.time_us
    1000.0
    """

    #: Which kernels advance the pixels: :func:`plant.camera.step.step`, which runs the one-pass
    #: kernel (:func:`plant.camera.kernel_one_pass.advance_call`) or, where the horizon moves fast between
    #: samples, the segment-by-segment one; or, when False, the segment-by-segment kernel
    #: (:func:`plant.camera.kernel_segments.advance`) alone, the reference (set on an instance before its
    #: first call). Both give the same events.
    _one_pass = True

    def __init__(self, params=None, seed=0, scene=None, horizon_through_centre=True):
        self.horizon_through_centre = bool(horizon_through_centre)
        self.params = CameraParameters() if params is None else params
        if not isinstance(self.params, CameraParameters):
            raise ParameterError(f"EventCamera.params: must be a CameraParameters (got {type(self.params).__name__})")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ParameterError(f"EventCamera.seed: must be a non-negative integer (got {seed!r})")
        self.seed = int(seed)
        p = self.params
        self.scene = DiskScene(p.width, p.height) if scene is None else scene
        if (self.scene.width, self.scene.height) != (p.width, p.height):
            raise ParameterError(
                f"EventCamera.scene: size {self.scene.width}x{self.scene.height} px must equal the sensor's "
                f"{p.width}x{p.height} px"
            )
        self.width = p.width
        self.height = p.height
        n_pixels = p.width * p.height

        rng = np.random.default_rng(np.random.SeedSequence([self.seed, _STREAM_THRESHOLDS]))
        on = np.maximum(rng.normal(p.threshold_on_mean, p.threshold_sigma, n_pixels), p.threshold_min)
        off = np.maximum(rng.normal(p.threshold_off_mean, p.threshold_sigma, n_pixels), p.threshold_min)
        self._threshold_on = on
        self._threshold_off = off

        # Per-pixel arrays of the kernel are in band order (plant.camera.bands); _band_pixels maps
        # a band position to the image index y·width + x.
        x, y = np.meshgrid(np.arange(p.width), np.arange(p.height))
        rho, phi = self.scene.polar_coordinates(x.ravel(), y.ravel())
        self._band_pixels, self._band_alpha, self._band_offsets, self._band_delta = build_bands(
            rho, phi, EDGE_RAMP_WIDTH_PX)
        order = self._band_pixels
        self._band_codes = readout.pixel_code(order % p.width, order // p.width)
        self._state = _cache_line_aligned_rows(n_pixels, len(kernel_segments.STATE_COLUMNS))
        columns = {name: self._state[:, k] for k, name in enumerate(kernel_segments.STATE_COLUMNS)}
        columns["rho"][:] = rho[order]
        columns["phi"][:] = phi[order]
        columns["gain_on"][:] = np.exp(on[order])
        columns["gain_off"][:] = np.exp(-off[order])
        columns["ready"][:] = -np.inf
        self._ref = columns["ref"]                  # views of the state's columns
        self._intensity_now = columns["intensity"]
        self._pending = np.zeros(n_pixels, dtype=np.int64)
        self._counters = np.zeros(2, dtype=np.int64)   # pending pixels, segments so far
        log_contrast = math.log(self.scene.bright_reflectance / self.scene.dark_reflectance)
        self._events_bound = kernel_segments.events_bound_per_pixel_segment(log_contrast,
                                                                            float(min(on.min(), off.min())))
        self._buffer_t = np.empty(4096, dtype=np.float64)     # event buffers of the segment-by-segment kernel
        self._buffer_pixel = np.empty(4096, dtype=np.int64)
        self._buffer_p = np.empty(4096, dtype=np.int8)
        # State of step.step: safe intervals, per-pixel integers (band, pending-list key), the
        # pending list and scratch lists, settings and running values, the events waiting on the bus.
        self._safe = np.empty((n_pixels, 2), dtype=np.float64)
        self._pixel_ints = np.zeros((n_pixels, len(PIXEL_INT_COLUMNS)), dtype=np.int64)
        self._pixel_ints[:, 0] = np.repeat(np.arange(len(self._band_offsets) - 1), np.diff(self._band_offsets))
        self._pixel_ints[:, 1] = -1
        self._lists = np.zeros((3, n_pixels), dtype=np.int64)
        rate = p.readout_rate_eps
        step_floats = {"refractory_us": float(p.refractory_period_us),
                       "drop": 1.0 if p.refractory_rule == "drop" else 0.0,
                       "ramp_width_px": float(EDGE_RAMP_WIDTH_PX), "dark": float(self.scene.dark_reflectance),
                       "bright": float(self.scene.bright_reflectance), "events_bound": float(self._events_bound),
                       "max_segment_rad": math.radians(MAX_SEGMENT_DEG),
                       "bus_interval_us": 0.0 if math.isinf(rate) else 1e6 / rate,
                       "buffer_capacity": 1024.0, "theta_rad": 0.0, "last_angle_deg": 0.0, "bus_last_us": -math.inf,
                       "motion_rad": math.nan, "by_segment": 0.0}
        self._floats = np.array([step_floats[name] for name in step.STEP_FLOATS])
        self._queue = np.empty((0, 3), dtype=np.float64)
        rate = p.readout_rate_eps
        self._bus_interval_us = 0.0 if math.isinf(rate) else 1e6 / rate
        self._bus_last_us = -np.inf
        self._queue_t = np.empty(0, dtype=np.float64)      # events waiting for the bus: output time
        self._queue_pixel = np.empty(0, dtype=np.int64)
        self._queue_p = np.empty(0, dtype=np.int8)
        self._noise_cache = {}
        self._noise_windows = {}
        n_hot = int(round(p.hot_pixel_fraction * n_pixels))
        hot_rng = np.random.default_rng(np.random.SeedSequence([self.seed, _STREAM_HOT_PIXELS]))
        self._hot_pixels = np.sort(hot_rng.choice(n_pixels, size=n_hot, replace=False)) if n_hot else \
            np.empty(0, dtype=np.int64)

        self._time_us = None
        self._line = None if self.horizon_through_centre else self._line_state(rho, phi, on, off)

    def _line_state(self, rho, phi, on, off):
        """The per-pixel arrays of the general-line kernel, in image order."""
        n_pixels = self.width * self.height
        index = np.arange(n_pixels)
        return {"rho": np.ascontiguousarray(rho, dtype=np.float64), "phi": np.ascontiguousarray(phi, dtype=np.float64),
                "u": np.ascontiguousarray(rho * np.cos(phi)), "v": np.ascontiguousarray(rho * np.sin(phi)),
                "codes": readout.pixel_code(index % self.width, index // self.width),
                "ref": np.zeros(n_pixels), "ready": np.full(n_pixels, -np.inf),
                "gain_on": np.exp(on), "gain_off": np.exp(-off), "intensity": np.zeros(n_pixels),
                "pending": np.zeros(n_pixels, dtype=np.int64), "counters": np.zeros(1, dtype=np.int64),
                "visits": np.zeros(n_pixels, dtype=np.int64),
                "sensor": (self.width, self.height) + tuple(map(float, self.scene.centre_xy)) + (float(rho.max()),),
                "offset_px": 0.0}

    # ------------------------------------------------------------------------------------------
    # Public state

    #: Unwrapped seen horizon angle at :attr:`time_us`, rad (None before the first call).
    _theta_rad = _float_entry(step.F_THETA)
    #: The caller's last angle sample, degrees (None before the first call).
    _last_angle_deg = _float_entry(step.F_LAST_ANGLE)

    @property
    def time_us(self):
        """The camera's current time, µs (None before the first call)."""
        return self._time_us

    @property
    def angle_deg(self):
        """The seen horizon full angle at :attr:`time_us`, degrees (None before the first call)."""
        return None if self._theta_rad is None else wrap_full(math.degrees(self._theta_rad))

    @property
    def threshold_on(self):
        return self._image_view(self._threshold_on)

    @property
    def threshold_off(self):
        return self._image_view(self._threshold_off)

    def _image_view(self, values):
        """A read-only view of per-pixel ``values`` (image order) as an image ``(height, width)``."""
        view = values.reshape(self.height, self.width).view()
        view.flags.writeable = False
        return view

    @property
    def reference_log_intensity(self):
        """Each pixel's memorised log intensity, shape ``(height, width)`` (a copy)."""
        image = np.empty(self._ref.size)
        image[self._band_pixels] = np.log(self._ref)
        return image.reshape(self.height, self.width)

    # ------------------------------------------------------------------------------------------

    def events_until(self, t_us, angle_deg, offset_px=None):
        """The events of the next interval.

        Parameters
        ----------
        t_us : array_like of float or int
            Sample times, µs, strictly increasing; ``t_us[0]`` must equal :attr:`time_us` (the first
            call may start anywhere). The interval is ``[t_us[0], t_us[-1])``.
        angle_deg : array_like of float
            Seen horizon full angle at those times, degrees; linear in time between samples, along
            the shorter way round (consecutive samples must differ by less than 180°). A first
            sample that differs from the angle the previous call ended at is a jump at ``t_us[0]``.
        offset_px : array_like of float, optional
            The horizon's signed offset from the image centre at those times, pixels, linear in
            between (:meth:`plant.camera.scene.DiskScene.signed_distance`); only for a camera built with
            ``horizon_through_centre=False`` (default: 0).

        Returns
        -------
        numpy.ndarray
            Events of dtype :data:`plant.events.EVENT_DTYPE`, sorted by ``t``: those that leave the
            read-out bus within the interval. Timestamps are ``floor`` of the exact event times,
            so they lie in ``[t_us[0], t_us[-1])`` when the sample times are whole microseconds.
        """
        t, angle = self._as_trajectory(t_us, angle_deg)
        if self._line is not None:
            return self._events_of_line(t, angle, offset_px)
        if offset_px is not None and np.any(np.asarray(offset_px, dtype=float) != 0.0):
            raise ParameterError("EventCamera.events_until: offset_px must be 0 for a camera whose horizon crosses "
                                 "the image centre (build it with horizon_through_centre=False)")
        if self._time_us is None:
            self._start(t[0], angle[0])
        if not self._one_pass:
            return self._events_by_segment(t, angle)
        t_end = float(t[-1])
        noise_t, noise_pixel, noise_p = self._noise_window(float(t[0]), t_end)
        code, index, events, self._queue, self._buffer_t, self._buffer_pixel, self._buffer_p = step.step(
            t, angle, self._state, self._safe, self._band_alpha, self._band_codes, self._band_offsets,
            self._band_delta, self._pixel_ints, self._lists, self._counters, self._floats, noise_t, noise_pixel,
            noise_p, self._queue, self._buffer_t, self._buffer_pixel, self._buffer_p)
        if code:
            raise ParameterError(self._trajectory_problem(code, index, t, angle))
        self._time_us = t_end
        return events

    def _events_by_segment(self, t, angle):
        """:meth:`events_until` on the segment-by-segment kernel (the one-pass kernel's reference)."""
        code, index, seg_t, seg_theta = trajectory.prepare_trajectory(
            t, angle, self._theta_rad, self._last_angle_deg, math.radians(MAX_SEGMENT_DEG))
        if code != trajectory.TRAJECTORY_OK:
            raise ParameterError(self._trajectory_problem(code, index, t, angle))
        return self._read_out(self._advance(seg_t, seg_theta), t, angle, seg_theta)

    def _read_out(self, n_signal, t, angle, seg_theta):
        """The call's events: the signal events in the buffers with the noise, through the read-out bus.

        For the kernels run from Python (segment by segment, general line); :func:`plant.camera.step.step`
        does the same in its own dispatch. Moves the camera to the call's end.
        """
        t_start, t_end = float(t[0]), float(t[-1])
        noise_t, noise_pixel, noise_p = self._noise_window(t_start, t_end)
        events = np.empty(n_signal + len(noise_t) + len(self._queue_t), dtype=EVENT_DTYPE)
        n_done, self._queue_t, self._queue_pixel, self._queue_p, self._bus_last_us = readout.finish(
            self._buffer_t, self._buffer_pixel, self._buffer_p, n_signal,
            noise_t, noise_pixel, noise_p, t_start,
            self._queue_t, self._queue_pixel, self._queue_p,
            self._bus_last_us, self._bus_interval_us, t_end, events)
        self._time_us = t_end
        self._theta_rad = float(seg_theta[-1])
        self._last_angle_deg = float(angle[-1])
        return events[:n_done]

    def _events_of_line(self, t, angle, offset_px):
        """:meth:`events_until` for a general line (:mod:`plant.camera.kernel_line`)."""
        from plant.camera import kernel_line

        line = self._line
        offset = np.zeros(len(t)) if offset_px is None else np.asarray(offset_px, dtype=np.float64)
        if offset.shape != t.shape or not np.all(np.isfinite(offset)):
            raise ParameterError(f"EventCamera.events_until: offset_px must be finite, of the shape of t_us {t.shape} "
                                 f"(got {offset.shape})")
        scene = self.scene
        if self._time_us is None:
            x, y = line["codes"] & 0xFFFF, line["codes"] >> 16
            line["ref"][:] = scene.intensity(float(angle[0]), x, y, float(offset[0]))
            line["intensity"][:] = line["ref"]
            line["offset_px"] = float(offset[0])
            self._floats[step.F_THETA] = math.radians(float(angle[0]))
            self._floats[step.F_LAST_ANGLE] = float(angle[0])
            self._time_us = float(t[0])
        code, index, seg_t, seg_theta = trajectory.prepare_trajectory(
            t, angle, self._theta_rad, self._last_angle_deg, math.radians(MAX_SEGMENT_DEG))
        if code != trajectory.TRAJECTORY_OK:
            raise ParameterError(self._trajectory_problem(code, index, t, angle))
        seg_r = np.interp(seg_t, t, offset)
        seg_r[0] = line["offset_px"]
        self._buffer_t, self._buffer_pixel, self._buffer_p, n_signal = kernel_line.advance_line(
            seg_t, seg_theta, seg_r, line["rho"], line["phi"], line["u"], line["v"], line["codes"], line["ref"], line["ready"],
            line["gain_on"], line["gain_off"], line["intensity"], line["pending"], line["counters"], line["visits"],
            line["sensor"],
            float(self.params.refractory_period_us), self.params.refractory_rule == "drop", float(EDGE_RAMP_WIDTH_PX),
            float(scene.dark_reflectance), float(scene.bright_reflectance), int(self._events_bound),
            self._buffer_t, self._buffer_pixel, self._buffer_p)
        line["offset_px"] = float(offset[-1])
        return self._read_out(n_signal, t, angle, seg_theta)

    # ------------------------------------------------------------------------------------------
    # Internals

    def _as_trajectory(self, t_us, angle_deg):
        """The trajectory as float arrays; refuse wrong shapes and a wrong start time."""
        t = np.asarray(t_us, dtype=np.float64)
        angle = np.asarray(angle_deg, dtype=np.float64)
        if t.ndim != 1 or angle.shape != t.shape or len(t) < 1:
            raise ParameterError(
                "EventCamera.events_until: t_us and angle_deg must be 1-D arrays of the same length >= 1 "
                f"(got shapes {t.shape} and {angle.shape})"
            )
        if self._time_us is not None and float(t[0]) != self._time_us:
            raise ParameterError(
                f"EventCamera.events_until: t_us[0] must equal the camera's time {self._time_us} µs (got {t[0]} µs)"
            )
        return np.ascontiguousarray(t), np.ascontiguousarray(angle)

    @staticmethod
    def _trajectory_problem(code, i, t, angle):
        """The error message for a code of :func:`plant.camera.trajectory.prepare_trajectory`."""
        where = "EventCamera.events_until"
        if code == trajectory.TRAJECTORY_NOT_FINITE:
            return f"{where}: t_us and angle_deg must be finite (got t_us[{i}] = {t[i]}, angle_deg[{i}] = {angle[i]})"
        if code == trajectory.TRAJECTORY_NOT_INCREASING:
            return f"{where}: t_us must increase strictly (t_us[{i}] = {t[i]} µs after t_us[{i - 1}] = {t[i - 1]} µs)"
        return (f"{where}: angle_deg must change by less than 180° between samples "
                f"(got {angle[i - 1]}° -> {angle[i]}° at t_us[{i - 1}] = {t[i - 1]} µs)")

    def _start(self, t0_us, angle0_deg):
        """First call: the pixels are adapted to the scene they see at ``t0_us``."""
        index = self._band_pixels
        self._ref[:] = self.scene.intensity(angle0_deg, index % self.width, index // self.width)
        self._intensity_now[:] = self._ref
        if self._one_pass:
            scene = self.scene
            start_one_pass(self._state, self._safe, self._ref.copy(), math.radians(float(angle0_deg)),
                                  float(EDGE_RAMP_WIDTH_PX), float(scene.dark_reflectance),
                                  float(scene.bright_reflectance))
        self._floats[step.F_THETA] = math.radians(float(angle0_deg))
        self._floats[step.F_LAST_ANGLE] = float(angle0_deg)
        self._time_us = float(t0_us)

    def _advance(self, seg_t, seg_theta):
        """Advance the pixels over the segments (segment by segment); the signal events are left in the buffers."""
        scene = self.scene
        segment_first_event = np.empty(len(seg_t), dtype=np.int64)
        self._buffer_t, self._buffer_pixel, self._buffer_p, n = kernel_segments.advance(
            seg_t, seg_theta, self._state, self._band_alpha, self._band_codes, self._band_offsets,
            self._band_delta, float(self.params.refractory_period_us), self.params.refractory_rule == "drop",
            float(EDGE_RAMP_WIDTH_PX),
            float(scene.dark_reflectance), float(scene.bright_reflectance), self._pending, self._counters,
            self._events_bound, self._buffer_t, self._buffer_pixel, self._buffer_p, segment_first_event)
        return n

    def _noise_block(self, block):
        """Leak and shot-noise events of one time block (its own random stream), sorted by time."""
        cached = self._noise_cache.get(block)
        if cached is not None:
            return cached
        p = self.params
        n_pixels = self.width * self.height
        duration_s = NOISE_BLOCK_US * 1e-6
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, _STREAM_NOISE, block + _BLOCK_OFFSET]))
        n_leak = int(rng.poisson(p.leak_rate_hz * n_pixels * duration_s)) if p.leak_rate_hz > 0 else 0
        n_shot = int(rng.poisson(p.shot_noise_rate_hz * n_pixels * duration_s)) if p.shot_noise_rate_hz > 0 else 0
        n = n_leak + n_shot
        if n == 0:
            block_events = _NO_NOISE
        else:
            pixel = rng.integers(0, n_pixels, n)
            uniform = rng.random(n)
            # (The polarity draw is the block's last: skipping it when empty changes no other draw.)
            shot_polarity = rng.integers(0, 2, n_shot) if n_shot else _NO_NOISE[1]
            block_events = readout.noise_events(pixel, uniform, shot_polarity, n_leak, self.width,
                                               float(block * NOISE_BLOCK_US), float(NOISE_BLOCK_US))
        if len(self._hot_pixels) and p.hot_pixel_rate_hz > 0:
            block_events = self._with_hot_pixel_events(block, block_events)
        if len(self._noise_cache) > 4:
            self._noise_cache.clear()
        self._noise_cache[block] = block_events
        return block_events

    @property
    def hot_pixels(self):
        """Image indices ``y·width + x`` of the hot pixels, sorted (read only)."""
        view = self._hot_pixels.view()
        view.flags.writeable = False
        return view

    def _with_hot_pixel_events(self, block, block_events):
        """``block_events`` with the hot pixels' ON events of the block merged in, by time (stable:
        at equal times the leak and shot events stay first)."""
        p = self.params
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, _STREAM_HOT_EVENTS, block + _BLOCK_OFFSET]))
        n = int(rng.poisson(p.hot_pixel_rate_hz * len(self._hot_pixels) * NOISE_BLOCK_US * 1e-6))
        if n == 0:
            return block_events
        index = self._hot_pixels[rng.integers(0, len(self._hot_pixels), n)]
        hot_t = float(block * NOISE_BLOCK_US) + rng.random(n) * float(NOISE_BLOCK_US)
        hot_code = readout.pixel_code(index % self.width, index // self.width)
        t = np.concatenate([block_events[0], hot_t])
        order = np.argsort(t, kind="stable")
        code = np.concatenate([block_events[1], hot_code])[order]
        polarity = np.concatenate([block_events[2], np.ones(n, dtype=np.int8)])[order]
        return t[order], code, polarity

    def _noise_window(self, t_start, t_end):
        """Noise events of the blocks that ``[t_start, t_end)`` touches, sorted by time.

        The events may extend beyond the interval on either side; :func:`plant.camera.readout.finish`
        takes those with arrival in ``[t_start, t_end)``.
        """
        p = self.params
        hot = len(self._hot_pixels) and p.hot_pixel_rate_hz > 0
        if (p.leak_rate_hz <= 0 and p.shot_noise_rate_hz <= 0 and not hot) or t_end <= t_start:
            return _NO_NOISE
        first = math.floor(t_start / NOISE_BLOCK_US)
        last = math.floor(t_end / NOISE_BLOCK_US)
        if first == last:
            return self._noise_block(first)
        key = (first, last)
        window = self._noise_windows.get(key)
        if window is None:
            blocks = [self._noise_block(block) for block in range(first, last + 1)]
            window = tuple(np.concatenate([block[i] for block in blocks]) for i in range(3))
            self._noise_windows.clear()
            self._noise_windows[key] = window
        return window
