"""Fig. 5 under each mechanism of the rig and the network: ``python -m models.reproduce --only sensitivity``.

The study runs the tracking experiment of Fig. 5 (both paths, the disk at constant speed, the
paper's protocol as :mod:`models.experiments.tracking`'s sweep uses it: 10 s trials after the disk's
spin-up, the last 5 s analysed) at :data:`SPEEDS_DEG_S`, for

* the baseline (the closed loop's defaults),
* each mechanism of :data:`MECHANISMS` alone at each of its levels (the others at the baseline),
* all mechanisms together at their default levels (``all at defaults``: the closed loop's
  defaults, what ``python -m models.reproduce`` runs), and every rig mechanism of
  :data:`plant.disturbances.MECHANISMS` on at its nominal settings (``all on at nominal``).

The mechanisms are the entries of the registry :mod:`models.experiments.mechanisms` (the rig's
built from :mod:`plant.disturbances` itself, each at ``off``/``low``/``nominal``/``high``); new ones
are added there, nothing else changes. An entry names the paths it acts on (the other path's rows
are the baseline's). Each row runs on the compiled engine (the same spikes as Brian2) where the kernel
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

import numpy as np

from models.experiments.mechanisms import MECHANISMS, WEAKER_WHEN_LARGER, Mechanism, SensitivityError, rig_mechanisms
from models.experiments.mechanisms import apply_changes
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec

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

    return "fast" if executes(apply_changes(ClosedLoopConfig(), changes).hough_parameters()) else "brian2"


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
    return apply_changes(base, changes)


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
