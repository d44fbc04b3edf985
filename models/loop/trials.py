"""Sweeps of trials: one JSON file per finished trial, run in parallel on Dask, resumable.

A trial is a :class:`TrialSpec`: a runner (a module-level function named ``"module:function"``)
and its JSON parameters. Its key is a hash of the spec, so that the same spec always maps to the
same file, ``<out>/<experiment>/<key>.json``. The file is written atomically when the trial
finishes (to a temporary file in the same folder, then :func:`os.replace`), after its traces
(``<key>.npz``, also atomic): a sweep killed at any moment leaves only whole results, and a sweep
started again runs only the trials whose JSON is missing (:func:`run_sweep`).

Trials run on Dask (``dask.distributed``): a :class:`~dask.distributed.LocalCluster` of worker
processes by default (one thread each; ``workers`` of them), or an existing cluster given by its
scheduler address. ``workers=0`` runs the trials one after another in this process, without Dask.
A command that runs several sweeps keeps one cluster for all of them in a :class:`SweepSession`
(started at its first sweep that has trials to run, closed when the session ends).
A tqdm bar counts the simulated seconds of the finished trials, and shows trials done / total.

The default runner, :func:`closed_loop_trial`, runs :func:`models.loop.closed_loop.run_closed_loop` and
scores it with :mod:`models.loop.metrics`.
"""

import contextlib
import hashlib
import importlib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from models.errors import ModelError
from models.loop import compile_ahead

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
    "run_sweep",
    "SweepSession",
    "warm_up",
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
#: Times a trial is handed to Dask when its worker process dies under it (Dask itself retries a
#: task on another worker up to ``distributed.scheduler.allowed-failures`` times, then gives up
#: with ``KilledWorker``; the sweep then submits the trial again, up to this many times in all).
#: [chosen] 3: a trial that kills its worker three times over is not a passing accident.
TRIAL_SUBMISSIONS = 3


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


_CODE_VERSION = None


def code_version():
    """SHA-256 (16 hex digits) of the project's ``plant`` and ``models`` sources as they are now.

    Stored in every result (not part of the key: a sweep resumed after a change of the code keeps
    what it has; :func:`models.experiments.reproduce` reports when results come from more than one version,
    and deleting ``trials/`` redoes them all).
    """
    global _CODE_VERSION
    if _CODE_VERSION is None:
        root = Path(__file__).resolve().parents[2]
        digest = hashlib.sha256()
        for folder in ("plant", "models"):
            for path in sorted((root / folder).rglob("*.py")):
                digest.update(path.relative_to(root).as_posix().encode("utf-8"))
                digest.update(path.read_bytes())
        _CODE_VERSION = digest.hexdigest()[:16]
    return _CODE_VERSION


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


def run_sweep(specs, out_dir, *, workers=None, scheduler=None, progress=True, description="trials", session=None):
    """Run the trials whose results are missing; return every trial's result, in ``specs`` order.

    Parameters
    ----------
    specs : sequence of TrialSpec
        Trials of the sweep (duplicates run once).
    out_dir : str or path-like
        Sweep folder; results go to ``<out_dir>/<experiment>/<key>.json``.
    workers : int, optional
        Worker processes of the local cluster; default ``min(missing trials, os.cpu_count())``.
        0 runs the trials in this process, one after another.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); ``workers`` is then ignored.
    progress : bool
        Show a tqdm bar (simulated seconds; trials done / total).
    description : str
        Text before the bar.
    session : SweepSession, optional
        Run on this session's cluster (kept open for the next sweeps); ``workers`` and
        ``scheduler`` are then the session's.

    Returns
    -------
    list of dict
        The results (see :func:`execute_trial`).
    """
    specs = list(specs)
    if session is not None:
        workers, scheduler = session.workers, session.scheduler
    if workers is not None and int(workers) < 0:
        raise TrialError(f"run_sweep.workers: must be >= 0 (got {workers})")
    out_dir = str(out_dir)
    by_key = {}
    for spec in specs:
        by_key.setdefault(spec.key, spec)
    results = {}
    for key, spec in by_key.items():
        done = load_result(out_dir, spec)
        if done is not None:
            results[key] = done
    missing = [spec for key, spec in by_key.items() if key not in results]
    sim_ms = {key: int(round(float(spec.sim_seconds) * 1000)) for key, spec in by_key.items()}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(sim_ms.values()) / 1000.0, unit="sim s", desc=description, dynamic_ncols=True,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s "
                              "[{elapsed}<{remaining}] {postfix}")

    def show():
        if bar is not None:
            bar.n = sum(sim_ms[k] for k in results) / 1000.0
            bar.set_postfix_str(f"trials {len(results)}/{len(by_key)}")  # refreshes the bar

    show()

    def finished(result):
        results[result["key"]] = result
        show()

    try:
        if missing:
            with folder_lock(out_dir, "this sweep"):
                # a sweep that held the lock before us may have finished some of these meanwhile
                missing = [spec for spec in missing if _take_finished(out_dir, spec, results)]
                show()
                if missing and scheduler is None and workers == 0:
                    for spec in missing:
                        finished(execute_trial(spec.to_dict(), out_dir))
                elif missing and session is not None:
                    _run_on_client(session.client(missing), missing, out_dir, finished)
                elif missing:  # a session of its own, with no more workers than trials
                    own_workers = int(workers) if workers else min(len(missing), os.cpu_count() or 1)
                    with SweepSession(own_workers, scheduler) as own:
                        _run_on_client(own.client(missing), missing, out_dir, finished)
    finally:
        if bar is not None:
            bar.close()
    return [results[spec.key] for spec in specs]


def _take_finished(out_dir, spec, results):
    """False (and the result taken) when the trial's result exists now; True when it must run."""
    done = load_result(out_dir, spec)
    if done is None:
        return True
    results[spec.key] = done
    return False


def _import_brian_plugin_class():
    from dask.distributed import WorkerPlugin

    class ImportBrianOnWorkers(WorkerPlugin):
        """Import Brian2 on each worker's main thread (its event loop), before any task.

        Brian2 installs a SIGINT handler when first imported, which Python allows only in the main
        thread; Dask runs tasks in a thread pool, so the first import must happen here.
        """

        def setup(self, worker):
            import brian2  # noqa: F401

    return ImportBrianOnWorkers


def _ImportBrianOnWorkers():
    return _import_brian_plugin_class()()


#: Simulated time of a warm-up trial (s) [chosen]: 50 ms, every 1 ms update and 50 µs step of the
#: loop, the camera's and the estimators' windows (3 ms) filled, every kernel of the trial called.
WARM_UP_S = 0.05
#: How local workers are started: ``"fork"`` on Linux [chosen], ``"spawn"`` elsewhere (Dask's
#: default). A forked worker starts with everything the sweep's process has imported and
#: compiled (Brian2, Numba's kernels after :func:`warm_up`): 0.2-0.3 s to start two workers
#: against 4-12 s for spawned ones, which import everything again and load every kernel.
WORKER_START_METHOD = "fork" if sys.platform.startswith("linux") else "spawn"


def _warm_up_key(spec):
    """Trials that call the same kernels: the same runner, vision path and controller."""
    config = spec.params.get("config", {}) if isinstance(spec.params, dict) else {}
    return spec.runner, config.get("path"), config.get("controller")


def warm_up(specs, compile_ahead_on=True):
    """Run each kind of closed-loop trial among ``specs`` for :data:`WARM_UP_S` in this process.

    Every Numba kernel such a trial calls is compiled here once (or loaded from the cache), so
    that the workers forked from this process afterwards (:data:`WORKER_START_METHOD`) have them
    in memory, and workers started otherwise load them from the cache instead of compiling the
    same kernels side by side. The warm-up's results are discarded (nothing is written). Only
    the runners of :data:`CLOSED_LOOP_RUNNERS` are warmed up; a trial's kind is its runner, path
    and controller (:func:`_warm_up_key`). A warm-up that raises (a setting that needs a longer
    run than :data:`WARM_UP_S`, or a trial that will fail anyway) is passed over: it only saves
    time, and the trial itself runs, and reports its own errors, on a worker as before.

    With ``compile_ahead_on`` (default) and two cores, a helper process compiles each kind's vision
    and controller kernels into Numba's cache meanwhile (:mod:`models.loop.compile_ahead`): the
    first warm-up trial compiles the rig's kernels here while the helper compiles the rest, and
    the next trials, run once the helper is done, load them from the cache.

    Returns
    -------
    int
        Warm-up trials that ran to their end.
    """
    kinds = {}
    for spec in specs:
        if spec.runner in CLOSED_LOOP_RUNNERS.values():
            kinds.setdefault(_warm_up_key(spec), spec)
    helper = compile_ahead.start(kinds.values()) if compile_ahead_on else None
    done = 0
    try:
        for number, spec in enumerate(kinds.values()):
            if number == 1 and helper is not None:
                # the first trial compiled the rig's kernels here; the rest are the helper's
                helper.wait()
            config = dict(spec.params["config"], duration_s=WARM_UP_S)
            try:
                _resolve(spec.runner)(dict(spec.params, config=config, window_s=WARM_UP_S / 2))
            except Exception:  # noqa: BLE001  (see the docstring: the trial reports it on its worker)
                continue
            done += 1
    finally:
        if helper is not None:
            helper.stop()
    return done


class SweepSession:
    """One Dask cluster (or one client of an existing scheduler) for the sweeps of one command.

    The local cluster starts at the first sweep that has trials to run, after :func:`warm_up` of
    that sweep's trials (its workers fork from this process with those kernels in memory), and
    stays until :meth:`close` (or the end of a ``with`` block): the next sweeps pay neither the
    cluster's start nor a warm-up (0.5-2 s each on 2 cores). A session never started costs nothing.

    Parameters
    ----------
    workers : int, optional
        Worker processes of the local cluster; default one per core.
    scheduler : str, optional
        Address of an existing Dask scheduler; ``workers`` is then ignored.
    """

    def __init__(self, workers=None, scheduler=None):
        if workers is not None and int(workers) < 0:
            raise TrialError(f"SweepSession.workers: must be >= 0 (got {workers})")
        self.workers, self.scheduler = workers, scheduler
        self._cluster = self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def client(self, missing):
        """The session's client, starting the cluster (after warming up ``missing``) at the first call."""
        if self._client is not None:
            return self._client
        import dask
        from dask.distributed import Client, LocalCluster

        if self.scheduler is not None:
            self._client = Client(self.scheduler)
        else:
            n_workers = int(self.workers) if self.workers else (os.cpu_count() or 1)
            warm_up(missing)  # before the workers start: they fork from here with the kernels in memory
            # (the setting stays for the cluster's life: a worker restarted after a crash forks too)
            with dask.config.set({"distributed.worker.multiprocessing-method": WORKER_START_METHOD}):
                # dashboard on a free port (":0"): several sweeps on one machine do not collide on 8787
                self._cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                             dashboard_address=":0", silence_logs=40)
            self._client = Client(self._cluster)
        self._client.register_plugin(_ImportBrianOnWorkers(), name="neurodrone-import-brian")
        return self._client

    def parallel_trials(self):
        """How many trials run at once: the workers of the running cluster, else of the settings (>= 1)."""
        if self._client is not None:
            return max(1, len(self._client.scheduler_info().get("workers", {})))
        if self.scheduler is None and self.workers == 0:
            return 1
        return int(self.workers) if self.workers else (os.cpu_count() or 1)

    def close(self):
        """Close the client and the local cluster (if any); the session can start again afterwards."""
        client, cluster, self._client, self._cluster = self._client, self._cluster, None, None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()


def _run_on_client(client, missing, out_dir, finished):
    from dask.distributed import KilledWorker, as_completed

    spec_of = {}
    submissions = {}

    def submit(spec):
        submissions[spec.key] = submissions.get(spec.key, 0) + 1
        attempt = submissions[spec.key]
        future = client.submit(execute_trial, spec.to_dict(), out_dir, pure=False,
                               key=f"trial-{spec.key}" if attempt == 1 else f"trial-{spec.key}-{attempt}")
        spec_of[future.key] = spec
        return future

    pending = as_completed([submit(spec) for spec in missing])
    for future in pending:
        try:
            result = future.result()
        except KilledWorker as error:
            # the trial's worker process died under it (killed, out of memory, crashed)
            spec = spec_of[future.key]
            if submissions[spec.key] >= TRIAL_SUBMISSIONS:
                raise TrialError(f"trial {spec.label or spec.key} ({spec.experiment}/{spec.key}): its worker "
                                 f"process died under it in {submissions[spec.key]} submissions ({error})") from None
            pending.add(submit(spec))
            continue
        finished(result)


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
