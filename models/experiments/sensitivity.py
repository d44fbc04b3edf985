"""Fig. 5 under each mechanism of the rig and the network: ``python -m models.reproduce --only sensitivity``.

The study runs the tracking experiment of Fig. 5 (both paths, the disk at constant speed, the
paper's protocol as :mod:`models.experiments.reproduce`'s tracking sweep uses it: 10 s trials after the disk's
spin-up, the last 5 s analysed) at :data:`SPEEDS_DEG_S`, for

* the baseline (the closed loop's defaults),
* each mechanism of :data:`MECHANISMS` alone at each of its levels (the others at the baseline),
* all mechanisms together at their default levels (``all at defaults``: the closed loop's
  defaults, what ``python -m models.reproduce`` runs), and every rig mechanism of
  :data:`plant.disturbances.MECHANISMS` on at its nominal settings (``all on at nominal``).

The rig's mechanisms enter as entries built from :mod:`plant.disturbances` itself
(:func:`rig_mechanisms`: its switches, ranges and defaults, no number copied), each at
``off``/``low``/``nominal``/``high``.

A mechanism is an entry of the registry: a name, what it is, the source of its range, and its levels,
each a label and the :class:`models.loop.closed_loop.ClosedLoopConfig` settings it changes (``camera`` and
``hough`` as dicts of :class:`plant.camera.CameraParameters` and
:class:`models.vision.hough_snn.HoughParameters` settings). New mechanisms (of ``plant/``) are added as
entries; nothing else changes. An entry names the paths it acts on (the other path's rows are the
baseline's). Each row runs on the compiled engine (the same spikes as Brian2) where the kernel
executes its network (:func:`models.engine.fast_vision.executes`), else on Brian2.

Each row is scored as the tracking sweep scores it (:mod:`models.loop.metrics`) and carries the
starvation diagnostics (:mod:`models.loop.starvation`). The verdicts per mechanism and level
(:func:`verdicts`) ask the paper's four questions of Fig. 5:

(a) the spiking path's RMSE below the CPU path's at every high speed (:data:`HIGH_SPEEDS_DEG_S`);
(b) above it at every low speed (up to :data:`LOW_MAX_DEG_S`);
(c) both RMSEs rising with speed: Spearman's rank correlation of RMSE and speed above
    :data:`RISING_MIN_RHO` for each path over the speeds up to 1200 °/s;
(d) the spiking path tracking (not lost) at every speed up to 1200 °/s.

The trials run as a resumable sweep (:mod:`models.loop.trials`): ``--workers``, ``--scheduler``; a run
that is stopped and started again runs only the missing trials. ``--quick``: :data:`QUICK`;
:data:`PROTOCOLS` lists the others.
"""

import math
from dataclasses import dataclass

import numpy as np

from models.loop.closed_loop import CPU_HOST_LATENCY_S, ClosedLoopConfig, DiskSpec
from models.errors import ModelError

__all__ = [
    "Mechanism",
    "MECHANISMS",
    "SPEEDS_DEG_S",
    "QUICK",
    "PROTOCOLS",
    "HIGH_SPEEDS_DEG_S",
    "LOW_MAX_DEG_S",
    "RISING_MIN_RHO",
    "SensitivityError",
    "WEAKER_WHEN_LARGER",
    "rig_mechanisms",
    "study_rows",
    "row_speeds",
    "engine_for",
    "verdicts",
    "run_sensitivity",
    "render_sensitivity",
]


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
            _apply(ClosedLoopConfig(), changes, f"Mechanism {self.name} level {label!r}")

    def changes(self, label):
        """The settings of one level."""
        return dict(self.levels)[label]

    def speeds(self, speeds):
        """The entry's speeds among ``speeds``."""
        return tuple(speeds) if self.speeds_deg_s is None else tuple(s for s in speeds if s in self.speeds_deg_s)


def _apply(config, changes, where="changes"):
    """``config`` with ``changes`` applied; ``camera``/``hough`` dicts merge into the config's own."""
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

#: Disk speeds (°/s) [paper: Fig. 5 spans 100-1800 °/s; the tracking sweep's speeds, then 1400-1800].
SPEEDS_DEG_S = (100, 200, 400, 600, 800, 1000, 1200, 1400, 1600, 1800)
#: Trial length and window (s) [paper]: 10 s, the last 5 s; the disk's default spin-up.
TRIAL_S, WINDOW_S = 10.0, 5.0
#: The quick variant [chosen: for the tests]: two speeds, 0.4 s runs with the disk and the drone at
#: speed from t = 0 (no spin-up), the last 0.2 s analysed.
QUICK = {"speeds_deg_s": (400, 1200), "duration_s": 0.4, "window_s": 0.2}
#: The protocols of :func:`run_sensitivity`: ``"full"`` (the paper's), ``"quick"`` (:data:`QUICK`)
#: and ``"short"`` [chosen: the README demo's protocol, 3 s at speed from t = 0, the last 1.5 s, at
#: 400, 800 and 1200 °/s: for variants that run on Brian2 only].
PROTOCOLS = {
    "full": {"speeds_deg_s": SPEEDS_DEG_S, "duration_s": TRIAL_S, "window_s": WINDOW_S, "spin_up": True},
    "quick": {**QUICK, "spin_up": False},
    "short": {"speeds_deg_s": (400, 800, 1200), "duration_s": 3.0, "window_s": 1.5, "spin_up": False},
}
_EXPERIMENT = {"full": "sensitivity", "quick": "sensitivity_quick", "short": "sensitivity_short"}
#: Speeds that count as high for verdict (a) (°/s) [paper: "at high speed"; chosen: 1000-1200, the
#: top of the range the chip's path is said to track].
HIGH_SPEEDS_DEG_S = (1000, 1200)
#: Highest speed that counts as low for verdict (b) (°/s) [chosen: the lower third of Fig. 5's 1200].
LOW_MAX_DEG_S = 400
#: Spearman's rank correlation above which an RMSE counts as rising with speed, verdict (c) [chosen:
#: a clear majority of the pairs of speeds in order].
RISING_MIN_RHO = 0.5
#: The paper's tracking limit (°/s), verdicts (c) and (d) [paper].
TRACKED_TO_DEG_S = 1200
PATHS = ("snn", "cpu")

BASELINE = "baseline"
#: The combined rows' names: every entry at its default (the closed loop's defaults), and every
#: rig mechanism on at its nominal settings.
ALL_DEFAULTS = "all at defaults"
ALL_ON_NOMINAL = "all on at nominal"


def engine_for(changes):
    """``"fast"`` where the compiled kernel executes the spiking network of ``changes``, else ``"brian2"``."""
    from models.engine.fast_vision import executes

    return "fast" if executes(_apply(ClosedLoopConfig(), changes).hough_parameters()) else "brian2"


def _combined(mechanisms, level_of):
    """The settings of every mechanism at ``level_of(mechanism)``, merged."""
    combined = {}
    for m in mechanisms:
        for key, value in m.changes(level_of(m)).items():
            combined[key] = {**combined.get(key, {}), **value} if key in ("camera", "hough") else value
    return combined


def _nominal_or_default(mechanism):
    """A rig mechanism's ``nominal`` level (on), another entry's default."""
    return "nominal" if "nominal" in dict(mechanism.levels) else mechanism.default


def study_rows(mechanisms=MECHANISMS, protocol=None):
    """The study's rows: (mechanism name, level label, settings, paths, engine), baseline first,
    then each entry's levels, ``all at defaults`` (each entry at its default: the closed loop's
    defaults, what ``python -m models.reproduce`` runs) and ``all on at nominal`` (every rig
    mechanism on at its nominal settings, the other entries at their defaults); with ``protocol``,
    only the mechanisms studied under it."""
    if protocol is not None:
        mechanisms = [m for m in mechanisms if protocol in m.protocols]
    rows = [(BASELINE, "defaults", {}, PATHS, "fast")]
    for m in mechanisms:
        for label, changes in m.levels:
            rows.append((m.name, label, changes, m.paths, engine_for(changes)))
    combined = _combined(mechanisms, lambda m: m.default)
    rows.append((ALL_DEFAULTS, "defaults", combined, PATHS, engine_for(combined)))
    if any("nominal" in dict(m.levels) for m in mechanisms):
        nominal = _combined(mechanisms, _nominal_or_default)
        rows.append((ALL_ON_NOMINAL, "nominal", nominal, PATHS, engine_for(nominal)))
    return rows


def row_speeds(name, speeds, mechanisms=MECHANISMS):
    """The speeds of a study row among ``speeds``: an entry's own (:attr:`Mechanism.speeds_deg_s`),
    else all."""
    for m in mechanisms:
        if m.name == name:
            return m.speeds(speeds)
    return tuple(speeds)


def _config(path, speed, changes, protocol, seed):
    p = PROTOCOLS[protocol]
    if p["spin_up"]:
        base = ClosedLoopConfig(path=path, disk=DiskSpec(speed_deg_s=float(speed)), duration_s=p["duration_s"],
                                seed=seed)
    else:
        base = ClosedLoopConfig(path=path, disk=DiskSpec(speed_deg_s=float(speed), spin_up_s=0.0),
                                duration_s=p["duration_s"], rate0_deg_s=float(speed), seed=seed)
    return _apply(base, changes)


def _spec(path, speed, changes, engine, protocol, seed, label):
    from models.loop.trials import closed_loop_spec

    config = _config(path, speed, changes, protocol, seed)
    return closed_loop_spec(_EXPERIMENT[protocol], config, window_s=PROTOCOLS[protocol]["window_s"], label=label,
                            engine=engine if path == "snn" else "fast")


def _ranks(values):
    """Ranks from 1, ties given their mean rank."""
    values = np.asarray(values, dtype=float)
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    _, inverse = np.unique(values, return_inverse=True)
    return np.bincount(inverse, weights=ranks)[inverse] / np.bincount(inverse)[inverse]


def _spearman(x, y):
    """Spearman's rank correlation (ties averaged); None for fewer than 2 points, 0 for a constant."""
    if len(x) < 2:
        return None
    rx, ry = _ranks(x), _ranks(y)
    if np.std(rx) == 0 or np.std(ry) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def verdicts(table):
    """The four verdicts of one mechanism level from its rows.

    Parameters
    ----------
    table : dict
        ``{path: {speed (str or int): {"rmse_deg": float, "lost_track": bool}}}`` for ``"snn"``
        and ``"cpu"``.

    Returns
    -------
    dict
        ``a``, ``b``, ``c``, ``d``: True, False, or None where the speeds needed are missing; and
        ``reasons``: the numbers behind each, in words.
    """
    rows = {p: {int(s): r for s, r in table.get(p, {}).items()} for p in PATHS}
    both = sorted(set(rows["snn"]) & set(rows["cpu"]))

    def rmse(p, s):
        value = rows[p][s].get("rmse_deg")
        return float("nan") if value is None else float(value)

    out, reasons = {}, {}
    high = [s for s in both if s in HIGH_SPEEDS_DEG_S]
    if high:
        out["a"] = all(not rows["snn"][s]["lost_track"] and rmse("snn", s) < rmse("cpu", s) for s in high)
        reasons["a"] = "; ".join(f"{s} °/s: spiking {rmse('snn', s):.2f}°{' (lost)' if rows['snn'][s]['lost_track'] else ''}"
                                 f" vs CPU {rmse('cpu', s):.2f}°" for s in high)
    else:
        out["a"], reasons["a"] = None, "no high speed in the rows"
    low = [s for s in both if s <= LOW_MAX_DEG_S]
    if low:
        out["b"] = all(rmse("snn", s) > rmse("cpu", s) for s in low)
        reasons["b"] = "; ".join(f"{s} °/s: spiking {rmse('snn', s):.2f}° vs CPU {rmse('cpu', s):.2f}°" for s in low)
    else:
        out["b"], reasons["b"] = None, "no low speed in the rows"
    rising, rho_text = [], []
    for p in PATHS:
        speeds = [s for s in sorted(rows[p]) if s <= TRACKED_TO_DEG_S and math.isfinite(rmse(p, s))]
        rho = _spearman(speeds, [rmse(p, s) for s in speeds])
        rising.append(None if rho is None else rho > RISING_MIN_RHO)
        rho_text.append(f"{p} ρ = {'—' if rho is None else f'{rho:.2f}'}")
    out["c"] = None if None in rising else all(rising)
    reasons["c"] = ", ".join(rho_text) + f" (rising: ρ > {RISING_MIN_RHO})"
    tracked = [s for s in sorted(rows["snn"]) if s <= TRACKED_TO_DEG_S]
    if tracked and max(tracked) >= TRACKED_TO_DEG_S:
        lost = [s for s in tracked if rows["snn"][s]["lost_track"]]
        out["d"] = not lost
        reasons["d"] = "lost at " + ", ".join(f"{s}" for s in lost) + " °/s" if lost else "tracked at every speed"
    else:
        out["d"], reasons["d"] = None, f"no spiking row at {TRACKED_TO_DEG_S} °/s"
    out["reasons"] = reasons
    return out


def _row(result, ctx, spec):
    from models.experiments.tracking import tracking_row

    return tracking_row(result, ctx, spec)


def run_sensitivity(ctx, mechanisms=MECHANISMS, speeds=None, protocol=None):
    """Run the study (module docstring) in ``ctx`` (a :class:`models.experiments.reproduce.Context`).

    Parameters
    ----------
    ctx : models.experiments.reproduce.Context
    mechanisms : sequence of Mechanism
        The registry to study (default :data:`MECHANISMS`).
    speeds : sequence of float, optional
        Disk speeds (°/s); default the protocol's.
    protocol : {"full", "quick", "short"}, optional
        :data:`PROTOCOLS`; default ``"quick"`` with ``ctx.quick``, else ``"full"``.

    Returns
    -------
    dict
        ``rows``: ``{mechanism: {level: {path: {speed: row}}}}`` (rows as the tracking sweep's, with
        the diagnostics); ``verdicts``: ``{mechanism: {level: verdicts(...)}}``; ``mechanisms``:
        each entry's description, source, default and paths; ``speeds_deg_s``; ``protocol``.
    """
    protocol = protocol or ("quick" if ctx.quick else "full")
    if protocol not in PROTOCOLS:
        raise SensitivityError(f"run_sensitivity.protocol: must be one of {sorted(PROTOCOLS)} (got {protocol!r})")
    speeds = tuple(speeds if speeds is not None else PROTOCOLS[protocol]["speeds_deg_s"])
    mechanisms = [m for m in mechanisms if protocol in m.protocols]
    study = study_rows(mechanisms)
    jobs, specs = [], []
    for name, label, changes, paths, engine in study:
        for path in paths:
            for speed in row_speeds(name, speeds, mechanisms):
                jobs.append((name, label, path, speed))
                specs.append(_spec(path, speed, changes, engine, protocol, ctx.seed,
                                   f"{name} {label} {path} {speed}°/s"))
    results = ctx.sweep(specs, f"sensitivity ({len(specs)} trials)")
    rows = {}
    for (name, label, path, speed), spec, result in zip(jobs, specs, results):
        rows.setdefault(name, {}).setdefault(label, {}).setdefault(path, {})[str(speed)] = _row(result, ctx, spec)
    # a path a mechanism does not act on keeps the baseline's rows
    base = rows[BASELINE]["defaults"]
    for name, label, _, paths, _ in study:
        for path in PATHS:
            if path not in paths:
                kept = row_speeds(name, speeds, mechanisms)
                rows[name][label][path] = {s: r for s, r in base[path].items() if int(s) in kept}
    out_verdicts = {name: {label: verdicts(levels[label]) for label in levels} for name, levels in rows.items()}
    described = {m.name: {"description": m.description, "source": m.source, "default": m.default,
                          "paths": list(m.paths), "levels": [lb for lb, _ in m.levels],
                          "speeds_deg_s": list(m.speeds(speeds)),
                          "engines": {lb: engine_for(ch) for lb, ch in m.levels}}
                 for m in mechanisms}
    out = {"rows": rows, "verdicts": out_verdicts, "mechanisms": described, "speeds_deg_s": list(speeds),
           "protocol": protocol}
    figure_sensitivity(ctx.out / "sensitivity_rmse.png", out)
    return out


def figure_sensitivity(path, study):
    """One figure: RMSE against speed, one panel per mechanism (the baseline and the two combined
    rows in the first), each level a colour, the spiking path solid, the CPU path dashed, lost runs as x."""
    from models.experiments.outputs import pyplot as _pyplot, save_figure as _save

    plt = _pyplot()
    names = [BASELINE] + [n for n in study["rows"] if n not in (BASELINE, ALL_DEFAULTS, ALL_ON_NOMINAL)]
    cols = min(3, len(names))
    nrows = -(-len(names) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False, sharex=True)
    for ax, name in zip(axes.ravel(), names):
        levels = dict(study["rows"][name])
        if name == BASELINE:
            levels = {"baseline": levels["defaults"]}
            for combined in (ALL_DEFAULTS, ALL_ON_NOMINAL):
                for label, table in study["rows"].get(combined, {}).items():
                    levels[combined] = table
        for i, (label, table) in enumerate(levels.items()):
            colour = plt.cm.viridis(i / max(1, len(levels) - 1))
            for vision, style in (("snn", "-"), ("cpu", "--")):
                points = sorted((int(s), r) for s, r in table.get(vision, {}).items())
                if not points:
                    continue
                x = [s for s, _ in points]
                y = [r["rmse_deg"] for _, r in points]
                ax.plot(x, y, style, color=colour, label=f"{label} ({'spiking' if vision == 'snn' else 'CPU'})")
                lost = [(s, r["rmse_deg"]) for s, r in points if r["lost_track"]]
                if lost:
                    ax.plot(*zip(*lost), "x", color=colour, markersize=8)
        ax.set_title(name, fontsize=9)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("disk speed (°/s)")
    for ax in axes[:, 0]:
        ax.set_ylabel("RMSE (°)")
    fig.suptitle("Fig. 5 under each mechanism: spiking path solid, CPU path dashed, x = line lost", fontsize=10)
    _save(fig, path)


def _mark(value):
    return "—" if value is None else ("yes" if value else "no")


def render_sensitivity(study, figure="sensitivity_rmse.png"):
    """The study's section of report.md (also the table of ``docs/sensitivity.md``)."""
    from models.experiments.outputs import fmt as _fmt
    from models.loop.starvation import DIAGNOSTICS_HEADER, diagnostics_cells

    p = PROTOCOLS[study.get("protocol", "full")]
    protocol = (f"{p['duration_s']:g} s runs after the disk's spin-up, the last {p['window_s']:g} s" if p["spin_up"]
                else f"{p['duration_s']:g} s runs, disk and drone at speed from t = 0, the last {p['window_s']:g} s")
    lines = ["## Sensitivity of Fig. 5 to the mechanisms of the rig and the network", "",
             f"Both paths at {', '.join(str(s) for s in study['speeds_deg_s'])} °/s ({protocol}; an entry with "
             "its own speeds has them in the table of mechanisms); each mechanism "
             "alone at each level, the others at the baseline; then all at their defaults (`all at defaults`: "
             "the closed loop's defaults) and every rig mechanism on at its nominal settings (`all on at "
             "nominal`). RMSE after the best "
             "delay, modulo 180° (spiking) and 360° (CPU); the spiking path's RMSE modulo 360° and its 180° slips "
             "beside it. Verdicts: (a) spiking below CPU at high speed "
             f"({'/'.join(str(s) for s in HIGH_SPEEDS_DEG_S)} °/s), (b) above it at low speed (≤ {LOW_MAX_DEG_S} °/s), "
             f"(c) both rising with speed (Spearman ρ > {RISING_MIN_RHO} up to {TRACKED_TO_DEG_S} °/s), (d) spiking "
             f"tracks to {TRACKED_TO_DEG_S} °/s.", "", "### Mechanisms", "",
             "| mechanism | what | levels | default | paths | speeds (°/s) | source of the range |",
             "|---|---|---|---|---|---|---|"]
    for name, m in study["mechanisms"].items():
        speeds = m.get("speeds_deg_s") or study["speeds_deg_s"]
        lines.append(f"| {name} | {m['description']} | {', '.join(m['levels'])} | {m['default']} | "
                     f"{', '.join(m['paths'])} | {', '.join(str(s) for s in speeds)} | {m['source']} |")
    lines += ["", "### Verdict per mechanism", "",
              "The levels at which each verdict holds (the numbers are in the next table):", ""]
    questions = {"a": "spiking below CPU at high speed", "b": "above it at low speed",
                 "c": "both rising with speed", "d": f"spiking tracks to {TRACKED_TO_DEG_S} °/s"}
    for name, levels in study["verdicts"].items():
        parts = []
        for key, question in questions.items():
            holding = [label for label, v in levels.items() if v[key]]
            parts.append(f"({key}) {question}: {', '.join(holding) if holding else 'at no level'}")
        lines.append(f"- **{name}**: " + "; ".join(parts) + ".")
    lines += ["", "### Verdicts", "", "| mechanism | level | (a) | (b) | (c) | (d) | the numbers |",
              "|---|---|---|---|---|---|---|"]
    for name, levels in study["verdicts"].items():
        for label, v in levels.items():
            reasons = v["reasons"]
            lines.append(f"| {name} | {label} | {_mark(v['a'])} | {_mark(v['b'])} | {_mark(v['c'])} | "
                         f"{_mark(v['d'])} | (a) {reasons['a']}; (c) {reasons['c']}; (d) {reasons['d']} |")
    lines += ["", f"![RMSE against speed per mechanism]({figure})", "", "### Every row", "",
              "| mechanism | level | speed (°/s) | path | RMSE (°) | RMSE mod 360° (°) | 180° slips | lost | "
              + " | ".join(DIAGNOSTICS_HEADER) + " |", "|---|---|---|---|---|---|---|---|" + "---|" * len(DIAGNOSTICS_HEADER)]
    for name, levels in study["rows"].items():
        for label, table in levels.items():
            for speed in study["speeds_deg_s"]:
                for path in PATHS:
                    r = table.get(path, {}).get(str(speed))
                    if r is None:
                        continue
                    lines.append(f"| {name} | {label} | {speed} | {path} | {_fmt(r.get('rmse_deg'))} | "
                                 f"{_fmt(r.get('rmse_deg_360'))} | {_fmt(r.get('slips_180'))} | "
                                 f"{_fmt(r.get('lost_track'))} | " + " | ".join(diagnostics_cells(r)) + " |")
    lines.append("")
    return "\n".join(lines)
