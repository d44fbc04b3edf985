"""Reproduce the paper's closed-loop results: ``python -m models.reproduce``.

Usage::

    python -m models.reproduce [--quick] [--only NAME[,NAME...]] [--out DIR] [--workers N]
                               [--scheduler ADDRESS] [--engine fast|brian2] [--seed N]

Experiments (``--only`` picks some; all by default):

``tracking``
    The disk at constant 100 … 1200 °/s, 10 s each, on both paths, and then faster in steps of
    :data:`SPEED_STEP_DEG_S` until each path loses the line (at most :data:`MAX_SPEED_DEG_S`);
    RMSE between the drone's and the disk's encoders over the last 5 s after the plant's delay
    (:mod:`models.loop.metrics`). Fig. 5 as ``fig5_tracking_rmse.png``, the error traces as
    ``tracking_traces.png``.
``hand_turns``
    The disk turned by hand-like moves for 10 s, both paths (Fig. 6): ``fig6_hand_turns.png``.
``table1``
    Table I: set points +20°, −20°, +30°, −30°, +40°, −40° held for 10 s each with encoder
    feedback, with and without 125 g on one arm, CPU PD and the adaptive spiking PD: the protocol,
    trials and scores of :mod:`models.experiments.table1` (one continuous run per controller and
    load), the same Table I as ``python -m models.adaptation``.
``latency``
    Latencies and update rates of both pipelines, measured in short runs at 800 °/s:
    ``latency.png``; plus the motor plant's command-step delay.
``core_map``
    The Loihi core mapping of both networks on the paper's Kapoho Bay
    (``python -m loihi_constraints report paper``), in ``DIR/core_map/``.
``sensitivity`` (only with ``--only``)
    Fig. 5 under each mechanism of the rig and the network (:mod:`models.experiments.sensitivity`), on the
    compiled engine: ``sensitivity_rmse.png``, its table and a verdict per mechanism.

``--quick`` runs only a few seconds of tracking at 800 °/s on both paths (the README's demo);
with ``--only sensitivity``, the study's quick variant (two speeds, 0.4 s runs).

Everything goes to ``DIR`` (default ``out/reproduce``): ``results.json``, the figures,
``report.md`` (every number beside the paper's), and ``trials/`` with one result file per trial.
A run that is stopped and started again runs only the trials that are missing
(:mod:`models.loop.trials`). Bad input prints one line ``error: ...`` and exits with code 2.
"""

import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser

from models.experiments.paper_numbers import (PAPER_LATENCY, PAPER_TABLE_I, PAPER_TRACKING, TABLE_I_SET_POINTS_DEG,
                                              set_point_label)
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.starvation import DIAGNOSTIC_KEYS, DIAGNOSTICS_HEADER, diagnostics_cells
from models.loop.trials import (SweepLockedError, TrialError, closed_loop_spec, folder_lock, result_path, run_sweep,
                           write_json_atomic)

__all__ = [
    "EXPERIMENTS",
    "BASE_SPEEDS_DEG_S",
    "SPEED_STEP_DEG_S",
    "MAX_SPEED_DEG_S",
    "QUICK",
    "PAPER",
    "main",
]

#: The experiments, in the order they run.
EXPERIMENTS = ("tracking", "hand_turns", "table1", "latency", "core_map")
#: Experiments run only when ``--only`` names them (:mod:`models.experiments.sensitivity`: hundreds of trials).
OPTIONAL_EXPERIMENTS = ("sensitivity",)
#: Disk speeds of Fig. 5 (°/s) [paper, "Experiments" and Fig. 5].
BASE_SPEEDS_DEG_S = (100, 200, 400, 600, 800, 1000, 1200)
#: Step of the speeds beyond 1200 °/s, until a path loses the line (°/s) [chosen]: the base
#: sweep's own spacing at its top.
SPEED_STEP_DEG_S = 200
#: Highest speed tried (°/s) [chosen]: 2400, twice the paper's highest; the rig's u saturates
#: well before (drag alone needs about 3000 units of u at 2000 °/s).
MAX_SPEED_DEG_S = 2400
#: Trial length and analysis window (s) [paper]: 10 s, the last 5 s analysed.
TRIAL_S, WINDOW_S = 10.0, 5.0
#: The quick demo [chosen]: 3 s at 800 °/s, the disk at full speed from t = 0 and the drone
#: launched at the same speed (no spin-up, whose transient outlasts a few seconds: with the rig's
#: 4 s spin-up the CPU path settles only after ~5 s), the last 1.5 s analysed.
QUICK = {"speed_deg_s": 800.0, "duration_s": 3.0, "spin_up_s": 0.0, "window_s": 1.5}
#: Latency runs [chosen]: 3 s at 800 °/s after a 1 s spin-up, the second half measured.
LATENCY_RUN = {"speed_deg_s": 800.0, "duration_s": 3.0, "spin_up_s": 1.0}

#: The paper's numbers beside which the report puts ours (:mod:`models.experiments.paper_numbers`).
PAPER = {"table1": PAPER_TABLE_I, "tracking": PAPER_TRACKING, "latency": PAPER_LATENCY}

PATHS = ("snn", "cpu")
PATH_NAMES = {"snn": "spiking (Loihi) vision", "cpu": "CPU vision"}


class UsageError(Exception):
    """Bad command-line input: printed as one ``error: ...`` line, exit code 2."""


def _parser():
    parser = ArgumentParser(prog="python -m models.reproduce", description=__doc__.split("\n\n")[0],
                            error_type=UsageError)
    parser.add_argument("--quick", action="store_true",
                        help="only a few seconds of tracking at 800 °/s on both paths (the demo); with --only "
                             "sensitivity the study's quick variant")
    parser.add_argument("--only", default=None, metavar="NAME[,NAME...]",
                        help=f"run only these experiments: {', '.join(EXPERIMENTS)} (all by default), or "
                             f"{', '.join(OPTIONAL_EXPERIMENTS)} (only when named)")
    parser.add_argument("--out", default="out/reproduce", metavar="DIR", help="output folder (default out/reproduce)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="Dask worker processes of the local cluster (default: one per core, at most one "
                             "per trial; 0 runs the trials in this process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of an existing Dask scheduler (tcp://host:8786) instead of a local cluster")
    parser.add_argument("--engine", default="fast", choices=("fast", "brian2"),
                        help="engine of the spiking networks: the compiled kernels of models.engine.fast_vision and "
                             "models.engine.fast_controller (default; the same spikes, faster) or Brian2's runtime")
    parser.add_argument("--seed", type=int, default=0, help="seed of every trial (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _parse(argv):
    args = _parser().parse_args(argv)
    if args.only is None:
        args.experiments = ["tracking"] if args.quick else list(EXPERIMENTS)
    else:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        every = EXPERIMENTS + OPTIONAL_EXPERIMENTS
        unknown = [n for n in names if n not in every]
        if not names or unknown:
            raise UsageError(f"--only: unknown experiment {', '.join(unknown) or repr(args.only)} "
                             f"(choose from {', '.join(every)})")
        if args.quick and not set(names) <= {"tracking", "sensitivity"}:
            raise UsageError("--quick runs the tracking demo or the quick sensitivity study only; leave out --only "
                             "or give --only tracking or sensitivity")
        args.experiments = [n for n in every if n in names]
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers: must be >= 0 (got {args.workers})")
    if args.scheduler is not None and not re.fullmatch(r"((tcp|tls|ucx)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}",
                                                        args.scheduler):
        raise UsageError(f"--scheduler: expected an address like tcp://host:8786 (got {args.scheduler!r})")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0 (got {args.seed})")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a folder")
    return args


class Context:
    """Settings shared by the experiments of one invocation."""

    def __init__(self, args):
        self.quick = bool(args.quick)
        self.out = Path(args.out)
        self.trials_dir = self.out / "trials"
        self.workers = args.workers
        self.scheduler = args.scheduler
        self.seed = int(args.seed)
        self.engine = args.engine
        self.progress = not args.no_progress
        self.code_versions = set()

    def sweep(self, specs, description):
        results = run_sweep(specs, self.trials_dir, workers=self.workers, scheduler=self.scheduler,
                            progress=self.progress, description=description)
        self.code_versions.update(r.get("code_version", "unknown") for r in results)
        return results

    def arrays(self, spec):
        path = result_path(self.trials_dir, spec).with_suffix(".npz")
        return np.load(path) if path.exists() else None


# ------------------------------------------------------------------------------------------------
# Experiments: each returns its part of results.json


def _tracking_spec(ctx, path, speed):
    if ctx.quick:
        config = ClosedLoopConfig(path=path, disk=DiskSpec(speed_deg_s=float(speed), spin_up_s=QUICK["spin_up_s"]),
                                  duration_s=QUICK["duration_s"], rate0_deg_s=float(speed), seed=ctx.seed)
        return closed_loop_spec("tracking_quick", config, window_s=QUICK["window_s"],
                                label=f"{path} {speed}°/s", engine=ctx.engine)
    config = ClosedLoopConfig(path=path, disk=DiskSpec(speed_deg_s=float(speed)), duration_s=TRIAL_S, seed=ctx.seed)
    return closed_loop_spec("tracking", config, window_s=WINDOW_S,
                                label=f"{path} {speed}°/s", engine=ctx.engine)


def _unchanged_fraction(ctx, spec, window_s):
    """Share of the window's ticks at which the estimate did not change, from the trial's traces."""
    arrays = ctx.arrays(spec)
    if arrays is None:
        return None
    est = arrays["estimate_deg"][-int(round(window_s * 1000)):]
    return float(np.mean(np.diff(est) == 0)) if len(est) > 1 else None


def _tracking_row(result, ctx=None, spec=None):
    s = result["summary"]
    m = s["tracking"]
    arrays = ctx.arrays(spec) if ctx is not None else None
    if arrays is not None:  # score from the stored traces with the metrics as they are now
        from models.loop.metrics import MAX_SHIFT_S, tracking_metrics

        max_shift = min(MAX_SHIFT_S, max(0.0, s["duration_s"] - m["window_s"] - 1e-3))
        m = tracking_metrics(arrays["t_s"], arrays["drone_encoder_deg"], arrays["disk_encoder_deg"],
                             modulo_deg=m["modulo_deg"], window_s=m["window_s"], max_shift_s=max_shift).to_dict()
    if s.get("estimate_unchanged_fraction") is None and ctx is not None:
        s["estimate_unchanged_fraction"] = _unchanged_fraction(ctx, spec, m["window_s"])
    return {"rmse_deg": m["rmse_deg"], "rmse_deg_360": m.get("rmse_deg_360"), "slips_180": m.get("slips_180"),
            "lost_track": bool(m["lost_track"]), "shift_s": m["shift_s"],
            "drone_speed_deg_s": m["drone_speed_deg_s"], "disk_speed_deg_s": m["disk_speed_deg_s"],
            "modulo_deg": m["modulo_deg"], "window_s": m["window_s"],
            "estimate_rmse_deg": s["latencies"].get("estimate_rmse_deg"),
            "estimate_delay_ms": s["latencies"].get("estimate_delay_ms"), "n_events": s["n_events"],
            "estimate_unchanged_fraction": s.get("estimate_unchanged_fraction"),
            "wall_s": s["wall_s"], "duration_s": s["duration_s"], "trial": result["key"],
            **{key: s.get(key) for key in DIAGNOSTIC_KEYS}, "diagnostics_notes": s.get("diagnostics_notes")}


def run_tracking(ctx):
    """Fig. 5: RMSE against disk speed, both paths, until each loses the line."""
    table = {path: {} for path in PATHS}
    specs_by = {}
    speeds = [int(QUICK["speed_deg_s"])] if ctx.quick else list(BASE_SPEEDS_DEG_S)
    pending = [(path, speed) for speed in speeds for path in PATHS]
    while pending:
        specs = [_tracking_spec(ctx, path, speed) for path, speed in pending]
        results = ctx.sweep(specs, f"tracking ({len(specs)} trials)")
        for (path, speed), spec, result in zip(pending, specs, results):
            table[path][str(speed)] = _tracking_row(result, ctx, spec)
            specs_by[(path, speed)] = spec
        if ctx.quick:
            break
        pending = []
        for path in PATHS:
            top = max(int(s) for s in table[path])
            if not table[path][str(top)]["lost_track"] and top + SPEED_STEP_DEG_S <= MAX_SPEED_DEG_S:
                pending.append((path, top + SPEED_STEP_DEG_S))
    findings = _tracking_findings(table)
    _figure_tracking_rmse(ctx, table)
    _figure_tracking_traces(ctx, table, specs_by)
    return {**table, "findings": findings, "rig": rig_of(next(iter(specs_by.values())))}


def rig_of(spec):
    """The rig a closed-loop trial ran on: its disturbances' switches (:data:`plant.disturbances.MECHANISMS`)
    on and off, and the CPU path's host latency (ms)."""
    from plant.disturbances import MECHANISMS as RIG_MECHANISMS

    config = ClosedLoopConfig.from_dict(spec.params["config"])
    on = config.disturbances.mechanisms_on()
    return {"mechanisms_on": list(on), "mechanisms_off": [m for m in RIG_MECHANISMS if m not in on],
            "cpu_host_latency_ms": 1e3 * float(config.cpu_host_latency_s),
            "cpu_event_latency_ms": 1e3 * float(config.cpu_event_latency_s)}


def _rig_text(rig):
    """One line on the rig of :func:`rig_of`."""
    from models.loop.closed_loop import CPU_EVENT_TO_ESTIMATE_S, CPU_HOST_LATENCY_S

    on = ", ".join(rig["mechanisms_on"]) or "none"
    return (f"Rig: disturbances on: {on} (off: {', '.join(rig['mechanisms_off']) or 'none'}; "
            "`plant.disturbances.RigDisturbances`); the CPU path's host latency "
            f"{rig['cpu_host_latency_ms']:g} ms, event to its estimator {rig['cpu_event_latency_ms']:g} ms "
            f"(default {1e3 * CPU_HOST_LATENCY_S:g} ms: Dimitrova et al.'s measured "
            f"{1e3 * CPU_EVENT_TO_ESTIMATE_S:g} ms event to estimate).")


def _tracking_findings(table):
    speeds = sorted({int(s) for path in PATHS for s in table[path]})
    both = [s for s in speeds if all(str(s) in table.get(p, {}) for p in ("snn", "cpu"))]
    tracked = {p: [s for s in speeds if str(s) in table[p] and not table[p][str(s)]["lost_track"]] for p in PATHS}
    snn_lower = [s for s in both if table["snn"][str(s)]["rmse_deg"] < table["cpu"][str(s)]["rmse_deg"]]
    lowest = [s for s in both if s <= 200]
    return {
        "highest_tracked_deg_s": {p: (max(tracked[p]) if tracked[p] else None) for p in PATHS},
        "tracked_speeds_deg_s": tracked,
        "snn_lower_error_at_deg_s": snn_lower,
        "snn_worse_at_low_speed": (all(table["snn"][str(s)]["rmse_deg"] > table["cpu"][str(s)]["rmse_deg"]
                                       for s in lowest) if lowest else None),
    }


def _hand_spec(ctx, path):
    config = ClosedLoopConfig(path=path, disk=DiskSpec(kind="hand_turns", seed=ctx.seed), duration_s=TRIAL_S,
                              seed=ctx.seed)
    # the whole run but the first second is analysed (the first turn starts at 0.5 s)
    return closed_loop_spec("hand_turns", config, window_s=TRIAL_S - 1.0, label=f"{path} hand turns",
                            engine=ctx.engine)


def run_hand_turns(ctx):
    """Fig. 6: both paths follow the disk turned by hand."""
    specs = [_hand_spec(ctx, path) for path in PATHS]
    results = ctx.sweep(specs, "hand turns (2 trials)")
    out = {}
    for path, spec, result in zip(PATHS, specs, results):
        m = result["summary"]["tracking"]
        arrays = ctx.arrays(spec)
        max_error = None
        if arrays is not None:
            from plant.angles import axial_difference, full_difference

            diff = axial_difference if path == "snn" else full_difference
            start = int(round(1.0 / 1e-3))
            max_error = float(np.max(np.abs(diff(arrays["drone_encoder_deg"][start:],
                                                 arrays["disk_encoder_deg"][start:]))))
        out[path] = {"rmse_deg": m["rmse_deg"], "shift_s": m["shift_s"], "lost_track": bool(m["lost_track"]),
                     "max_error_deg": max_error, "trial": result["key"]}
    _figure_hand_turns(ctx, specs)
    return out


#: Table I's controllers and loads under the keys of this command's ``results.json``:
#: ``"snn_pd/0g"``, ``"pd/125g"`` (those of :mod:`models.experiments.table1` in brackets).
TABLE1_KEYS = {("snn_adaptive", "no_weight"): "snn_pd/0g", ("cpu_pd", "no_weight"): "pd/0g",
               ("snn_adaptive", "with_weight"): "snn_pd/125g", ("cpu_pd", "with_weight"): "pd/125g"}


def run_table1(ctx):
    """Table I: the trials and scores of :mod:`models.experiments.table1`, as ``python -m models.adaptation``.

    The same protocol (one continuous run per controller and load, 10 s per set point after a
    lead-in), the same trial function and the same table, run as a resumable sweep; the cells go
    under :data:`TABLE1_KEYS`, the whole table of :func:`models.experiments.table1.table` beside them.
    """
    from models.experiments import table1

    trials = table1.protocol_trials("continuous", seed=ctx.seed, engine=ctx.engine)
    results = ctx.sweep(table1.trial_specs(trials), f"table I ({len(trials)} trials)")
    table = table1.table(trials, [r["summary"] for r in results])
    out = {key: dict(table["rmse_deg"][c][k]) for (c, k), key in TABLE1_KEYS.items()}
    out["protocol"] = {"name": "continuous", "set_points_deg": list(trials[0]["set_points_deg"]),
                       "segment_s": trials[0]["segment_s"], "lead_in_s": trials[0]["lead_in_s"]}
    out["table"] = table
    return out


def _latency_spec(ctx, path, readout="dma"):
    config = ClosedLoopConfig(path=path, readout=readout,
                              disk=DiskSpec(speed_deg_s=LATENCY_RUN["speed_deg_s"], spin_up_s=LATENCY_RUN["spin_up_s"]),
                              duration_s=LATENCY_RUN["duration_s"], seed=ctx.seed)
    return closed_loop_spec("latency", config, window_s=1.0, label=f"{path} {readout}", engine=ctx.engine)


def run_latency(ctx):
    """The pipeline's latencies and update rates, measured in the simulation."""
    variants = [("cpu", "dma"), ("snn", "dma"), ("snn", "embedded_cpu")]
    specs = [_latency_spec(ctx, p, r) for p, r in variants]
    results = ctx.sweep(specs, "latency (3 trials)")
    out = {}
    for (path, readout), result in zip(variants, results):
        name = path if path == "cpu" else f"snn_{readout}"
        out[name] = dict(result["summary"]["latencies"])
        out[name]["plant_shift_ms"] = result["summary"]["tracking"]["shift_s"] * 1000.0
    try:
        from plant.dualcopter import measure_command_step_delay

        out["plant_command_step_delay_ms"] = measure_command_step_delay() * 1000.0
    except ImportError:
        out["plant_command_step_delay_ms"] = None
    _figure_latency(ctx, out)
    return out


def run_core_map(ctx):
    """The Loihi checker's report on both networks (a subprocess: it builds the networks itself)."""
    folder = ctx.out / "core_map"
    cmd = [sys.executable, "-m", "loihi_constraints", "report", "paper", "--out", str(folder)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"available": False, "note": f"the checker did not run ({exc})"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    report = folder / "loihi_report.md"
    return {"available": proc.returncode in (0, 1) and report.exists(), "fits": proc.returncode == 0,
            "summary": lines[-1] if lines else (proc.stderr.strip().splitlines() or [""])[-1],
            "report": str(report.relative_to(ctx.out)) if report.exists() else None}


def run_sensitivity(ctx):
    """Fig. 5 under each mechanism (:func:`models.experiments.sensitivity.run_sensitivity`)."""
    from models.experiments.sensitivity import run_sensitivity as study

    return study(ctx)


RUNNERS = {"tracking": run_tracking, "hand_turns": run_hand_turns, "table1": run_table1, "latency": run_latency,
           "core_map": run_core_map, "sensitivity": run_sensitivity}


# ------------------------------------------------------------------------------------------------
# Figures (matplotlib, Agg), written atomically


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    path = Path(path)
    try:
        atomic_write(path, lambda file: fig.savefig(file, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".")))
    finally:
        _pyplot().close(fig)


def _figure_tracking_rmse(ctx, table):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for path, colour in (("snn", "tab:orange"), ("cpu", "tab:blue")):
        if not table.get(path):
            continue
        speeds = sorted(int(s) for s in table[path])
        rmse = [table[path][str(s)]["rmse_deg"] for s in speeds]
        lost = [table[path][str(s)]["lost_track"] for s in speeds]
        ax.plot(speeds, rmse, "-", color=colour, label=PATH_NAMES[path])
        ax.plot([s for s, l in zip(speeds, lost) if not l], [r for r, l in zip(rmse, lost) if not l], "o", color=colour)
        ax.plot([s for s, l in zip(speeds, lost) if l], [r for r, l in zip(rmse, lost) if l], "x", color=colour,
                markersize=9, label=f"{path}: line lost")
    ax.set_xlabel("disk speed (°/s)")
    ax.set_ylabel("RMSE after the plant's delay (°)")
    ax.set_yscale("log")
    ax.set_title("Tracking the horizon (cf. Fig. 5)" + (" — quick run" if ctx.quick else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, ctx.out / "fig5_tracking_rmse.png")


def _figure_tracking_traces(ctx, table, specs_by):
    from plant.angles import axial_difference, full_difference

    plt = _pyplot()
    speed = int(QUICK["speed_deg_s"])
    fig, axes = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    for ax, path in zip(axes, PATHS):
        spec = specs_by.get((path, speed))
        arrays = ctx.arrays(spec) if spec is not None else None
        if arrays is None:
            continue
        t = arrays["t_s"]
        diff = axial_difference if path == "snn" else full_difference
        ax.plot(t, full_difference(arrays["disk_encoder_deg"], arrays["drone_encoder_deg"]), lw=0.8,
                label="disk − drone (encoders)")
        ax.plot(t, arrays["estimate_deg"], lw=0.8, alpha=0.8, label="vision's estimate")
        ax.plot(t, diff(arrays["estimate_deg"], arrays["seen_true_deg"]), lw=0.6, alpha=0.7,
                label="estimate − true seen angle")
        row = table[path].get(str(speed), {})
        ax.set_title(f"{PATH_NAMES[path]} at {speed} °/s: RMSE {row.get('rmse_deg', float('nan')):.2f}°"
                     + (" (lost)" if row.get("lost_track") else ""), fontsize=9)
        ax.set_ylabel("angle (°)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    _save(fig, ctx.out / "tracking_traces.png")


def _figure_hand_turns(ctx, specs):
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    for ax, path, spec in zip(axes, PATHS, specs):
        arrays = ctx.arrays(spec)
        if arrays is None:
            continue
        ax.plot(arrays["t_s"], arrays["disk_encoder_deg"], label="disk encoder")
        ax.plot(arrays["t_s"], arrays["drone_encoder_deg"], label="drone encoder")
        ax.set_title(f"Line tracking with the {PATH_NAMES[path]} (cf. Fig. 6)", fontsize=9)
        ax.set_ylabel("angle (°)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("time (s)")
    _save(fig, ctx.out / "fig6_hand_turns.png")


LATENCY_STAGES = (("event_to_vision_ms", "event → vision (USB / AER)"),
                  ("vision_processing_ms", "vision processing"),
                  ("readout_ms", "read-out to the motors' command"),
                  ("command_period_ms", "command period"))


def _figure_latency(ctx, lat):
    plt = _pyplot()
    names = [n for n in ("cpu", "snn_dma", "snn_embedded_cpu") if n in lat]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.2), gridspec_kw={"width_ratios": [3, 1]})
    for row, name in enumerate(names):
        left = 0.0
        for key, label in LATENCY_STAGES:
            value = float(lat[name].get(key) or 0.0)
            ax.barh(row, value, left=left, label=label if row == 0 else None,
                    color={"event_to_vision_ms": "tab:blue", "vision_processing_ms": "tab:green",
                           "readout_ms": "tab:red", "command_period_ms": "tab:gray"}[key])
            left += value
        delay = lat[name].get("estimate_delay_ms")
        if delay is not None and np.isfinite(delay):
            ax.plot([delay], [row], "k|", markersize=18, label="estimate's measured lag" if row == 0 else None)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("ms (event → motor command)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=3)
    ax.set_title("Latency of the pipelines (measured in the simulation)", fontsize=9)
    rates = [lat[n]["vision_update_rate_hz"] for n in names]
    ax2.barh(range(len(names)), rates, color="tab:purple")
    ax2.set_xscale("log")
    ax2.set_yticks(range(len(names)), [""] * len(names))
    ax2.set_xlabel("vision update rate (Hz)")
    _save(fig, ctx.out / "latency.png")


# ------------------------------------------------------------------------------------------------
# Report


def _fmt(value, digits=2):
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and not math.isfinite(value):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _ms(seconds):
    return None if seconds is None else 1000.0 * float(seconds)


def _percent(fraction):
    return None if fraction is None else 100.0 * float(fraction)


def render_report(results):
    """report.md from results.json's content: every number beside the paper's."""
    lines = ["# Reproduction of Vitale et al. (ICRA 2021): closed-loop results", ""]
    if results.get("mode") == "quick":
        lines += [f"Quick run: {QUICK['duration_s']:g} s at {QUICK['speed_deg_s']:g} °/s (disk and drone at that "
                  f"speed from t = 0), the last {QUICK['window_s']:g} s analysed; the full run is "
                  "`python -m models.reproduce`.", ""]
    tracking = results.get("tracking")
    if tracking:
        lines += ["## Tracking at constant speed (Fig. 5)", "",
                  "RMSE between the drone's and the disk's encoders over the analysis window, after removing the "
                  "best delay (0–300 ms); modulo 180° on the spiking path (its estimate is axial), 360° on the CPU "
                  "path. Lost: RMSE > 20° or the drone's mean speed more than 10 % off the disk's.", "",
                  f"Paper: {PAPER['tracking']}.", ""]
        if tracking.get("rig"):
            lines += [_rig_text(tracking["rig"]), ""]
        lines += ["The spiking path's RMSE modulo 360° (what the encoders measure) and its 180° slips "
                  "against the disk in the window are beside it.", "",
                  "| disk speed (°/s) | CPU RMSE (°) | CPU lost | CPU shift (ms) | spiking RMSE mod 180° (°) | "
                  "spiking RMSE mod 360° (°) | spiking 180° slips | spiking lost | "
                  "spiking shift (ms) | estimate RMSE CPU / spiking (°) | spiking estimate frozen (% of ticks) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        speeds = sorted({int(s) for p in PATHS for s in tracking.get(p, {})})
        for s in speeds:
            c, n = tracking.get("cpu", {}).get(str(s), {}), tracking.get("snn", {}).get(str(s), {})
            lines.append(f"| {s} | {_fmt(c.get('rmse_deg'))} | {_fmt(c.get('lost_track'))} | "
                         f"{_fmt(_ms(c.get('shift_s')), 0)} | {_fmt(n.get('rmse_deg'))} | "
                         f"{_fmt(n.get('rmse_deg_360'))} | {_fmt(n.get('slips_180'))} | "
                         f"{_fmt(n.get('lost_track'))} | {_fmt(_ms(n.get('shift_s')), 0)} | "
                         f"{_fmt(c.get('estimate_rmse_deg'))} / {_fmt(n.get('estimate_rmse_deg'))} | "
                         f"{_fmt(_percent(n.get('estimate_unchanged_fraction')), 0)} |")
        f = tracking.get("findings", {})
        high = f.get("highest_tracked_deg_s", {})
        lines += ["", "Findings (measured):", "",
                  f"- highest speed tracked: CPU path {_fmt(high.get('cpu'))} °/s, spiking path "
                  f"{_fmt(high.get('snn'))} °/s (paper: the Loihi path up to 1200 °/s);",
                  f"- speeds where the spiking path's error is lower than the CPU path's: "
                  f"{', '.join(str(s) for s in f.get('snn_lower_error_at_deg_s', [])) or 'none'} "
                  "(paper: at high speed);",
                  f"- spiking path worse than the CPU path at low speed (≤ 200 °/s): "
                  f"{_fmt(f.get('snn_worse_at_low_speed'))} (paper: yes).", ""]
        lines += ["Is the vision starved of events? Over the same window: events per 50 µs step (percentiles "
                  "10/50/90, all and within 2 px of the true horizon), the share of steps in which the Hough "
                  "layer fires (CPU path: of its 1 ms updates with a Hough measurement), the share of 1 kHz "
                  "ticks whose estimate's newest evidence is older than 5 ms, and how fast the seen horizon "
                  "moves (percentiles of |d(seen angle)/dt|).", "",
                  "| disk speed (°/s) | path | " + " | ".join(DIAGNOSTICS_HEADER) + " |",
                  "|---|---|" + "---|" * len(DIAGNOSTICS_HEADER)]
        for s in speeds:
            for p in PATHS:
                row = tracking.get(p, {}).get(str(s))
                if row is not None:
                    lines.append(f"| {s} | {p} | " + " | ".join(diagnostics_cells(row)) + " |")
        lines += ["", "![Fig. 5](fig5_tracking_rmse.png)", "", "![traces](tracking_traces.png)", ""]
    hand = results.get("hand_turns")
    if hand:
        lines += ["## Hand turns (Fig. 6)", "",
                  "Paper: both controllers solve the task (no numbers).", "",
                  "RMSE over the last 9 s after the best delay (modulo 180° on the spiking path), and the "
                  "largest error; the rig's PD overshoots each turn by about a third (its phase margin).", "",
                  "| path | RMSE after the delay (°) | delay (ms) | largest error (°) |", "|---|---|---|---|"]
        for p in PATHS:
            h = hand.get(p, {})
            lines.append(f"| {PATH_NAMES[p]} | {_fmt(h.get('rmse_deg'))} | {_fmt(_ms(h.get('shift_s')), 0)} | "
                         f"{_fmt(h.get('max_error_deg'))} |")
        lines += ["", "![Fig. 6](fig6_hand_turns.png)", ""]
    table1 = results.get("table1")
    if table1:
        from models.experiments.table1 import LEAD_IN_S

        protocol = table1.get("protocol") or {}
        labels = [set_point_label(sp) for sp in TABLE_I_SET_POINTS_DEG]
        lines += ["## Set points with encoder feedback (Table I)", "",
                  f"RMSE (°) over the {_fmt(protocol.get('segment_s', 10.0), 0)} s at each set point of one "
                  f"continuous run per controller and load (after {_fmt(protocol.get('lead_in_s', LEAD_IN_S), 0)} s at 0°, "
                  "not scored; `models.experiments.table1`, the same as `python -m models.adaptation`); "
                  "ours / the paper's.", "",
                  "| controller | weight | " + " | ".join(f"{lab}°" for lab in labels) + " |",
                  "|---|---|" + "---|" * len(labels)]
        for condition in ("no_weight", "with_weight"):
            for controller, name in (("snn_adaptive", "adaptive SNN PD"), ("cpu_pd", "CPU PD")):
                key = TABLE1_KEYS[(controller, condition)]
                row = table1.get(key, {})
                paper = PAPER_TABLE_I[controller][condition]
                cells = [f"{_fmt(row.get(lab), 1)} / {paper[lab]}" for lab in labels]
                lines.append(f"| {name} | {key.split('/')[1][:-1]} g | " + " | ".join(cells) + " |")
        lines.append("")
    lat = results.get("latency")
    if lat:
        p = PAPER["latency"]
        lines += ["## Latency and update rate of the pipelines", "",
                  "| quantity | CPU path | spiking, DMA | spiking, embedded CPU | paper |", "|---|---|---|---|---|"]
        rows = [("event → vision (ms)", "event_to_vision_ms", f"USB {p['usb_ms']}; AER: next 50 µs step"),
                ("vision processing (ms)", "vision_processing_ms", f"Loihi {p['snn_event_to_angle_ms']} (event → angle)"),
                ("estimate's lag behind the truth (ms, measured)", "estimate_delay_ms", "—"),
                ("estimate's RMSE (°, measured)", "estimate_rmse_deg", "—"),
                ("read-out to the motors' command (ms)", "readout_ms",
                 f"DMA {p['dma_readout_ms']}, embedded CPU {p['embedded_cpu_readout_ms']}"),
                ("vision update rate (Hz)", "vision_update_rate_hz", f"{p['snn_rate_hz']:g} vs {p['cpu_rate_hz']:g}"),
                ("command period (ms)", "command_period_ms", str(p["command_period_ms"])),
                ("drone behind the disk (ms, best shift)", "plant_shift_ms", "—")]
        for label, key, paper in rows:
            cells = [_fmt(lat.get(n, {}).get(key), 3) for n in ("cpu", "snn_dma", "snn_embedded_cpu")]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
        lines += ["", f"Motor plant's command-step delay (measured on the rig model): "
                      f"{_fmt(lat.get('plant_command_step_delay_ms'), 1)} ms (paper: {p['plant_delay_ms']} ms).", "",
                  "![latency](latency.png)", ""]
    if results.get("sensitivity"):
        from models.experiments.sensitivity import render_sensitivity

        lines += [render_sensitivity(results["sensitivity"])]
    mixed = {name: versions for name, versions in results.get("code_versions", {}).items() if len(versions) > 1}
    if mixed:
        lines += ["## Caution: results from more than one version of the code", "",
                  "Trials are reused across runs; these experiments hold results of several versions of "
                  "`plant/` and `models/` (delete `trials/` to redo them with the code as it is): "
                  + ", ".join(f"{name} ({len(v)} versions)" for name, v in mixed.items()) + ".", ""]
    core = results.get("core_map")
    if core:
        lines += ["## Loihi core mapping", "", f"{core.get('summary') or core.get('note', '')}", ""]
        if core.get("report"):
            lines += [f"Full report: [{core['report']}]({core['report']}).", ""]
    return "\n".join(lines) + "\n"


def _write_text_atomic(path, text):
    atomic_write(path, text)


def _load_results(path, mode):
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"mode": mode}
    return data if data.get("mode") == mode else {"mode": mode}


def _print_tracking(tracking):
    if tracking.get("rig"):
        print(_rig_text(tracking["rig"]))
    for path in PATHS:
        for speed, row in sorted(tracking.get(path, {}).items(), key=lambda kv: int(kv[0])):
            state = "line lost" if row["lost_track"] else "tracks"
            print(f"tracking {int(speed):5d} °/s  {path}: RMSE {row['rmse_deg']:7.2f}°  ({state}; delay "
                  f"{row['shift_s'] * 1000:.0f} ms, {row['wall_s']:.0f} s wall)")


def main(argv=None):
    """Run the command line; returns the exit code (0 done, 2 bad input, 1 a failed experiment)."""
    try:
        args = _parse(argv)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ctx = Context(args)
    mode = "quick" if ctx.quick else "full"
    results_path = ctx.out / "results.json"
    try:
        ctx.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: --out: cannot create {ctx.out} ({exc.strerror})", file=sys.stderr)
        return 2
    try:
        with folder_lock(ctx.out, "python -m models.reproduce"):
            return _run_experiments(args, ctx, mode, results_path)
    except SweepLockedError as exc:
        print(f"error: --out {exc}", file=sys.stderr)
        return 2


def _run_experiments(args, ctx, mode, results_path):
    """The experiments of ``args``, one after another, holding the lock of ``ctx.out``."""
    results = _load_results(results_path, mode)
    started = time.perf_counter()
    status = 0
    for name in args.experiments:
        t0 = time.perf_counter()
        try:
            results[name] = RUNNERS[name](ctx)
        except KeyboardInterrupt:
            print("interrupted: the finished trials are kept; run the same command again to go on", file=sys.stderr)
            return 130
        except (TrialError, ValueError) as exc:
            print(f"error: {name}: {exc}", file=sys.stderr)
            status = 1
            continue
        except OSError as exc:  # e.g. a Dask scheduler that cannot be reached
            print(f"error: {name}: {exc}", file=sys.stderr)
            return 2 if ctx.scheduler else 1
        results.setdefault("timing_s", {})[name] = time.perf_counter() - t0
        results.setdefault("code_versions", {})[name] = sorted(ctx.code_versions)
        ctx.code_versions = set()
        write_json_atomic(results_path, results)
        _write_text_atomic(ctx.out / "report.md", render_report(results))
        if name == "tracking":
            _print_tracking(results["tracking"])
    print(f"wrote {results_path} and {ctx.out / 'report.md'} in {time.perf_counter() - started:.0f} s")
    return status


if __name__ == "__main__":
    sys.exit(main())
