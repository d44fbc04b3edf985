"""The closed loop's configuration: what one run is (:class:`ClosedLoopConfig`), what the disk
does (:class:`DiskSpec`, :class:`SetPoint`, the hand turns) and the loop's constants, each with its
source.

The loop itself is described in :mod:`models.loop.closed_loop`; the vision paths and the
controllers' adapters are in :mod:`models.loop.paths`, the parts' builder in
:mod:`models.loop.parts` and the runner in :mod:`models.loop.runner`.
"""

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from models.control.controller_cpu import RATE_WINDOW_S
from models.errors import ModelError

__all__ = [
    "PATHS", "CONTROLLERS", "READOUT_LATENCY_S", "PAPER_GAINS", "USB_LATENCY_S", "CPU_PROCESSING_S",
    "CPU_HOST_LATENCY_S", "CPU_EVENT_TO_ESTIMATE_S", "ENCODER_RATE_WINDOW_S", "SNN_RATE_SPAN_MS", "SNN_RATES",
    "LOOP_PERIOD_US", "ClosedLoopConfigError", "DiskSpec", "HAND_TURNS", "hand_turn_moves", "SetPoint",
    "ClosedLoopConfig",
]

#: Vision paths of the loop.
PATHS = ("snn", "cpu", "encoder")
#: Controllers that can close it.
CONTROLLERS = ("pd", "snn_pd")

#: Read-out latency of the chip's estimate to the host [paper, "The Adaptive SNN PD Controller"]:
#: direct memory access ≈ 0.05 ms, channel communication over the embedded CPU ≈ 1.5 ms.
READOUT_LATENCY_S = {"dma": 0.05e-3, "embedded_cpu": 1.5e-3}

#: PD gains per path [paper, "SNN Input/Output Encoding/Decoding"]: CPU vision K_P 3000, K_D 900 on
#: θ ∈ (-180°, 180°); Loihi vision K_P 2000, K_D 600 on θ ∈ (-90°, 90°). The encoder path
#: (Table I's CPU PD) uses the CPU gains.
PAPER_GAINS = {"cpu": (3000.0, 900.0), "snn": (2000.0, 600.0), "encoder": (3000.0, 900.0)}

#: Camera → host over USB, from an intensity change to the event on the host [chosen]: 4 ms. The
#: paper bounds it by "< 5 ms" (citing Mueggler et al. 2015) and gives no distribution; a fixed
#: delay near the bound keeps the CPU path's total (4 ms + ≤ 1 ms waiting for the next update +
#: :data:`CPU_PROCESSING_S`) in line with that bound plus one 1 ms update, without flattering it.
USB_LATENCY_S = 4e-3

#: Processing time of one CPU vision update (Hough over the 3 ms window + Kalman) [chosen]: 1 ms,
#: one update period: the result of the update at t is used by the command at t + 1 ms, as a host
#: that keeps up with its 1 kHz rate and no faster.
CPU_PROCESSING_S = 1e-3

#: Latency of the CPU baseline's state estimator, from an event to the estimate that includes it
#: [other: Dimitrova et al., ICRA 2020, arXiv 1911.04553, abstract: "the state estimator performs
#: with an update rate of 1 kHz and a latency determined to be 12 ms", on this rig]: 12 ms.
CPU_EVENT_TO_ESTIMATE_S = 12e-3

#: The host's share of that latency beyond the USB transfer, s: the event driver's packet
#: buffering and the operating system's scheduling between the camera's driver and the estimator
#: [chosen]: 6.5 ms, the rest of the measured 12 ms, reading "latency" as the pipeline's time
#: from an event to the estimate that includes it being out: USB 4 ms + this 6.5 ms + the mean
#: wait of 0.5 ms for the next 1 ms update + its 1 ms processing = 12 ms (the time the estimate
#: then lags the true angle, ``estimate_delay_ms``, adds the 3 ms window's and the Kalman
#: filter's own lag on top). Plausible range 0-6.5 ms: 0 ms is the twin without host
#: buffering (5.5 ms pipeline); about 3-5 ms gives the other reading of the 12 ms, as the lag of
#: the estimate behind the encoders (measured on the twin: 7-9 ms lag at 1200-200 °/s with 0 ms,
#: 10-11 ms with 3 ms). The jAER/DV event packets of up to 10 ms make a few ms plausible
#: [other: inference from their packet intervals].
CPU_HOST_LATENCY_S = round(CPU_EVENT_TO_ESTIMATE_S - USB_LATENCY_S - 0.5e-3 - CPU_PROCESSING_S, 9)

#: Window of the least-squares slope of the 20 kHz encoder readings that gives the error's rate on
#: the encoder path: :data:`models.control.controller_cpu.RATE_WINDOW_S` (10 ms, chosen there), the
#: measurement of :func:`models.loop.pd_loop.run_pd_loop`.
ENCODER_RATE_WINDOW_S = RATE_WINDOW_S

#: Span of the finite difference of the smoothed spiking estimate that gives the error's rate on
#: the snn path [chosen]: 10 ms, the moving average's own length, so that the difference compares
#: two disjoint 200-sample averages. A 1 ms difference of consecutive averages is only the
#: newest 20 raw samples minus the oldest 20 over 10 ms: with 2° bins that flickers by up to
#: ±200 °/s (K_D·3.5 rad/s ≈ 2100 of u, saturating the PD); over 10 ms the flicker is ten times
#: smaller, for 5 ms more lag beside the plant's 100 ms.
SNN_RATE_SPAN_MS = 10

#: Readings of the error's rate on the snn path (:mod:`models.loop.rate_readings`). The paper
#: gives the host the chip's angle only (its index read from a FIFO, mapped to θ ∈ (-90°, 90°),
#: averaged over 200 samples at 20 kHz) and a PD with K_D 600, and does not say how θ̇ was
#: computed [paper, "SNN Input/Output Encoding/Decoding"]; each entry is one reading of that:
#:
#: ``"difference_1ms"``, ``"difference_5ms"``, ``"difference_10ms"``
#:     the change of the smoothed estimate over 1, 5 or 10 ms (:data:`SNN_RATE_SPAN_MS`, the
#:     default [chosen]: the moving average's own length);
#: ``"window_slope"``
#:     the least-squares slope of the 200 raw 20 kHz estimates that the moving average averages;
#: ``"kalman"``
#:     a constant-velocity Kalman filter on the 1 kHz estimate with the CPU path's noise model
#:     (the CPU path's own way to a rate [paper, "Loihi vision": the chip's sliding average
#:     replaces the CPU path's Kalman filter]);
#: ``"gyro"``
#:     minus the drone's roll rate from the flight controller's IMU (the disk's rate unknown):
#:     the rate of the error only while the disk's speed is constant, and then off by its speed.
SNN_RATES = ("difference_1ms", "difference_5ms", "difference_10ms", "window_slope", "kalman", "gyro")

#: Period of the loop: commands go to the flight controller every 1 ms [paper, "ESCs and Motors"].
LOOP_PERIOD_US = 1000


class ClosedLoopConfigError(ModelError, ValueError):
    """A closed-loop setting is outside its valid range; the message names it, its value and the limit."""


@dataclass(frozen=True)
class DiskSpec:
    """What the disk does (or, on the encoder path, the drone's reference angle).

    Attributes
    ----------
    kind : {"constant", "hand_turns", "set_point"}
        ``"constant"``: the motorised wheel at ``speed_deg_s`` (°/s) after a spin-up;
        ``"hand_turns"``: hand-like moves (:class:`plant.disk.HandTurnsDisk`, seeded by ``seed``);
        ``"set_point"``: a fixed angle ``angle_deg`` (°) from t = 0 (Table I's steps).
    speed_deg_s : float
        Constant speed (°/s) for ``"constant"``.
    angle_deg : float
        Set point (°) for ``"set_point"``.
    spin_up_s : float or None
        Spin-up time (s) of the constant-speed disk; None: the disk module's default.
    seed : int
        Seed of the hand turns.
    """

    kind: str = "constant"
    speed_deg_s: float = 800.0
    angle_deg: float = 0.0
    spin_up_s: object = None
    seed: int = 0

    def __post_init__(self):
        if self.kind not in ("constant", "hand_turns", "set_point"):
            raise ClosedLoopConfigError(
                f"DiskSpec.kind: must be 'constant', 'hand_turns' or 'set_point' (got {self.kind!r})")
        if not math.isfinite(float(self.speed_deg_s)):
            raise ClosedLoopConfigError(f"DiskSpec.speed_deg_s: must be finite (got {self.speed_deg_s})")
        if self.spin_up_s is not None and not float(self.spin_up_s) >= 0:
            raise ClosedLoopConfigError(f"DiskSpec.spin_up_s: must be >= 0 s or None (got {self.spin_up_s})")

    def build(self):
        """Return the disk object (``.angle_deg(t_s)``) this spec describes."""
        if self.kind == "set_point":
            return SetPoint(self.angle_deg)
        from plant import disk as disk_module

        if self.kind == "constant":
            if self.spin_up_s is None:
                return disk_module.ConstantSpeedDisk(float(self.speed_deg_s))
            return disk_module.ConstantSpeedDisk(float(self.speed_deg_s), spin_up_s=float(self.spin_up_s))
        return disk_module.HandTurnsDisk(hand_turn_moves(self.seed))


#: Hand turns [chosen]: from t = 0.5 s, turns of 30-120° either way (a wrist turn), each in the
#: rig's hand-turn duration (0.6 s, minimum jerk: peak 1.875·120°/0.6 s = 375 °/s), with rests of
#: 0.4-1.4 s between them, drawn from the seed; generated for the first 60 s.
HAND_TURNS = {"first_s": 0.5, "min_deg": 30.0, "max_deg": 120.0, "rest_min_s": 0.4, "rest_max_s": 1.4,
              "horizon_s": 60.0}


def hand_turn_moves(seed):
    """The hand turns of :data:`HAND_TURNS` for a seed: a list of (start s, target °) pairs."""
    from plant.rig import RigParameters

    duration = RigParameters().hand_turn_duration_s
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 6]))
    moves, t, angle = [], HAND_TURNS["first_s"], 0.0
    while t < HAND_TURNS["horizon_s"]:
        angle += float(rng.uniform(HAND_TURNS["min_deg"], HAND_TURNS["max_deg"]) * rng.choice([-1.0, 1.0]))
        moves.append((t, angle))
        t += duration + float(rng.uniform(HAND_TURNS["rest_min_s"], HAND_TURNS["rest_max_s"]))
    return moves


class SetPoint:
    """A constant reference angle (°) from t = 0: the step of Table I's experiments."""

    def __init__(self, angle_deg):
        self.angle = float(angle_deg)

    def angle_deg(self, t_s):
        """Reference angle (°) at times ``t_s`` (s)."""
        if isinstance(t_s, (float, int)):
            return self.angle
        t = np.asarray(t_s, dtype=float)
        out = np.full(t.shape, self.angle)
        return out if out.ndim else float(out)

    def rate_deg_s(self, t_s):
        """Reference rate (°/s): zero."""
        if isinstance(t_s, (float, int)):
            return 0.0
        t = np.asarray(t_s, dtype=float)
        out = np.zeros(t.shape)
        return out if out.ndim else 0.0


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Everything that defines one closed-loop run; frozen, hashable and JSON-serialisable.

    Attributes
    ----------
    path : {"snn", "cpu", "encoder"}
        Where the error comes from (module docstring).
    controller : {"pd", "snn_pd"}
        CPU PD (:class:`models.control.controller_cpu.CpuPD`) or the spiking PD (:mod:`models.control.controller_snn`).
    kp, kd : float or None
        PD gains (u per rad, u per rad/s); None: the paper's gains of the path, :data:`PAPER_GAINS`.
    disk : DiskSpec
        The disk's motion (or the set point on the encoder path).
    duration_s : float
        Simulated time (s), a whole number of milliseconds.
    extra_mass_kg : float
        Weight on one arm (kg); the paper's disturbance is 0.125 kg.
    seed : int
        Seed of every random draw of the run (camera, encoders, hand turns are seeded from it).
    usb_latency_s : float
        Camera → host latency of the CPU path (s), :data:`USB_LATENCY_S`.
    cpu_host_latency_s : float
        The host's further delay of each event before the CPU estimator sees it (s),
        :data:`CPU_HOST_LATENCY_S` (6.5 ms, so that the pipeline's event → estimate latency is
        Dimitrova et al.'s measured 12 ms; range 0-6.5 ms, see there).
    cpu_processing_s : float
        Time of one CPU vision update (s), :data:`CPU_PROCESSING_S`.
    readout : {"dma", "embedded_cpu"}
        Chip → host read-out of the spiking path, :data:`READOUT_LATENCY_S`.
    roll0_deg : float
        Initial roll of the drone (°); the disk starts at its own initial angle.
    rate0_deg_s : float
        Initial roll rate of the drone (°/s): a drone launched at the disk's speed skips the
        spin-up (the quick demo).
    camera : tuple of (str, value)
        Settings of :class:`plant.camera.CameraParameters` that differ from its defaults (a dict
        or pairs; kept as sorted pairs), e.g. ``{"leak_rate_hz": 0.2}``.
    hough : tuple of (str, value)
        Settings of :class:`models.vision.hough_snn.HoughParameters` that differ from its defaults (plain
        values; ``dt`` cannot be changed here), e.g. ``{"cleanup_rule": "evidence"}``.
    snn_rate : str
        How the host reads the error's rate on the snn path, one of :data:`SNN_RATES`; default
        ``"difference_10ms"``.
    snn_unwrap : bool
        On the snn path, hand the PD the axial estimate made continuous across ±90° from the
        previous one (:class:`models.loop.rate_readings.AxialUnwrapper`) instead of the literal
        θ ∈ (-90°, 90°) the paper's mapping gives. Default False [paper: the index is "linearly
        mapped to the angle range θ ∈ (-90°, +90°)"].
    disturbances : plant.disturbances.RigDisturbances
        The rig's disturbances, each with its switch, size, range and source there
        (:data:`plant.disturbances.MECHANISMS` lists them). Their settings may also be given to
        :meth:`with_` by name (``config.with_(mount_imbalance_on=True)``).
    """

    path: str = "cpu"
    controller: str = "pd"
    kp: object = None
    kd: object = None
    disk: DiskSpec = DiskSpec()
    duration_s: float = 10.0
    extra_mass_kg: float = 0.0
    seed: int = 0
    usb_latency_s: float = USB_LATENCY_S
    cpu_processing_s: float = CPU_PROCESSING_S
    cpu_host_latency_s: float = CPU_HOST_LATENCY_S
    readout: str = "dma"
    roll0_deg: float = 0.0
    rate0_deg_s: float = 0.0
    camera: tuple = ()
    hough: tuple = ()
    disturbances: object = None
    snn_rate: str = "difference_10ms"
    snn_unwrap: bool = False

    def __post_init__(self):
        for name in ("camera", "hough"):
            object.__setattr__(self, name, _override_pairs(name, getattr(self, name)))
        from plant.disturbances import RigDisturbances
        from plant.errors import ParameterError

        if self.disturbances is None:
            object.__setattr__(self, "disturbances", RigDisturbances())
        elif isinstance(self.disturbances, dict):  # from JSON
            try:
                object.__setattr__(self, "disturbances", RigDisturbances().with_(**self.disturbances))
            except ParameterError as error:
                raise ClosedLoopConfigError(f"ClosedLoopConfig.disturbances: {error}") from None
        elif not isinstance(self.disturbances, RigDisturbances):
            raise ClosedLoopConfigError(
                f"ClosedLoopConfig.disturbances: must be a RigDisturbances (got {type(self.disturbances).__name__})")
        if self.path not in PATHS:
            raise ClosedLoopConfigError(f"ClosedLoopConfig.path: must be one of {PATHS} (got {self.path!r})")
        if self.controller not in CONTROLLERS:
            raise ClosedLoopConfigError(
                f"ClosedLoopConfig.controller: must be one of {CONTROLLERS} (got {self.controller!r})")
        if self.snn_rate not in SNN_RATES:
            raise ClosedLoopConfigError(
                f"ClosedLoopConfig.snn_rate: must be one of {SNN_RATES} (got {self.snn_rate!r})")
        if not isinstance(self.snn_unwrap, bool):
            raise ClosedLoopConfigError(f"ClosedLoopConfig.snn_unwrap: must be True or False (got {self.snn_unwrap!r})")
        if self.readout not in READOUT_LATENCY_S:
            raise ClosedLoopConfigError(
                f"ClosedLoopConfig.readout: must be one of {tuple(READOUT_LATENCY_S)} (got {self.readout!r})")
        if isinstance(self.disk, dict):  # from JSON
            object.__setattr__(self, "disk", DiskSpec(**self.disk))
        steps = float(self.duration_s) * 1000.0
        if not (steps >= 1 and abs(steps - round(steps)) < 1e-6):
            raise ClosedLoopConfigError(
                f"ClosedLoopConfig.duration_s: must be a whole number of ms >= 0.001 s (got {self.duration_s})")
        for name in ("usb_latency_s", "cpu_processing_s", "cpu_host_latency_s", "extra_mass_kg"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: must be >= 0 (got {value})")
        for name in ("usb_latency_s", "cpu_processing_s", "cpu_host_latency_s"):
            us = float(getattr(self, name)) * 1e6
            if abs(us - round(us)) > 1e-6:
                raise ClosedLoopConfigError(
                    f"ClosedLoopConfig.{name}: must be a whole number of µs (got {getattr(self, name)} s)")
        for name in ("roll0_deg", "rate0_deg_s"):
            if not math.isfinite(float(getattr(self, name))):
                raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: must be finite (got {getattr(self, name)})")
        for name in ("kp", "kd"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(float(value)) and float(value) >= 0):
                raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: must be >= 0 or None (got {value})")

    @property
    def gains(self):
        """(K_P, K_D) in use: the given ones, or the paper's for the path."""
        kp0, kd0 = PAPER_GAINS[self.path]
        return (kp0 if self.kp is None else float(self.kp), kd0 if self.kd is None else float(self.kd))

    @property
    def n_ticks(self):
        """Number of 1 ms loop periods."""
        return int(round(float(self.duration_s) * 1000.0))

    @property
    def cpu_event_latency_s(self):
        """Delay of each event from the camera to the CPU estimator (s): USB plus the host's share."""
        return float(self.usb_latency_s) + float(self.cpu_host_latency_s)

    @property
    def readout_latency_s(self):
        """Latency from the estimate to the command reaching the motors (s): the chip's read-out
        on the snn path, zero on the host-only paths."""
        return READOUT_LATENCY_S[self.readout] if self.path == "snn" else 0.0

    def to_dict(self):
        """A JSON-serialisable dict (:meth:`from_dict` inverts it).

        The settings of :data:`_LEFT_OUT_AT_DEFAULT` are left out while they have their default,
        so that a run's dict (and the key of its stored trial) is the same as before they existed.
        """
        data = asdict(self)
        for name, default in _LEFT_OUT_AT_DEFAULT.items():
            if data[name] == default:
                del data[name]
        return data

    @classmethod
    def from_dict(cls, data):
        """Build a config from :meth:`to_dict`'s output; unknown keys are refused."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ClosedLoopConfigError(f"ClosedLoopConfig: unknown settings {unknown} (known: {sorted(known)})")
        data = dict(data)
        if isinstance(data.get("disk"), dict):
            data["disk"] = DiskSpec(**data["disk"])
        return cls(**data)

    def with_(self, **changes):
        """A copy with some settings changed; settings of :attr:`disturbances` may be named directly."""
        from plant.disturbances import RigDisturbances
        from plant.errors import ParameterError

        routed = {name: changes.pop(name) for name in list(changes) if name in RigDisturbances.field_names()}
        if routed:
            base = changes.get("disturbances", self.disturbances)
            if isinstance(base, dict):
                base = RigDisturbances().with_(**base)
            try:
                changes["disturbances"] = base.with_(**routed)
            except ParameterError as error:
                raise ClosedLoopConfigError(f"ClosedLoopConfig.disturbances: {error}") from None
        return replace(self, **changes)

    def camera_parameters(self):
        """The :class:`plant.camera.CameraParameters` of the run (defaults and :attr:`camera`)."""
        from plant.camera import CameraParameters

        return CameraParameters(**dict(self.camera))

    def hough_parameters(self):
        """The :class:`models.vision.hough_snn.HoughParameters` of the run (defaults and :attr:`hough`)."""
        from models.vision.hough_snn import HoughParameters

        return HoughParameters(**dict(self.hough))


#: Settings added to :class:`ClosedLoopConfig` after trials were stored, with their defaults.
_LEFT_OUT_AT_DEFAULT = {"snn_rate": "difference_10ms", "snn_unwrap": False}


def _override_target(name):
    if name == "camera":
        from plant.camera import CameraParameters

        return CameraParameters, ()
    from models.vision.hough_snn import HoughParameters

    return HoughParameters, ("dt",)


def _override_pairs(name, value):
    """``ClosedLoopConfig.camera`` / ``.hough`` as sorted (name, value) pairs, checked by building
    the parameters they change."""
    if isinstance(value, dict):
        items = list(value.items())
    else:
        try:
            items = [tuple(pair) for pair in value]
        except TypeError:
            raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: must be a dict or (name, value) pairs "
                                        f"(got {value!r})") from None
    if not items:
        return ()
    if any(len(pair) != 2 or not isinstance(pair[0], str) for pair in items):
        raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: must be a dict or (name, value) pairs (got {value!r})")
    target, fixed = _override_target(name)
    known = {f.name for f in fields(target)} - set(fixed)
    unknown = sorted({key for key, _ in items} - known)
    if unknown:
        raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: unknown {target.__name__} settings {unknown} "
                                    f"(known: {sorted(known)})")
    pairs = tuple(sorted((key, tuple(v) if isinstance(v, list) else v) for key, v in dict(items).items()))
    try:
        target(**dict(pairs))
    except ValueError as exc:  # the parameters' own errors name the setting and its limit
        raise ClosedLoopConfigError(f"ClosedLoopConfig.{name}: {exc}") from None
    # a setting at its default is left out: the same run has one config (and one trial key)
    defaults = target()
    return tuple((key, v) for key, v in pairs if not (type(v) is type(getattr(defaults, key))
                                                        and v == getattr(defaults, key)))
