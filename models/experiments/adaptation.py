"""The paper's adaptation experiment (Table I, Fig. 4): set points with and without 125 g on an arm.

``python -m models.adaptation [--out DIR] [--quick] [--lead-in S] [--seed N] [--engine fast|brian2]
[--protocol continuous|separate]``

Encoder feedback, no vision; the adaptive spiking PD (:mod:`models.control.controller_snn`) and the
CPU PD (:class:`models.control.controller_cpu.CpuPD`), each without and with the 125 g weight at the
end of one arm. The protocol, its trials and their scores are those of
:mod:`models.experiments.table1` (the same as ``python -m models.reproduce --only table1``): by
default one continuous run per controller and load, 0° for a lead-in that is not scored
(:data:`LEAD_IN_S`, [chosen]), then +20°, −20°, +30°, −30°, +40°, −40°, 10 s each, learning carried
across; that module says why this reads the paper best. ``--protocol separate`` runs each set
point as its own 10 s run from rest at 0° with fresh weights instead. The RMSE per set point is
that of the true roll against the set point over its whole 10 s segment (the paper: "averaging
over runs of 10 seconds").

Outputs in ``DIR`` (default ``results/adaptation``), each written atomically: ``results.json``
(``{"rmse_deg": {"snn_adaptive"|"cpu_pd": {"no_weight"|"with_weight": {"+20": ..., ...}}}, ...}``),
``table.md`` (each cell beside the paper's Table I), ``roll.png`` (roll against time, like Fig. 4),
``adaptation.png`` (B's count and the FF → B weights over time) and ``traces.npz``.
"""

import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser, exit_command
from models.experiments import table1
from models.experiments.outputs import pyplot, save_figure
from models.experiments.paper_numbers import PAPER_TABLE_I, TABLE_I_CONDITIONS as CONDITIONS
from models.experiments.paper_numbers import TABLE_I_CONTROLLERS as CONTROLLERS, set_point_label
from models.experiments.table1 import (ENGINES, LEAD_IN_S, PROTOCOLS, QUICK_LEAD_IN_S, QUICK_SEGMENT_S, SEGMENT_S,
                                       SET_POINTS_DEG, STEADY_WINDOW_S, AdaptationError, Trace, build_controller,
                                       run_cpu_trial, run_snn_trial, segment_rmse, steady_state_error)
from models.loop.trials import write_json_atomic, write_npz_atomic

__all__ = [
    "SET_POINTS_DEG",
    "SEGMENT_S",
    "QUICK_SEGMENT_S",
    "LEAD_IN_S",
    "PROTOCOLS",
    "PAPER_TABLE_I",
    "AdaptationError",
    "Trace",
    "run_cpu_trial",
    "run_snn_trial",
    "build_controller",
    "ENGINES",
    "segment_rmse",
    "steady_state_error",
    "set_point_label",
    "run_experiment",
    "format_table",
    "main",
]


def run_experiment(out_dir, quick=False, seed=0, set_points_deg=SET_POINTS_DEG, segment_s=None, lead_in_s=None,
                   progress=None, engine="fast", protocol="continuous"):
    """Run Table I's trials (:func:`models.experiments.table1.protocol_trials`) and write
    ``results.json``, ``table.md``, the plots and the traces.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    quick : bool
        Segments of :data:`QUICK_SEGMENT_S` instead of :data:`SEGMENT_S`.
    seed : int
        Seed of the drone's encoder.
    set_points_deg : sequence of float
        Set points (default the paper's six).
    segment_s : float, optional
        Time per set point (overrides ``quick``).
    lead_in_s : float, optional
        Time at 0° before the first set point, not scored (default :data:`LEAD_IN_S`, or
        :data:`QUICK_LEAD_IN_S` with ``quick``; none with ``protocol="separate"``).
    progress : callable, optional
        Called with a line of text after each trial.
    engine : {"fast", "brian2"}
        Engine of the spiking controller (:data:`ENGINES`).
    protocol : {"continuous", "separate"}
        :data:`PROTOCOLS`: one run through all set points (default), or one run per set point.

    Returns
    -------
    dict
        The content of ``results.json``.
    """
    from models.brian_setup import configure_brian
    from models.control.controller_snn import ControllerParameters
    from plant.rig import PAPER_EXTRA_MASS_KG

    trials = table1.protocol_trials(protocol, quick=quick, seed=seed, engine=engine, set_points_deg=set_points_deg,
                                    segment_s=segment_s, lead_in_s=lead_in_s)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    configure_brian()  # the fast engine builds Brian2's description too (and compiles nothing)
    summaries, pieces = [], {}
    for params in trials:
        summary, arrays = table1.trial(params)
        summaries.append(summary)
        pieces.setdefault((params["controller"], params["condition"]), []).append(
            table1.Trace.from_arrays(arrays, wall_s=summary["wall_s"]))
        if progress:
            progress(f"{table1.trial_label(params)}: {summary['wall_s']:.1f} s wall for {summary['sim_s']:.0f} s simulated")
    traces = {key: _joined(parts) for key, parts in pieces.items()}
    first = trials[0]
    results = {
        **table1.table(trials, summaries),
        "paper_rmse_deg": PAPER_TABLE_I,
        "protocol": protocol,
        "set_points_deg": [float(a) for a in set_points_deg],
        "segment_s": first["segment_s"],
        "lead_in_s": first["lead_in_s"],
        "lead_in_set_point_deg": 0.0,
        "quick": bool(quick),
        "seed": seed,
        "engine": engine,
        "extra_mass_kg": PAPER_EXTRA_MASS_KG,
        "gains": {"kp": table1.GAINS[0], "kd": table1.GAINS[1]},
        "controller_parameters": asdict(ControllerParameters()),
        "differences_from_paper": table1.differences_from_paper(protocol),
    }
    write_json_atomic(out_dir / "results.json", results)
    atomic_write(out_dir / "table.md", format_table(results))
    arrays = {f"{c}__{k}__{name}": value for (c, k), tr in traces.items() for name, value in tr.arrays().items()}
    write_npz_atomic(out_dir / "traces.npz", arrays)
    _plot_roll(out_dir / "roll.png", traces)
    _plot_adaptation(out_dir / "adaptation.png", traces)
    return results


def _joined(traces):
    """One trace of several runs one after another (the ``"separate"`` protocol), times shifted."""
    if len(traces) == 1:
        return traces[0]
    shift, parts = 0.0, {name: [] for name in Trace.ARRAYS}
    for tr in traces:
        for name, value in tr.arrays().items():
            parts[name].append(value + shift if name.endswith("t_s") else value)
        shift += len(tr.t_s) / 1000.0
    joined = {name: np.concatenate(p) for name, p in parts.items() if p}
    return Trace.from_arrays(joined, wall_s=sum(tr.wall_s for tr in traces))


def format_table(results):
    """Markdown: our RMSE beside the paper's Table I, per set point, and the reasons they differ."""
    labels = [set_point_label(a) for a in results["set_points_deg"]]
    names = {"snn_adaptive": "Adaptive SNN PD", "cpu_pd": "Non-adaptive CPU PD"}
    if results.get("protocol", "continuous") == "continuous":
        protocol = (f"one run through the set points, {results['segment_s']:g} s each, after "
                    f"{results.get('lead_in_s', 0.0):g} s at 0° (not scored)")
    else:
        protocol = f"each set point its own run of {results['segment_s']:g} s from rest at 0° (--protocol separate)"
    lines = [f"RMSE (deg) per set point, ours (paper's Table I); {protocol}"
             + (" (--quick: not comparable with the paper's 10 s)" if results.get("quick") else ""), "",
             "| condition | controller | " + " | ".join(labels) + " |",
             "|---|---|" + "---|" * len(labels)]
    for condition, title in (("no_weight", "no added weight"), ("with_weight", "with 125 g")):
        for c in CONTROLLERS:
            cells = []
            for lab in labels:
                ours = results["rmse_deg"][c][condition][lab]
                paper = PAPER_TABLE_I[c][condition].get(lab)
                cells.append(f"{ours:.1f} ({paper:.1f})" if paper is not None else f"{ours:.1f}")
            lines.append(f"| {title} | {names[c]} | " + " | ".join(cells) + " |")
    lines += ["", "Steady-state error (deg, mean of roll − set point over the last "
              f"{min(STEADY_WINDOW_S, results['segment_s'] / 2):g} s of each set point):", "",
              "| condition | controller | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
    for condition, title in (("no_weight", "no added weight"), ("with_weight", "with 125 g")):
        for c in CONTROLLERS:
            cells = [f"{results['steady_state_error_deg'][c][condition][lab]:+.1f}" for lab in labels]
            lines.append(f"| {title} | {names[c]} | " + " | ".join(cells) + " |")
    lines += ["", "RMSE with the weight / without it (paper: CPU 2-3×, adaptive SNN about 1×):", ""]
    for c in CONTROLLERS:
        r = results["rmse_ratio_with_to_without"][c]
        lines.append(f"- {names[c]}: " + ", ".join(f"{lab} {r[lab]:.2f}" for lab in labels)
                     + f"; mean {results['mean_rmse_ratio_with_to_without'][c]:.2f}")
    lines += ["", "Why cells differ from the paper:", ""] + [f"- {reason}" for reason in results["differences_from_paper"]]
    return "\n".join(lines) + "\n"


# --- output ----------------------------------------------------------------------------------------
def _plot_roll(path, traces):
    plt = pyplot()

    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True, sharey=True)
    titles = {"snn_adaptive": "adaptive SNN PD", "cpu_pd": "CPU PD (no adaptation)"}
    for col, c in enumerate(CONTROLLERS):
        for row, k in enumerate(CONDITIONS):
            ax = axes[row, col]
            tr = traces[(c, k)]
            ax.plot(tr.t_s, tr.set_point_deg, color="0.5", lw=1, ls="--", label="set point")
            ax.plot(tr.t_s, tr.roll_deg, lw=1, label="roll")
            ax.set_title(f"{titles[c]}, {'with 125 g' if k == 'with_weight' else 'no added weight'}", fontsize=10)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("roll (deg)")
            if row == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_adaptation(path, traces):
    plt = pyplot()

    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    for k, color in (("no_weight", "tab:blue"), ("with_weight", "tab:red")):
        tr = traces[("snn_adaptive", k)]
        label = "with 125 g" if k == "with_weight" else "no added weight"
        axes[0].plot(tr.t_s, tr.roll_deg - tr.set_point_deg, color=color, lw=0.8, label=label)
        step = max(1, len(tr.b_t_s) // 6000)
        axes[1].plot(tr.b_t_s[::step], tr.b_count[::step], color=color, lw=0.8, label=label)
        axes[2].plot(tr.w_t_s, tr.w_plus, color=color, lw=1, label=f"FF+ → B, {label}")
        axes[2].plot(tr.w_t_s, tr.w_minus, color=color, lw=1, ls="--", label=f"FF− → B, {label}")
    axes[0].set_ylabel("roll − set point (deg)")
    axes[0].set_ylim(-45, 45)
    axes[1].set_ylabel("B neurons firing")
    axes[2].set_ylabel("plastic weight")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_title("adaptive SNN PD: tracking error, B's activity and the FF → B weights", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


# --- command line ----------------------------------------------------------------------------------
def main(argv=None):
    """Command line: ``python -m models.adaptation [--out DIR] [--quick] [--seed N] [--engine fast|brian2]
    [--protocol continuous|separate]``."""
    parser = ArgumentParser(prog="python -m models.adaptation", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/adaptation", help="output folder (default results/adaptation)")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_SEGMENT_S:g} s per set point instead of {SEGMENT_S:g} s")
    parser.add_argument("--seed", type=int, default=0, help="seed of the drone's encoder (default 0)")
    parser.add_argument("--lead-in", type=float, default=None, metavar="S",
                        help=f"time at 0° before the first set point, not scored (default {LEAD_IN_S:g} s, "
                             f"{QUICK_LEAD_IN_S:g} s with --quick, none with --protocol separate; 0: none)")
    parser.add_argument("--engine", choices=ENGINES, default="fast",
                        help="engine of the spiking controller: the compiled kernel (default, the same spikes and "
                             "weights) or Brian2's runtime")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="continuous",
                        help="continuous (default): one run per controller and load through all set points, "
                             "learning carried across; separate: each set point its own run from rest, fresh weights")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad arguments (one "error: ..." line already printed) or --help
        return exc.code
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"error: --out {args.out}: exists and is not a folder", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: --out {args.out}: cannot create the folder ({exc.strerror})", file=sys.stderr)
        return 2
    try:
        results = run_experiment(out, quick=args.quick, seed=args.seed, lead_in_s=args.lead_in,
                                 progress=lambda line: print(line, file=sys.stderr, flush=True), engine=args.engine,
                                 protocol=args.protocol)
    except AdaptationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: the files already in {out} are whole (each is written atomically)", file=sys.stderr)
        return 130
    print(format_table(results))
    print(f"written: {out / 'results.json'}, {out / 'table.md'}, {out / 'roll.png'}, {out / 'adaptation.png'}")
    return 0


if __name__ == "__main__":
    exit_command(main())
