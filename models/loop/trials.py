"""Trials of a sweep: their specs and keys, one JSON file per finished trial, the closed-loop trial.

A trial is a :class:`TrialSpec`: a runner (a module-level function named ``"module:function"``)
and its JSON parameters. Its key is a hash of the spec, so that the same spec always maps to the
same file, ``<out>/<experiment>/<key>.json``. The file is written atomically when the trial
finishes (to a temporary file in the same folder, then :func:`os.replace`), after its traces
(``<key>.npz``, also atomic): a sweep killed at any moment leaves only whole results, and a sweep
started again runs only the trials whose JSON is missing (:func:`models.loop.sweeps.run_sweep`,
which runs them on Dask).

The default runner, :func:`closed_loop_trial`, runs :func:`models.loop.closed_loop.run_closed_loop` and
scores it with :mod:`models.loop.metrics`.
"""

import contextlib
import hashlib
import importlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.kernel_cache import project_digest
from models.errors import ModelError

__all__ = [
    "TrialError",
    "SweepLockedError",
    "folder_lock",
    "TrialSpec",
    "trial_key",
    "result_path",
    "load_result",
    "write_json_atomic",
    "write_npz_atomic",
    "execute_trial",
    "code_version",
    "closed_loop_trial",
    "closed_loop_spec",
]

#: Version of the result layout; part of every key, so that results of an older layout are redone.
RESULT_FORMAT = 2


class TrialError(ModelError, ValueError):
    """A trial spec or a sweep setting is invalid; the message names it, its value and the limit."""


class SweepLockedError(TrialError):
    """Another process is writing into the same folder (it holds the folder's lock)."""


#: Name of the lock file a sweep holds in its folder while it runs.
LOCK_NAME = ".lock"


@contextlib.contextmanager
def folder_lock(folder, what="a sweep"):
    """Hold ``<folder>/.lock`` (an exclusive :func:`fcntl.flock`) while the block runs.

    The lock goes with the process: a process that is killed releases it, so a crashed run never
    blocks the next one. The file holds the holder's pid, for the message. The block's end unlocks
    explicitly before closing: processes forked inside the block (a session's Dask workers) share
    the lock's open file, and closing this process's copy alone would leave the folder locked.

    Raises
    ------
    SweepLockedError
        Another process holds the lock; the message names the folder and that process.
    """
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    handle = open(path, "a+")
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise SweepLockedError(f"{folder}: in use by another run (pid {holder}, lock {path}); wait for it to "
                                   f"finish or choose another folder for {what}") from None
        try:
            handle.seek(0)
            handle.truncate()
            handle.write(str(os.getpid()))
            handle.flush()
            yield path
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)  # for every process that shares the open file
    finally:
        handle.close()


@dataclass(frozen=True)
class TrialSpec:
    """One trial.

    Attributes
    ----------
    experiment : str
        Folder of its result (a plain name: letters, digits, ``_``, ``-``).
    runner : str
        ``"module:function"``; the function takes ``params`` (a dict) and returns
        ``(summary, arrays)``: a JSON-serialisable dict and a dict of NumPy arrays (or None).
    params : dict
        JSON-serialisable parameters, including the seed.
    sim_seconds : float
        Simulated time of the trial (s), for the progress bar.
    label : str
        Short description for the bar and the reports (not part of the key).
    """

    experiment: str
    runner: str
    params: dict = field(default_factory=dict)
    sim_seconds: float = 0.0
    label: str = ""

    def __post_init__(self):
        name = self.experiment
        if not name or not all(c.isalnum() or c in "_-" for c in name):
            raise TrialError(f"TrialSpec.experiment: must be a plain name of letters, digits, _ or - (got {name!r})")
        if ":" not in self.runner:
            raise TrialError(f"TrialSpec.runner: must read 'module:function' (got {self.runner!r})")
        try:
            json.dumps(self.params, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise TrialError(f"TrialSpec.params: must be JSON-serialisable ({exc})") from None

    @property
    def key(self):
        """Hash of the spec (16 hex digits)."""
        return trial_key(self)

    def to_dict(self):
        """JSON form of the spec."""
        return {"experiment": self.experiment, "runner": self.runner, "params": self.params,
                "sim_seconds": float(self.sim_seconds), "label": self.label}


def trial_key(spec):
    """16 hex digits of SHA-256 over the canonical JSON of experiment, runner, params and format."""
    canonical = json.dumps({"experiment": spec.experiment, "runner": spec.runner, "params": spec.params,
                            "format": RESULT_FORMAT}, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:16]


def result_path(out_dir, spec):
    """Path of the trial's JSON result."""
    return Path(out_dir) / spec.experiment / f"{spec.key}.json"


def write_json_atomic(path, data):
    """Write ``data`` as JSON to ``path`` atomically (temporary file, then :func:`os.replace`)."""
    text = json.dumps(data, indent=1, sort_keys=True, allow_nan=True)
    atomic_write(path, lambda h: h.write(text.encode("utf-8")))


def write_npz_atomic(path, arrays):
    """Write arrays to a ``.npz`` atomically."""
    atomic_write(path, lambda h: np.savez_compressed(h, **arrays))


def load_result(out_dir, spec):
    """The finished trial's result dict, or None when it has not finished (or its file is unreadable)."""
    path = result_path(out_dir, spec)
    try:
        with open(path, encoding="utf-8") as handle:
            data = json.load(handle)
    except (OSError, ValueError):
        return None
    if data.get("key") != spec.key:
        return None
    return data


def _resolve(runner):
    module_name, _, function_name = runner.partition(":")
    try:
        module = importlib.import_module(module_name)
        return getattr(module, function_name)
    except (ImportError, AttributeError) as exc:
        raise TrialError(f"TrialSpec.runner: cannot load {runner!r} ({exc})") from None


def code_version():
    """The version of the project's sources as they are now: the 16 hex digits of
    :func:`neurodrone_common.kernel_cache.project_digest` (every Python file of the packages; the
    name of Numba's cache folder, too).

    Stored in every result (not part of the key: a sweep resumed after a change of the code keeps
    what it has; :func:`models.experiments.reproduce` reports when results come from more than one version,
    and deleting ``trials/`` redoes them all).
    """
    return project_digest()


def execute_trial(spec_dict, out_dir):
    """Run one trial and write its result; the function Dask workers call.

    Parameters
    ----------
    spec_dict : dict
        :meth:`TrialSpec.to_dict`.
    out_dir : str
        Sweep folder.

    Returns
    -------
    dict
        The result as written: ``key``, ``spec``, ``summary`` and ``arrays_file`` (or None).
    """
    spec = TrialSpec(**spec_dict)
    function = _resolve(spec.runner)
    summary, arrays = function(dict(spec.params))
    path = result_path(out_dir, spec)
    arrays_file = None
    if arrays:
        arrays_file = f"{spec.key}.npz"
        write_npz_atomic(path.with_name(arrays_file), arrays)
    result = {"key": spec.key, "spec": spec.to_dict(), "summary": summary, "arrays_file": arrays_file,
              "format": RESULT_FORMAT, "code_version": code_version()}
    write_json_atomic(path, result)
    return result


# ---------------------------------------------------------------------------------------------
# The closed-loop trial


#: Runners of a closed-loop trial per engine of the spiking vision: Brian2's runtime, or the
#: compiled kernel of :mod:`models.engine.fast_vision` (the same network, spike for spike, faster).
CLOSED_LOOP_RUNNERS = {"brian2": "models.loop.trials:closed_loop_trial", "fast": "models.engine.fast_vision:closed_loop_trial"}


def closed_loop_spec(experiment, config, *, window_s=None, label="", engine="brian2"):
    """The :class:`TrialSpec` of one closed-loop run.

    Parameters
    ----------
    experiment : str
        Result folder.
    config : models.loop.closed_loop.ClosedLoopConfig
    window_s : float, optional
        Analysis window (s) of the tracking metrics; default the paper's 5 s, or half the run when
        it is shorter than 10 s.
    label : str
    engine : {"brian2", "fast"}
        Engine of the spiking vision (:data:`CLOSED_LOOP_RUNNERS`); part of the key.
    """
    if engine not in CLOSED_LOOP_RUNNERS:
        raise TrialError(f"closed_loop_spec.engine: must be one of {sorted(CLOSED_LOOP_RUNNERS)} (got {engine!r})")
    params = {"config": config.to_dict()}
    if window_s is not None:
        params["window_s"] = float(window_s)
    return TrialSpec(experiment=experiment, runner=CLOSED_LOOP_RUNNERS[engine], params=params,
                     sim_seconds=float(config.duration_s), label=label)


def closed_loop_trial(params, build_parts=None):
    """Runner of a closed-loop trial: run, score, return (summary, traces).

    ``build_parts`` (a function of the config returning :class:`models.loop.closed_loop.LoopParts`)
    chooses the engine: None builds the Brian2 parts (:func:`models.loop.closed_loop.build_parts`);
    :func:`models.engine.fast_vision.closed_loop_trial` passes the compiled kernels' builder.

    The summary holds the tracking metrics (:func:`models.loop.metrics.tracking_metrics`, modulo 180°
    on the spiking path), the set-point RMSE over the whole run on the encoder path, the measured
    latencies, the number of events, the wall time and the starvation diagnostics of
    :func:`models.loop.starvation.starvation_summary` over the analysis window.
    """
    from models.loop.closed_loop import ClosedLoopConfig, run_closed_loop
    from models.loop.metrics import MAX_SHIFT_S, WINDOW_S, modulo_for_path, set_point_rmse, tracking_metrics
    from models.loop.starvation import starvation_summary

    config = ClosedLoopConfig.from_dict(params["config"])
    result = run_closed_loop(config, parts=None if build_parts is None else build_parts(config))
    summary = {"latencies": result.latencies, "n_events": int(result.n_events), "wall_s": float(result.wall_s),
               "duration_s": float(config.duration_s), "path": config.path, "controller": config.controller}
    if config.path == "encoder":
        summary["set_point_rmse_deg"] = set_point_rmse(result.drone_encoder_deg, result.disk_encoder_deg)
    window = params.get("window_s")
    if window is None:
        window = WINDOW_S if config.duration_s >= 2 * WINDOW_S else config.duration_s / 2
    max_shift = min(MAX_SHIFT_S, max(0.0, config.duration_s - window - 1e-3))
    metrics = tracking_metrics(result.t_s, result.drone_encoder_deg, result.disk_encoder_deg,
                               modulo_deg=modulo_for_path(config.path), window_s=window, max_shift_s=max_shift)
    summary["tracking"] = metrics.to_dict()
    # share of the ticks of the analysis window at which the estimate did not change at all: a
    # spiking vision whose memory holds its last angle (too few events to fire the Hough layer)
    est = result.estimate_deg[-int(round(window * 1000)):]
    same = np.diff(est) == 0
    summary["estimate_unchanged_fraction"] = float(np.mean(same)) if len(same) else float("nan")
    # is the vision starved of events (models.loop.starvation), over the same window
    summary.update(starvation_summary(result, window))
    return summary, result.traces()
