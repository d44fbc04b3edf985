"""Accuracy of the two horizon estimators, on the simulated camera and on real recordings.

``python -m models.vision_accuracy [--speeds ...] [--duration S] [--out DIR] [--estimators ...]
[--cleanup ruler|evidence] [--engine fast|brian2] [--no-real]``

Simulated camera: the still drone watches the disk turning at each speed
(:func:`plant.camera.record_spinning_disk`); each estimator's output is compared with the true
seen horizon angle. Per estimator and speed it reports

* ``mae_deg``: mean absolute error against the true angle at the estimate's own times: modulo 360°
  for the CPU baseline's full angle, modulo 180° for the spiking network's axial angle (the CPU
  also gets ``mae_axial_deg``, modulo 180°, to compare like with like);
* ``lag_ms``: the time shift of the truth that minimises that error (searched over
  ``[0, MAX_LAG_US]`` in ``LAG_STEP_US`` steps), and ``mae_lag_corrected_deg``, the error after
  removing it;
* ``mae_held_deg``: the error of the newest estimate every 50 µs, i.e. the estimate held
  until the next one, lag included: what a consumer reading it at any moment gets,
  and where a 1 kHz estimate pays for its update period (ω · 0.5 ms on average);
* ``update_rate_hz``: estimates per second over the evaluated span;
* ``fraction_with_estimate``: the share of the estimator's samples that hold an estimate.

Three series are scored: ``cpu`` (1 kHz Kalman output), ``snn`` (the network's 1 kHz moving
average, what the controller reads) and ``snn_raw`` (the network's 20 kHz read-out). The first
``SETTLE_S`` of each recording is left out. The network's clean-up rule is ``--cleanup``
(``HoughParameters.cleanup_rule``: the paper-sized ``ruler``, default, or the larger ``evidence``
rule); it runs on the compiled kernel (:mod:`models.engine.fast_vision`, spike for spike Brian2's) unless
``--engine brian2``. The report sets the raw 20 kHz error (lag included) beside the CPU baseline's
at each speed, for the goal "lower error than the CPU at 900 °/s and above".

Real recordings (``../shared/data``): on the spinning-wheel files each estimator's unwrapped
angle (modulo 180°: a bar has no dark side) must turn one way during the spin at a rate within
20 % of the principal-axis reference (:mod:`models.vision.principal_axis`, no Hough transform); the
spiking estimate must hold still before and after the spin; on the still DAVIS346 file no
estimator may report a turning line.

Writes ``accuracy.json`` (all figures), ``accuracy.md`` (tables and goals) and
``accuracy.png`` (error, lag and coverage against speed), each atomically.

This module is the command; the runs and scores are in :mod:`models.experiments.vision_runs`, the
real recordings' checks in :mod:`models.experiments.vision_recordings`, the goals and the report in
:mod:`models.experiments.vision_report` (their names are importable from here too).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser, exit_command

from models.experiments.vision_recordings import (RATE_TOLERANCE, SPIN_CONSISTENCY, STILL_RATE_LIMIT_DEG_S,
                                                  STILL_TOLERANCE_DEG, real_recordings_check, shared_data_dir,
                                                  spin_interval, still_check, wheel_check)
from models.experiments.vision_report import (format_number, goals, json_ready, markdown_report, plot_sweep,
                                              raw_against_cpu, real_goals)
from models.experiments.vision_runs import (ENGINES, HELD_GRID_US, LAG_STEP_US, MAX_LAG_US, SETTLE_S, SPEEDS_DEG_S,
                                            VisionAccuracyError, evaluate_speed, run_estimators, series_accuracy)

__all__ = [
    "VisionAccuracyError", "SPEEDS_DEG_S", "ENGINES", "series_accuracy", "evaluate_speed", "spin_interval",
    "wheel_check", "still_check", "real_recordings_check", "shared_data_dir", "run_estimators", "raw_against_cpu",
    "goals", "real_goals", "markdown_report", "plot_sweep", "build_parser", "main",
    "RATE_TOLERANCE", "STILL_TOLERANCE_DEG", "STILL_RATE_LIMIT_DEG_S", "SPIN_CONSISTENCY", "HELD_GRID_US",
]


# ---------------------------------------------------------------------------------------------
# Command line


def _speed(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of deg/s (got {text!r})") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite (got {text!r})")
    return value


def _duration(text):
    value = _speed(text)
    if value <= SETTLE_S:
        raise argparse.ArgumentTypeError(f"must be > {SETTLE_S} s, the settling time left out (got {text!r})")
    return value


def build_parser():
    """The command line's argument parser."""
    parser = ArgumentParser(prog="python -m models.vision_accuracy", description=__doc__.split("\n\n")[0])
    parser.add_argument("--speeds", type=_speed, nargs="+", default=list(SPEEDS_DEG_S), metavar="DEG_S",
                        help="disk speeds (deg/s); default: %(default)s")
    parser.add_argument("--duration", type=_duration, default=0.5, metavar="S", help="seconds per speed (default 0.5)")
    parser.add_argument("--out", default="vision_accuracy", metavar="DIR", help="output folder (created)")
    parser.add_argument("--estimators", nargs="+", choices=("snn", "cpu"), default=["snn", "cpu"])
    parser.add_argument("--cleanup", choices=("ruler", "evidence"), default="ruler",
                        help="the spiking network's clean-up rule (HoughParameters.cleanup_rule; default ruler)")
    parser.add_argument("--engine", choices=ENGINES, default="fast",
                        help="what runs the spiking network: the compiled kernel (fast, default) or brian2")
    parser.add_argument("--seed", type=int, default=0, help="camera seed")
    parser.add_argument("--no-real", action="store_true", help="skip the real recordings")
    parser.add_argument("--data", metavar="DIR", help="shared data folder (default ../shared/data or $NEURODRONE_SHARED_DATA)")
    return parser


def main(argv=None):
    """Run the evaluation; returns the exit code."""
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if args.data and not Path(args.data).is_dir():
        sys.stderr.write(f"error: --data {args.data}: no such folder\n")
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as problem:
        sys.stderr.write(f"error: --out {out}: cannot create the folder ({problem.strerror})\n")
        return 2
    from plant.errors import PlantError

    rows = []
    options = {"cleanup_rule": args.cleanup, "engine": args.engine}
    try:
        for speed in args.speeds:
            rows.append(evaluate_speed(speed, args.duration, args.estimators, seed=args.seed, **options))
            print(f"{speed:g} °/s ({args.cleanup}): "
                  + ", ".join(f"{n} {format_number(s['mae_deg'])}° (lag {format_number(s['lag_ms'])} ms)"
                              for n, s in rows[-1]["estimators"].items()), flush=True)
    except PlantError as problem:  # e.g. a speed the camera cannot record
        sys.stderr.write(f"error: {problem}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"interrupted: nothing written to {out}\n")
        return 130
    real = None if args.no_real else real_recordings_check(args.data, args.estimators, **options)
    result = {"config": {"speeds_deg_s": args.speeds, "duration_s": args.duration, "estimators": args.estimators,
                         "seed": args.seed, "settle_s": SETTLE_S, "max_lag_us": MAX_LAG_US, "lag_step_us": LAG_STEP_US,
                         "cleanup_rule": args.cleanup, "engine": args.engine},
              "sweep": rows, "real": real, "raw_against_cpu": raw_against_cpu(rows),
              "goals": [{"goal": t, "passed": p} for t, p in goals(rows) + real_goals(real)]}
    atomic_write(out / "accuracy.json", json.dumps(json_ready(result), indent=1, allow_nan=False))
    atomic_write(out / "accuracy.md", markdown_report(result))
    plot_sweep(out / "accuracy.png", rows, title=f"spiking network: {args.cleanup} clean-up")
    print(f"wrote {out / 'accuracy.json'}, {out / 'accuracy.md'}, {out / 'accuracy.png'}")
    return 0


if __name__ == "__main__":
    exit_command(main())
