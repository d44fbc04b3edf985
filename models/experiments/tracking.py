"""Fig. 5 and Fig. 6 of the paper: the drone tracking the disk at constant speeds, and turned by hand.

``tracking``: the disk at constant 100 … 1200 °/s, 10 s each, on both paths, and then faster in
steps of :data:`SPEED_STEP_DEG_S` until each path loses the line (at most :data:`MAX_SPEED_DEG_S`);
RMSE between the drone's and the disk's encoders over the last 5 s after the plant's delay
(:mod:`models.loop.metrics`). ``hand_turns``: the disk turned by hand-like moves for 10 s, both
paths. Each experiment takes the :class:`models.experiments.reproduce.Context` of the command
and returns its part of ``results.json``; the figures go beside it.
"""

import numpy as np

from models.experiments.outputs import pyplot, save_figure
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.starvation import DIAGNOSTIC_KEYS
from models.loop.trials import closed_loop_spec, code_version

__all__ = [
    "BASE_SPEEDS_DEG_S", "SPEED_STEP_DEG_S", "MAX_SPEED_DEG_S", "TRIAL_S", "WINDOW_S", "QUICK", "PATHS",
    "PATH_NAMES", "tracking_row", "run_tracking", "trial_path_speed", "next_speed_trials", "rig_of", "rig_text",
    "tracking_findings", "run_hand_turns",
]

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

#: The two vision paths, in the order of the tables.
PATHS = ("snn", "cpu")

PATH_NAMES = {"snn": "spiking (Loihi) vision", "cpu": "CPU vision"}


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


def tracking_row(result, ctx=None, spec=None):
    """One row of the tracking table from a trial's result (scored again from its traces, where ``ctx``
    has them, when another version of the code wrote it)."""
    s = result["summary"]
    m = s["tracking"]
    # a result of another version of the code is scored again from its traces, with the metrics
    # as they are now; this version's own summary is that score already
    rescore = ctx is not None and result.get("code_version") != code_version()
    arrays = ctx.arrays(spec) if rescore else None
    if arrays is not None:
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
    """Fig. 5: RMSE against disk speed, both paths, until each loses the line.

    One sweep: the base speeds (fastest first), and past 1200 °/s each path that still tracks at
    its highest speed so far gets the next speed (:func:`next_speed_trials`, the sweep's
    follow-up), one step at a time, up to its first loss. The sweep runs such a next speed ahead
    of the base trials not yet started, so that the chain of faster speeds, each waiting on the
    one before, runs beside the base speeds instead of in rounds after them. Which trials run
    depends only on their results, so the table is the same on any number of workers.
    """
    table = {path: {} for path in PATHS}
    rows = {}
    speeds = [int(QUICK["speed_deg_s"])] if ctx.quick else list(BASE_SPEEDS_DEG_S)

    def follow_up(spec, result):
        path, speed = trial_path_speed(spec)
        rows[path, speed] = (spec, tracking_row(result, ctx, spec))
        return [] if ctx.quick else next_speed_trials(ctx, spec, rows[path, speed][1], max(speeds))

    specs = [_tracking_spec(ctx, path, speed) for speed in sorted(speeds, reverse=True) for path in PATHS]
    more = "" if ctx.quick else f" and the speeds past {max(speeds)} °/s"
    ctx.sweep(specs, f"tracking ({len(specs)} trials{more})", follow_up=follow_up)
    specs_by = {}
    for (path, speed), (spec, row) in sorted(rows.items(), key=lambda item: item[0][1]):
        table[path][str(speed)] = row
        specs_by[path, speed] = spec
    findings = tracking_findings(table)
    # the two figures side by side on the sweep's workers, where they are still running
    speed = int(QUICK["speed_deg_s"])
    traces = {path: ctx.arrays_path(specs_by[path, speed]) for path in PATHS if (path, speed) in specs_by}
    ctx.session.run_calls([(_figure_tracking_rmse, (ctx.out / "fig5_tracking_rmse.png", table, ctx.quick)),
                           (_figure_tracking_traces, (ctx.out / "tracking_traces.png", table, speed, traces))])
    return {**table, "findings": findings, "rig": rig_of(next(iter(specs_by.values())))}


def trial_path_speed(spec):
    """(path, disk speed (°/s, int)) of a tracking trial's spec."""
    config = spec.params["config"]
    return config["path"], int(config["disk"]["speed_deg_s"])


def next_speed_trials(ctx, spec, row, top_base_speed):
    """The trial that a finished tracking trial calls for: the next speed of its path when the trial
    ran at or past ``top_base_speed`` (°/s), kept the line (``row["lost_track"]`` false) and the
    next speed is at most :data:`MAX_SPEED_DEG_S`; else none."""
    path, speed = trial_path_speed(spec)
    following = speed + SPEED_STEP_DEG_S
    if speed < top_base_speed or row["lost_track"] or following > MAX_SPEED_DEG_S:
        return []
    return [_tracking_spec(ctx, path, following)]


def rig_of(spec):
    """The rig a closed-loop trial ran on: its disturbances' switches (:data:`plant.disturbances.MECHANISMS`)
    on and off, and the CPU path's host latency (ms)."""
    from plant.disturbances import MECHANISMS as RIG_MECHANISMS

    config = ClosedLoopConfig.from_dict(spec.params["config"])
    on = config.disturbances.mechanisms_on()
    return {"mechanisms_on": list(on), "mechanisms_off": [m for m in RIG_MECHANISMS if m not in on],
            "cpu_host_latency_ms": 1e3 * float(config.cpu_host_latency_s),
            "cpu_event_latency_ms": 1e3 * float(config.cpu_event_latency_s)}


def rig_text(rig):
    """One line on the rig of :func:`rig_of`."""
    from models.loop.closed_loop import CPU_EVENT_TO_ESTIMATE_S, CPU_HOST_LATENCY_S

    on = ", ".join(rig["mechanisms_on"]) or "none"
    return (f"Rig: disturbances on: {on} (off: {', '.join(rig['mechanisms_off']) or 'none'}; "
            "`plant.disturbances.RigDisturbances`); the CPU path's host latency "
            f"{rig['cpu_host_latency_ms']:g} ms, event to its estimator {rig['cpu_event_latency_ms']:g} ms "
            f"(default {1e3 * CPU_HOST_LATENCY_S:g} ms: Dimitrova et al.'s measured "
            f"{1e3 * CPU_EVENT_TO_ESTIMATE_S:g} ms event to estimate).")


def tracking_findings(table):
    """What the table shows against the paper's claims: highest speed tracked, where the spiking path is better."""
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


def _figure_tracking_rmse(path_png, table, quick):
    """Fig. 5 (RMSE against disk speed, both paths) into ``path_png``."""
    plt = pyplot()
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
    ax.set_title("Tracking the horizon (cf. Fig. 5)" + (" — quick run" if quick else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path_png)


def _figure_tracking_traces(path_png, table, speed, arrays_paths):
    """Each path's traces at the disk speed ``speed`` (°/s; ``arrays_paths``: path → its trial's
    ``.npz``) into ``path_png``."""
    from plant.angles import axial_difference, full_difference

    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    for ax, path in zip(axes, PATHS):
        npz = arrays_paths.get(path)
        if npz is None or not npz.exists():
            continue
        arrays = np.load(npz)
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
    save_figure(fig, path_png)


def _figure_hand_turns(ctx, specs):
    plt = pyplot()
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
    save_figure(fig, ctx.out / "fig6_hand_turns.png")
