"""The mechanisms the sensitivity study sweeps (:mod:`models.experiments.sensitivity`): the registry.

A mechanism is an entry: a name, what it is, the source of its range, and its levels, each a label
and the :class:`models.loop.closed_loop.ClosedLoopConfig` settings it changes (``camera`` and
``hough`` as dicts of :class:`plant.camera.CameraParameters` and
:class:`models.vision.hough_snn.HoughParameters` settings). The rig's mechanisms enter as entries
built from :mod:`plant.disturbances` itself (:func:`rig_mechanisms`: its switches, ranges and
defaults, no number copied), each at ``off``/``low``/``nominal``/``high``; the network's and the
camera's follow them. New mechanisms (of ``plant/``) are added here; nothing else changes.
"""

from dataclasses import dataclass

from models.errors import ModelError
from models.loop.closed_loop import CPU_HOST_LATENCY_S, ClosedLoopConfig

__all__ = ["SensitivityError", "Mechanism", "WEAKER_WHEN_LARGER", "apply_changes", "rig_mechanisms", "MECHANISMS"]


class SensitivityError(ModelError, ValueError):
    """A mechanism entry or a study setting is invalid; the message names it, the value and the limit."""


@dataclass(frozen=True)
class Mechanism:
    """One mechanism of the study.

    Attributes
    ----------
    name : str
        Short name (a plain word: letters, digits, ``_``).
    description : str
        What it is, in words.
    source : str
        Where its range (and its default) come from: [paper], [other: ...] or [chosen: reason].
    levels : tuple of (str, dict)
        Each level's label and the :class:`ClosedLoopConfig` settings it changes.
    default : str
        Label of the level it takes in ``all at defaults``.
    paths : tuple of str
        Paths it acts on (``"snn"``, ``"cpu"``).
    protocols : tuple of str
        The :data:`PROTOCOLS` it is studied under (a variant that runs on Brian2 only is left out
        of the full study, whose 10 s trials at 10 speeds would take it hours).
    speeds_deg_s : tuple of float, optional
        The only speeds it is studied at (within each protocol's); None: all of the protocol's.
    """

    name: str
    description: str
    source: str
    levels: tuple
    default: str
    paths: tuple = ("snn", "cpu")
    protocols: tuple = ("full", "quick", "short")
    speeds_deg_s: tuple = None

    def __post_init__(self):
        if not self.name or not all(c.isalnum() or c == "_" for c in self.name):
            raise SensitivityError(f"Mechanism.name: must be letters, digits or _ (got {self.name!r})")
        labels = [label for label, _ in self.levels]
        if not labels or len(set(labels)) != len(labels):
            raise SensitivityError(f"Mechanism {self.name}.levels: need distinct labels (got {labels})")
        if self.default not in labels:
            raise SensitivityError(f"Mechanism {self.name}.default: {self.default!r} is not a level ({labels})")
        if not set(self.paths) <= {"snn", "cpu"} or not self.paths:
            raise SensitivityError(f"Mechanism {self.name}.paths: must be some of snn, cpu (got {self.paths})")
        for label, changes in self.levels:
            apply_changes(ClosedLoopConfig(), changes, f"Mechanism {self.name} level {label!r}")

    def changes(self, label):
        """The settings of one level."""
        return dict(self.levels)[label]

    def speeds(self, speeds):
        """The entry's speeds among ``speeds``."""
        return tuple(speeds) if self.speeds_deg_s is None else tuple(s for s in speeds if s in self.speeds_deg_s)


def apply_changes(config, changes, where="changes"):
    """``config`` (a :class:`models.loop.closed_loop.ClosedLoopConfig`) with ``changes`` applied: a
    study row's settings by name; ``camera``/``hough`` dicts merge into the config's own.

    Raises :class:`SensitivityError` naming ``where`` for a setting the config refuses."""
    merged = {}
    for key, value in changes.items():
        if key in ("camera", "hough"):
            merged[key] = {**dict(getattr(config, key)), **dict(value)}
        else:
            merged[key] = value
    try:
        return config.with_(**merged)
    except (TypeError, ValueError) as exc:
        raise SensitivityError(f"{where}: {exc}") from None


#: How the rig mechanisms of :data:`plant.disturbances.MECHANISMS` are swept [chosen]: each alone
#: at ``off`` (the baseline's rows), ``low`` (every setting that sizes it at the weak end of its
#: range), ``nominal`` (on, at :class:`plant.disturbances.RigDisturbances`' defaults) and ``high``
#: (every setting at the strong end). The ranges are the module's own, (low, high) per setting;
#: for the settings below the image motion or torque falls as the value rises, so their weak end is
#: the range's high end: the disk's distance (the image moves as f d / D), the vibration's
#: frequency and lever arm (its angle is a / (d ω²)).
WEAKER_WHEN_LARGER = frozenset({"disk_distance_m", "vibration_frequency_hz", "vibration_lever_arm_m"})

#: The rig mechanisms' entries: switch of :data:`plant.disturbances.MECHANISMS` -> (name, what it is,
#: where its range is sourced). Their numbers are all in :mod:`plant.disturbances`.
_RIG_ENTRIES = {
    "mount_imbalance_on": (
        "mount_imbalance",
        "the Kapoho Bay and its holder off the roll axis: gravity torque -m g r cos(roll + φ) turning with the "
        "drone (RigDisturbances.mount_*; torque only, the mass is in the rig's inertia). The same physics as "
        "ClosedLoopConfig.extra_mass_kg, a weight on one arm that also adds its inertia: Table I's test load, "
        "not part of the Fig. 5 rig, so it is no longer swept here",
        "[paper] \"on top of the rotating dual-copter\", φ 90°; [chosen] mass and height (none published), "
        "see RigDisturbances"),
    "vibration_on": (
        "vibration",
        "the rotors' vibration of the camera mount: rotation about the optical axis, tilt and shift "
        "(RigDisturbances.vibration_*; the camera sees the pinhole's general line)",
        "[other: ArduPilot, 40-300 Hz, 15 m/s² normal, 30 acceptable]; [chosen] lever arm of the angle, "
        "see RigDisturbances"),
    "misalignment_on": (
        "misalignment",
        "the disk's axis and the camera's optical axis offset and tilted from the roll axis "
        "(RigDisturbances.disk_axis_*, camera_*; the camera sees the pinhole's general line (θ, r))",
        "[other: Event Camera Dataset / iniVation focal length]; [chosen] tolerances (none published), "
        "see RigDisturbances"),
    "sensor_noise_on": (
        "sensor_noise",
        "the DAVIS240C's leak, shot noise and hot pixels together (RigDisturbances.sensor_*, replacing "
        "CameraParameters' good-light rates). Replaces the earlier separate background-activity and "
        "shot-noise entries (CameraParameters.leak_rate_hz, shot_noise_rate_hz): the same rates, now with "
        "the hot pixels, swept together",
        "[other: v2e, leak 0.01-0.2 Hz, shot noise up to about 10 Hz in low light]; [chosen] hot pixels, "
        "see RigDisturbances"),
    "thrust_noise_on": (
        "thrust_noise",
        "each motor's thrust jitter and the frame's own wake: an Ornstein-Uhlenbeck thrust noise per motor "
        "(RigDisturbances.thrust_noise_*)",
        "[chosen] no published level (about 1 % of hover thrust for small multirotors), see RigDisturbances"),
    "disk_ripple_on": (
        "disk_ripple",
        "the disk motor's speed ripple, once per turn (RigDisturbances.disk_ripple_*)",
        "[chosen] no published level (a friction-wheel drive under speed control), see RigDisturbances"),
}


def _rig_levels(switch):
    """The ``off``/``low``/``nominal``/``high`` levels of one rig mechanism (:data:`WEAKER_WHEN_LARGER`)."""
    from plant.disturbances import MECHANISMS as RIG_RANGES

    low, high = {switch: True}, {switch: True}
    for setting, (lo, hi, _unit) in RIG_RANGES[switch].items():
        weak, strong = (hi, lo) if setting in WEAKER_WHEN_LARGER else (lo, hi)
        low[setting], high[setting] = weak, strong
    return (("off", {switch: False}), ("low", low), ("nominal", {switch: True}), ("high", high))


def _rig_range_text(switch):
    """The settings' ranges of one rig mechanism, in words (from :data:`plant.disturbances.MECHANISMS`)."""
    from plant.disturbances import MECHANISMS as RIG_RANGES, RigDisturbances

    nominal = RigDisturbances()
    return "; ".join(f"{s} {lo:g}-{hi:g} {unit}".rstrip() + f" (nominal {getattr(nominal, s):g})"
                     for s, (lo, hi, unit) in RIG_RANGES[switch].items())


def rig_mechanisms():
    """The entries of every mechanism of :data:`plant.disturbances.MECHANISMS` (:data:`WEAKER_WHEN_LARGER`)."""
    from plant.disturbances import MECHANISMS as RIG_RANGES, RigDisturbances

    missing = sorted(set(RIG_RANGES) - set(_RIG_ENTRIES))
    if missing:
        raise SensitivityError(f"rig_mechanisms: no entry for the rig's mechanisms {missing}")
    entries = []
    for switch in RIG_RANGES:
        name, description, source = _RIG_ENTRIES[switch]
        default = "nominal" if getattr(RigDisturbances(), switch) else "off"
        entries.append(Mechanism(name=name, description=f"{description}. Ranges: {_rig_range_text(switch)}",
                                 source=source, levels=_rig_levels(switch), default=default))
    return tuple(entries)


#: The host latency levels of the CPU path (s) [other: Dimitrova et al. 2020 for the default; the
#: range 0 to it as ``models.loop.closed_loop.CPU_HOST_LATENCY_S`` gives it, and its middle].
_CPU_HOST_LEVELS_S = (0.0, round(CPU_HOST_LATENCY_S / 2, 6), CPU_HOST_LATENCY_S)

#: The registry [each entry's source in it]. Levels are the plausible range; the default is the
#: level the closed loop takes by default (``python -m models.reproduce``).
MECHANISMS = rig_mechanisms() + (
    Mechanism(
        name="cpu_latency",
        description="the host's delay of each event before the CPU estimator (ClosedLoopConfig.cpu_host_latency_s, "
                    "on top of USB_LATENCY_S and the 1 ms update): the pipeline's event-to-estimate latency",
        source="[other: Dimitrova et al. 2020, the CPU baseline on this rig, measured 12 ms from event to state "
               "estimate: the default, 6.5 ms on the host]; range 0 (the twin without host buffering) to it, and "
               "its middle [chosen, models.loop.closed_loop.CPU_HOST_LATENCY_S]",
        levels=tuple((f"{1e3 * s:g} ms on the host", {"cpu_host_latency_s": s}) for s in _CPU_HOST_LEVELS_S),
        default=f"{1e3 * CPU_HOST_LATENCY_S:g} ms on the host", paths=("cpu",)),
    Mechanism(
        name="hough_cleanup",
        description="the spiking network's clean-up rule (HoughParameters.cleanup_rule)",
        source="[chosen: the two rules of models.vision.hough_snn; the paper's network size is the ruler's, today's]",
        levels=(("ruler", {"hough": {"cleanup_rule": "ruler"}}), ("evidence", {"hough": {"cleanup_rule": "evidence"}})),
        default="ruler", paths=("snn",)),
    Mechanism(
        name="hough_decay_reading",
        description="what decays with τ = 3 steps in the Hough layer (HoughParameters.hough_decay_reading): "
                    "the voltage (current for one step), or the current into an integrating or leaky voltage",
        source="[paper] \"a decay time of 3 timesteps\", either reading; the default is today's voltage reading "
               "[chosen, models.vision.hough_snn]",
        levels=(("voltage τ 3", {"hough": {"hough_decay_reading": "voltage"}}),
                ("current τ 3, integrating v", {"hough": {"hough_decay_reading": "current"}}),
                ("current τ 3, v τ 3", {"hough": {"hough_decay_reading": "current",
                                                  "hough_voltage_decay_steps": 3.0}})),
        default="voltage τ 3", paths=("snn",), protocols=("quick", "short")),
    Mechanism(
        name="memory_hold",
        description="the memory layer's hold (HoughParameters.memory_self_weight): the last angle held by "
                    "self-excitation and averaged on, or only fresh clean-up winners in the average",
        source="[paper] the memory layer keeps the last angle \"in case the disk does not move\" (hold, the "
               "default); no hold [chosen: the variant that shows what the held angle does to the average]",
        levels=(("hold", {"hough": {"memory_self_weight": 1.0}}), ("no hold", {"hough": {"memory_self_weight": 0.0}})),
        default="hold", paths=("snn",)),
    Mechanism(
        name="input_spikes",
        description="the input cells' spikes (HoughParameters.input_spikes): graded, each adding w times its "
                    "events of the step, or binary as Loihi 1's, each adding w once",
        source="[other: Loihi 1's spikes are binary (loihi_constraints report vision: the graded-input finding)]; "
               "graded is the default [chosen, models.vision.hough_snn]",
        levels=(("graded", {"hough": {"input_spikes": "graded"}}), ("binary", {"hough": {"input_spikes": "binary"}})),
        default="graded", paths=("snn",), protocols=("quick", "short")),
)
