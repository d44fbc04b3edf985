"""The event camera's parameters: every value of the sensor model, with its default and its source."""

import math
from dataclasses import dataclass, fields

import numpy as np

from plant.errors import ParameterError

__all__ = ["CameraParameters", "REFRACTORY_RULES"]

#: The refractory rules :class:`CameraParameters` offers (see ``refractory_rule``).
REFRACTORY_RULES = ("drop", "defer")


@dataclass(frozen=True)
class CameraParameters:
    """Every value of the sensor model, with its default and its source.

    Parameters
    ----------
    width, height : int
        Sensor size, pixels. Default 240×180, the DAVIS240C [paper; Brandli et al. 2014].
    threshold_on_mean, threshold_off_mean : float
        Mean ON and OFF contrast thresholds, log-intensity units (natural log). Default 0.2, v2e's
        default [other: v2e, ``v2ecore/emulator.py``; ESIM uses 0.4-0.5 for its datasets].
    threshold_sigma : float
        Standard deviation of the per-pixel thresholds (fixed-pattern mismatch), log units.
        Default 0.03, v2e's default [other: v2e]; a DVS128 measured 2.1 % [other: Lichtsteiner 2008].
    threshold_min : float
        Smallest threshold a pixel may draw, log units; draws below are clipped. Default 0.01
        [chosen: keeps every threshold positive; at σ = 0.03 fewer than 1 in 10^9 pixels is clipped].
    refractory_period_us : float
        Refractory period after an event, µs. Default 500, v2e's default [other: v2e].
    refractory_rule : {"drop", "defer"}
        What a threshold crossing inside the refractory period does. ``"drop"`` (default): no
        event, but the reference still moves by the threshold, so the change is lost (the pixel's
        differencing stage is held in reset) [other: ESIM, ``event_simulator.cpp``, which updates
        the reference at every crossing and emits only outside the refractory period].
        ``"defer"``: the reference moves only with emitted events and the crossing fires at the
        period's end if still due [other: v2e, ``v2ecore/emulator.py``].
    leak_rate_hz : float
        Leak (background) ON events per pixel per second. Default 0.1, the measured DVS background
        of about one ON event per pixel per 10 s [other: Lichtsteiner 2008; iniVation guide]
        (v2e's default is 0.01 Hz).
    shot_noise_rate_hz : float
        Shot-noise events per pixel per second, ON or OFF with equal probability. Default 0.001,
        v2e's default [other: v2e].
    readout_rate_eps : float
        Read-out bandwidth of the sensor, events per second; ``math.inf`` disables the limit.
        Default 10 M events/s [other: iniVation biasing guide].
    hot_pixel_fraction : float
        Fraction of the pixels that are *hot*: abnormally active without any stimulus, the pixels
        a hot-pixel filter learns and masks [other: libcaer's DVS noise filter,
        ``CAER_FILTER_DVS_HOTPIXEL_*``]. They are drawn from the seed (their own stream) and fire
        ON events (a hot pixel is one of extreme junction leakage, whose events are leak events)
        as Poisson processes of rate ``hot_pixel_rate_hz``, besides everything else they do.
        Default 0 [chosen: no count for a DAVIS240C was found; plausible range 0-1e-3, up to
        about 40 of its 43 200 pixels, as hot-pixel filters are sized for a few tens].
    hot_pixel_rate_hz : float
        Event rate of each hot pixel, Hz. Default 100 [chosen: range 10-1000 Hz; hundreds of
        times the leak rate, else a pixel would not stand out as hot].
    """

    width: int = 240
    height: int = 180
    threshold_on_mean: float = 0.2
    threshold_off_mean: float = 0.2
    threshold_sigma: float = 0.03
    threshold_min: float = 0.01
    refractory_period_us: float = 500.0
    refractory_rule: str = "drop"
    leak_rate_hz: float = 0.1
    shot_noise_rate_hz: float = 0.001
    readout_rate_eps: float = 10e6
    hot_pixel_fraction: float = 0.0
    hot_pixel_rate_hz: float = 100.0

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not 1 <= value <= 32768:
                raise ParameterError(f"CameraParameters.{name}: must be an integer in [1, 32768] pixels (got {value!r})")
        positive = {"threshold_on_mean": "log units", "threshold_off_mean": "log units",
                    "threshold_min": "log units", "readout_rate_eps": "events/s"}
        non_negative = {"threshold_sigma": "log units", "refractory_period_us": "µs",
                        "leak_rate_hz": "Hz", "shot_noise_rate_hz": "Hz", "hot_pixel_rate_hz": "Hz"}
        for name, unit in positive.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.number)) and value > 0 and not math.isnan(value)):
                raise ParameterError(f"CameraParameters.{name}: must be > 0 {unit} (got {value!r})")
        for name, unit in non_negative.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.number)) and 0 <= value < math.inf):
                raise ParameterError(f"CameraParameters.{name}: must be finite and >= 0 {unit} (got {value!r})")
        if self.refractory_rule not in REFRACTORY_RULES:
            raise ParameterError(
                f"CameraParameters.refractory_rule: must be one of {', '.join(map(repr, REFRACTORY_RULES))} "
                f"(got {self.refractory_rule!r})"
            )
        fraction = self.hot_pixel_fraction
        if not (isinstance(fraction, (int, float, np.number)) and 0 <= fraction <= 1):
            raise ParameterError(f"CameraParameters.hot_pixel_fraction: must be in [0, 1] (got {fraction!r})")
        for name in ("threshold_on_mean", "threshold_off_mean", "threshold_min"):
            if not getattr(self, name) < math.inf:
                raise ParameterError(f"CameraParameters.{name}: must be finite (got {getattr(self, name)!r})")

    def without_noise(self):
        """The same sensor with leak and shot noise and hot pixels off and no read-out limit (for references)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(leak_rate_hz=0.0, shot_noise_rate_hz=0.0, hot_pixel_fraction=0.0, readout_rate_eps=math.inf)
        return CameraParameters(**values)
