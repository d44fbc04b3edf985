"""The report of :mod:`models.experiments.vision_accuracy`: the goals, ``accuracy.md`` and ``accuracy.png``."""

import numpy as np

from models.experiments.outputs import pyplot, save_figure
from models.experiments.vision_recordings import STILL_TOLERANCE_DEG
from models.experiments.vision_runs import SETTLE_S

__all__ = ["goals", "raw_against_cpu", "real_goals", "format_number", "markdown_report", "plot_sweep",
           "json_ready"]


# ---------------------------------------------------------------------------------------------
# Report


def goals(rows):
    """The project's vision-accuracy goals, checked on the sweep: list of (text, passed or None if not measured)."""
    by_speed = {row["speed_deg_s"]: row["estimators"] for row in rows}
    checks = []
    for speed in (300.0, 600.0, 900.0, 1200.0):
        snn = by_speed.get(speed, {}).get("snn_raw")
        if snn is not None:
            checks.append((f"snn (20 kHz read-out) within 2° of the truth at {speed:g} °/s once its lag is removed "
                           f"({snn['mae_lag_corrected_deg']:.2f}°)", bool(snn["mae_lag_corrected_deg"] <= 2.0)))
        smooth = by_speed.get(speed, {}).get("snn")
        if smooth is not None:
            checks.append((f"snn (1 kHz moving average) within 2° at {speed:g} °/s once its lag is removed "
                           f"({smooth['mae_lag_corrected_deg']:.2f}°)", bool(smooth["mae_lag_corrected_deg"] <= 2.0)))
    for speed in sorted(s for s in by_speed if s >= 900.0):
        est = by_speed[speed]
        if "cpu" in est:
            for name in ("snn_raw", "snn"):
                if name in est:
                    a, b = est[name]["mae_deg"], est["cpu"]["mae_axial_deg"]
                    checks.append((f"{name} error below the CPU baseline's at {speed:g} °/s ({a:.2f}° vs {b:.2f}°, "
                                   "both modulo 180°, lag included)", bool(a < b)))
    return checks


def raw_against_cpu(rows):
    """The raw 20 kHz read-out's error beside the CPU baseline's, per speed with both.

    Returns
    -------
    list of dict
        ``speed_deg_s``, ``cpu_mae_axial_deg`` (CPU, modulo 180°, lag included),
        ``snn_raw_mae_deg`` (modulo 180°, lag included), ``snn_raw_mae_lag_corrected_deg``,
        ``snn_mae_deg`` (the 1 kHz average, lag included; NaN where not run) and
        ``raw_below_cpu`` (bool; None where the CPU has no estimate).
    """
    out = []
    for row in rows:
        est = row["estimators"]
        if "snn_raw" not in est or "cpu" not in est:
            continue
        cpu, raw = est["cpu"]["mae_axial_deg"], est["snn_raw"]["mae_deg"]
        out.append({"speed_deg_s": row["speed_deg_s"], "cpu_mae_axial_deg": cpu, "snn_raw_mae_deg": raw,
                    "snn_raw_mae_lag_corrected_deg": est["snn_raw"]["mae_lag_corrected_deg"],
                    "snn_mae_deg": est.get("snn", {}).get("mae_deg", float("nan")),
                    "raw_below_cpu": bool(raw < cpu) if np.isfinite(cpu) and np.isfinite(raw) else None})
    return out


def real_goals(real):
    """The real-recording goals: list of (text, passed)."""
    checks = []
    if not real:
        return checks
    for wheel in real["wheels"]:
        for name, scores in wheel["estimators"].items():
            if name == "snn_raw":
                continue
            checks.append((f"{wheel['file']}: {name} turns at {scores['rate_deg_s']:.0f} °/s, "
                           f"{scores['rate_ratio']:.2f} × the principal axis's {wheel['reference_rate_deg_s']:.0f} °/s",
                           scores["rate_ok"]))
        if "snn" in wheel["estimators"]:
            scores = wheel["estimators"]["snn"]
            checks.append((f"{wheel['file']}: snn holds still before ({scores['still_before_deg']:.1f}°) and after "
                           f"({scores['still_after_deg']:.1f}°) the spin", bool(max(scores["still_before_deg"], scores["still_after_deg"]) <= STILL_TOLERANCE_DEG)))
    if real["still"]:
        for name, scores in real["still"]["estimators"].items():
            if name == "snn_raw":
                continue
            checks.append((f"{real['still']['file']}: {name} reports no spinning line ({scores['rate_deg_s']:.1f} °/s, "
                           f"{100 * scores['one_way']:.0f} % of its changes one way, range {scores['movement_deg']:.1f}°)",
                           scores["no_spin"]))
    return checks


def format_number(value, digits=2):
    """A number for the report: ``digits`` decimals, "–" for None or a non-finite value."""
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def markdown_report(result):
    """The report as Markdown."""
    rule = result["config"].get("cleanup_rule", "ruler")
    lines = ["# Accuracy of the horizon estimators", "",
             f"Simulated camera, still drone, disk at constant speed, {result['config']['duration_s']:g} s per speed, "
             f"first {SETTLE_S:g} s left out. Errors modulo 360° for cpu (full angle), 180° for snn. "
             f"Spiking network: {rule} clean-up.", "",
             "| speed (°/s) | events/s | estimator | MAE (°) | lag (ms) | MAE after lag (°) | p95 after lag (°) | "
             "MAE held (°) | update rate (Hz) | with estimate |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in result["sweep"]:
        for name, s in row["estimators"].items():
            mae = format_number(s["mae_deg"])
            if name == "cpu":
                mae += f" ({format_number(s.get('mae_axial_deg'))} mod 180)"
            lines.append(f"| {row['speed_deg_s']:g} | {row['event_rate_hz']:.3g} | {name} | {mae} | {format_number(s['lag_ms'])} | "
                         f"{format_number(s['mae_lag_corrected_deg'])} | {format_number(s['p95_lag_corrected_deg'])} | "
                         f"{format_number(s['mae_held_deg'])} | {format_number(s['update_rate_hz'], 0)} | {format_number(s['fraction_with_estimate'], 3)} |")
    comparison = raw_against_cpu(result["sweep"])
    if comparison:
        lines += ["", f"## Raw 20 kHz read-out against the CPU baseline ({rule} clean-up)", "",
                  "Goal: a lower error than the CPU at 900 °/s and above. Both modulo 180°, lag included.", "",
                  "| speed (°/s) | cpu MAE (°) | snn_raw MAE (°) | snn_raw MAE after lag (°) | snn 1 kHz MAE (°) | "
                  "snn_raw below cpu |", "|---|---|---|---|---|---|"]
        for c in comparison:
            below = "–" if c["raw_below_cpu"] is None else ("yes" if c["raw_below_cpu"] else "no")
            lines.append(f"| {c['speed_deg_s']:g} | {format_number(c['cpu_mae_axial_deg'])} | {format_number(c['snn_raw_mae_deg'])} | "
                         f"{format_number(c['snn_raw_mae_lag_corrected_deg'])} | {format_number(c['snn_mae_deg'])} | {below} |")
    lines += ["", "## Goals", ""]
    for text, passed in goals(result["sweep"]) + real_goals(result.get("real")):
        lines.append(f"- [{'x' if passed else ' '}] {text}")
    real = result.get("real")
    if real:
        lines += ["", "## Real recordings", "", "| file | spin (ms) | principal axis (°/s) | estimator | rate (°/s) | ratio | "
                  "monotonic | moved before (°) | moved after (°) |", "|---|---|---|---|---|---|---|---|---|"]
        for w in real["wheels"]:
            for name, s in w["estimators"].items():
                lines.append(f"| {w['file']} | {w['spin_ms'][0]:.0f}–{w['spin_ms'][1]:.0f} | {w['reference_rate_deg_s']:.0f} | "
                             f"{name} | {format_number(s['rate_deg_s'], 0)} | {format_number(s['rate_ratio'])} | {format_number(s['monotonic'])} | "
                             f"{format_number(s['still_before_deg'], 1)} | {format_number(s['still_after_deg'], 1)} |")
        if real["still"]:
            lines += ["", f"Still camera ({real['still']['file']}):", ""]
            for name, s in real["still"]["estimators"].items():
                lines.append(f"- {name}: turning rate {format_number(s['rate_deg_s'], 1)} °/s, {100 * s['one_way']:.0f} % of its changes one way, "
                             f"estimate {100 * s['fraction_with_estimate']:.0f} % of the time, range {format_number(s['movement_deg'], 1)}°")
    return "\n".join(lines) + "\n"


def plot_sweep(path, rows, title=None):
    """Error (raw and after the lag), lag and coverage against speed, one line per estimator."""
    plt = pyplot()

    names = sorted({name for row in rows for name in row["estimators"]})
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    speeds = [row["speed_deg_s"] for row in rows]
    for k, name in enumerate(names):
        def get(key):
            return [row["estimators"].get(name, {}).get(key, np.nan) for row in rows]

        colour = f"C{k}"
        axes[0].plot(speeds, get("mae_deg"), "o-", color=colour, label=f"{name}")
        axes[0].plot(speeds, get("mae_lag_corrected_deg"), "x--", color=colour, label=f"{name}, lag removed")
        axes[1].plot(speeds, get("lag_ms"), "o-", color=colour, label=name)
        axes[2].plot(speeds, get("fraction_with_estimate"), "o-", color=colour, label=name)
    axes[0].set_ylabel("mean absolute error (deg)")
    axes[0].set_yscale("log")
    axes[1].set_ylabel("lag (ms)")
    axes[2].set_ylabel("fraction of time with an estimate")
    for ax in axes:
        ax.set_xlabel("disk speed (deg/s)")
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def json_ready(value):
    """``value`` with NumPy scalars and tuples turned into what :mod:`json` writes."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if not np.isfinite(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


