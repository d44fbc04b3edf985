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

The experiments live in their own modules: ``tracking`` and ``hand_turns`` in
:mod:`models.experiments.tracking`, ``table1`` in :mod:`models.experiments.table1`, ``latency`` in
:mod:`models.experiments.latency`, ``sensitivity`` in :mod:`models.experiments.sensitivity`; the
report in :mod:`models.experiments.report`. This module is the command: its options, the
:class:`Context` the experiments share, and the order in which they run.

Everything goes to ``DIR`` (default ``out/reproduce``): ``results.json``, the figures,
``report.md`` (every number beside the paper's), and ``trials/`` with one result file per trial.
A run that is stopped and started again runs only the trials that are missing
(:mod:`models.loop.trials`). Bad input prints one line ``error: ...`` and exits with code 2.
"""


import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser, exit_command

from models.experiments.latency import run_latency
from models.experiments.paper_numbers import PAPER_LATENCY, PAPER_TABLE_I, PAPER_TRACKING
from models.experiments.report import TABLE1_KEYS, print_tracking, render_report
from models.experiments.tracking import (BASE_SPEEDS_DEG_S, MAX_SPEED_DEG_S, QUICK, SPEED_STEP_DEG_S, rig_of,
                                         rig_text, run_hand_turns, run_tracking, tracking_findings)
from models.loop.sweeps import SweepSession, run_sweep
from models.loop.trials import SweepLockedError, TrialError, folder_lock, result_path, write_json_atomic

__all__ = [
    "EXPERIMENTS",
    "BASE_SPEEDS_DEG_S",
    "SPEED_STEP_DEG_S",
    "MAX_SPEED_DEG_S",
    "QUICK",
    "PAPER",
    "Context",
    "rig_of",
    "render_report",
    "main",
]

#: The experiments, in the order they run.
EXPERIMENTS = ("tracking", "hand_turns", "table1", "latency", "core_map")

#: Experiments run only when ``--only`` names them (:mod:`models.experiments.sensitivity`: hundreds of trials).
OPTIONAL_EXPERIMENTS = ("sensitivity",)

#: The paper's numbers beside which the report puts ours (:mod:`models.experiments.paper_numbers`).
PAPER = {"table1": PAPER_TABLE_I, "tracking": PAPER_TRACKING, "latency": PAPER_LATENCY}

# the names the tests and older callers use for the helpers now in models.experiments.tracking
_tracking_findings, _rig_text = tracking_findings, rig_text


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
        # one Dask cluster for every sweep of this command (started by the first sweep that runs a trial)
        self.session = SweepSession(self.workers, self.scheduler)

    def sweep(self, specs, description, follow_up=None):
        """Run ``specs`` (and the trials ``follow_up`` calls for: :func:`models.loop.sweeps.run_sweep`) on
        the command's session; returns their results."""
        results = run_sweep(specs, self.trials_dir, progress=self.progress, description=description,
                            session=self.session, follow_up=follow_up)
        self.code_versions.update(r.get("code_version", "unknown") for r in results)
        return results

    def arrays_path(self, spec):
        """Where the trial ``spec`` keeps its traces (``.npz``; it may not exist)."""
        return result_path(self.trials_dir, spec).with_suffix(".npz")

    def arrays(self, spec):
        """The traces of the trial ``spec`` (None where it kept none)."""
        path = self.arrays_path(spec)
        return np.load(path) if path.exists() else None


# ------------------------------------------------------------------------------------------------
# Experiments: each returns its part of results.json (tracking and hand turns:
# models.experiments.tracking; latency: models.experiments.latency)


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


def _load_results(path, mode):
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"mode": mode}
    return data if data.get("mode") == mode else {"mode": mode}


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
        with folder_lock(ctx.out, "python -m models.reproduce"), ctx.session:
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
        atomic_write(ctx.out / "report.md", render_report(results))
        if name == "tracking":
            print_tracking(results["tracking"])
    print(f"wrote {results_path} and {ctx.out / 'report.md'} in {time.perf_counter() - started:.0f} s")
    return status


if __name__ == "__main__":
    exit_command(main())
