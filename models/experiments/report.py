"""``report.md`` of ``python -m models.reproduce``: every number of ``results.json`` beside the paper's."""

from models.experiments import tracking as _tracking
from models.experiments.outputs import fmt, ms, percent
from models.experiments.paper_numbers import (PAPER_LATENCY, PAPER_TABLE_I, PAPER_TRACKING, TABLE_I_SET_POINTS_DEG,
                                              set_point_label)
from models.experiments.tracking import PATH_NAMES, QUICK, rig_text
from models.loop.starvation import DIAGNOSTICS_HEADER, diagnostics_cells

__all__ = ["TABLE1_KEYS", "render_report", "print_tracking"]

#: Table I's controllers and loads under the keys of this command's ``results.json``:
#: ``"snn_pd/0g"``, ``"pd/125g"`` (those of :mod:`models.experiments.table1` in brackets).
TABLE1_KEYS = {("snn_adaptive", "no_weight"): "snn_pd/0g", ("cpu_pd", "no_weight"): "pd/0g",
               ("snn_adaptive", "with_weight"): "snn_pd/125g", ("cpu_pd", "with_weight"): "pd/125g"}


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
                  f"Paper: {PAPER_TRACKING}.", ""]
        if tracking.get("rig"):
            lines += [rig_text(tracking["rig"]), ""]
        lines += ["The spiking path's RMSE modulo 360° (what the encoders measure) and its 180° slips "
                  "against the disk in the window are beside it.", "",
                  "| disk speed (°/s) | CPU RMSE (°) | CPU lost | CPU shift (ms) | spiking RMSE mod 180° (°) | "
                  "spiking RMSE mod 360° (°) | spiking 180° slips | spiking lost | "
                  "spiking shift (ms) | estimate RMSE CPU / spiking (°) | spiking estimate frozen (% of ticks) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        speeds = sorted({int(s) for p in _tracking.PATHS for s in tracking.get(p, {})})
        for s in speeds:
            c, n = tracking.get("cpu", {}).get(str(s), {}), tracking.get("snn", {}).get(str(s), {})
            lines.append(f"| {s} | {fmt(c.get('rmse_deg'))} | {fmt(c.get('lost_track'))} | "
                         f"{fmt(ms(c.get('shift_s')), 0)} | {fmt(n.get('rmse_deg'))} | "
                         f"{fmt(n.get('rmse_deg_360'))} | {fmt(n.get('slips_180'))} | "
                         f"{fmt(n.get('lost_track'))} | {fmt(ms(n.get('shift_s')), 0)} | "
                         f"{fmt(c.get('estimate_rmse_deg'))} / {fmt(n.get('estimate_rmse_deg'))} | "
                         f"{fmt(percent(n.get('estimate_unchanged_fraction')), 0)} |")
        f = tracking.get("findings", {})
        high = f.get("highest_tracked_deg_s", {})
        lines += ["", "Findings (measured):", "",
                  f"- highest speed tracked: CPU path {fmt(high.get('cpu'))} °/s, spiking path "
                  f"{fmt(high.get('snn'))} °/s (paper: the Loihi path up to 1200 °/s);",
                  f"- speeds where the spiking path's error is lower than the CPU path's: "
                  f"{', '.join(str(s) for s in f.get('snn_lower_error_at_deg_s', [])) or 'none'} "
                  "(paper: at high speed);",
                  f"- spiking path worse than the CPU path at low speed (≤ 200 °/s): "
                  f"{fmt(f.get('snn_worse_at_low_speed'))} (paper: yes).", ""]
        lines += ["Is the vision starved of events? Over the same window: events per 50 µs step (percentiles "
                  "10/50/90, all and within 2 px of the true horizon), the share of steps in which the Hough "
                  "layer fires (CPU path: of its 1 ms updates with a Hough measurement), the share of 1 kHz "
                  "ticks whose estimate's newest evidence is older than 5 ms, and how fast the seen horizon "
                  "moves (percentiles of |d(seen angle)/dt|).", "",
                  "| disk speed (°/s) | path | " + " | ".join(DIAGNOSTICS_HEADER) + " |",
                  "|---|---|" + "---|" * len(DIAGNOSTICS_HEADER)]
        for s in speeds:
            for p in _tracking.PATHS:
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
        for p in _tracking.PATHS:
            h = hand.get(p, {})
            lines.append(f"| {PATH_NAMES[p]} | {fmt(h.get('rmse_deg'))} | {fmt(ms(h.get('shift_s')), 0)} | "
                         f"{fmt(h.get('max_error_deg'))} |")
        lines += ["", "![Fig. 6](fig6_hand_turns.png)", ""]
    table1 = results.get("table1")
    if table1:
        from models.experiments.table1 import LEAD_IN_S

        protocol = table1.get("protocol") or {}
        labels = [set_point_label(sp) for sp in TABLE_I_SET_POINTS_DEG]
        lines += ["## Set points with encoder feedback (Table I)", "",
                  f"RMSE (°) over the {fmt(protocol.get('segment_s', 10.0), 0)} s at each set point of one "
                  f"continuous run per controller and load (after {fmt(protocol.get('lead_in_s', LEAD_IN_S), 0)} s at 0°, "
                  "not scored; `models.experiments.table1`, the same as `python -m models.adaptation`); "
                  "ours / the paper's.", "",
                  "| controller | weight | " + " | ".join(f"{lab}°" for lab in labels) + " |",
                  "|---|---|" + "---|" * len(labels)]
        for condition in ("no_weight", "with_weight"):
            for controller, name in (("snn_adaptive", "adaptive SNN PD"), ("cpu_pd", "CPU PD")):
                key = TABLE1_KEYS[(controller, condition)]
                row = table1.get(key, {})
                paper = PAPER_TABLE_I[controller][condition]
                cells = [f"{fmt(row.get(lab), 1)} / {paper[lab]}" for lab in labels]
                lines.append(f"| {name} | {key.split('/')[1][:-1]} g | " + " | ".join(cells) + " |")
        lines.append("")
    lat = results.get("latency")
    if lat:
        p = PAPER_LATENCY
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
            cells = [fmt(lat.get(n, {}).get(key), 3) for n in ("cpu", "snn_dma", "snn_embedded_cpu")]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
        lines += ["", f"Motor plant's command-step delay (measured on the rig model): "
                      f"{fmt(lat.get('plant_command_step_delay_ms'), 1)} ms (paper: {p['plant_delay_ms']} ms).", "",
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


def print_tracking(tracking):
    """The tracking rows as lines on the terminal."""
    if tracking.get("rig"):
        print(rig_text(tracking["rig"]))
    for path in _tracking.PATHS:
        for speed, row in sorted(tracking.get(path, {}).items(), key=lambda kv: int(kv[0])):
            state = "line lost" if row["lost_track"] else "tracks"
            print(f"tracking {int(speed):5d} °/s  {path}: RMSE {row['rmse_deg']:7.2f}°  ({state}; delay "
                  f"{row['shift_s'] * 1000:.0f} ms, {row['wall_s']:.0f} s wall)")
