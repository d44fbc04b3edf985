"""Sweeps: the trials whose results are missing, run in parallel on Dask, resumable.

Trials run on Dask (``dask.distributed``): a :class:`~dask.distributed.LocalCluster` of worker
processes by default (one thread each; ``workers`` of them), or an existing cluster given by its
scheduler address. ``workers=0`` runs the trials one after another in this process, without Dask.
A command that runs several sweeps keeps one cluster for all of them in a :class:`SweepSession`
(started at its first sweep that has trials to run, closed when the session ends). Before local
workers start, :func:`warm_up` runs each kind of trial briefly in this process (with a helper
compiling on the second core, :mod:`models.loop.compile_ahead`), so that the workers fork with
the kernels in memory. A trial may call for more trials when it finishes (``follow_up``: the
next speed of a path that still tracks); those run ahead of the trials not yet started, and
no more trials are handed to Dask than it has workers, so such a chain runs beside the other
trials rather than in rounds after them. A tqdm bar counts the simulated seconds of the finished trials, and
shows trials done / total. The trials themselves, their files and keys: :mod:`models.loop.trials`.
"""

import os
import sys
import time

from collections import deque

from models.loop import compile_ahead, trials
from models.loop.trials import (CLOSED_LOOP_RUNNERS, TrialError, execute_trial, folder_lock, load_result)

__all__ = ["run_sweep", "SweepSession", "warm_up", "WARM_UP_S", "WORKER_START_METHOD"]

#: Times a trial is handed to Dask when its worker process dies under it (Dask itself retries a
#: task on another worker up to ``distributed.scheduler.allowed-failures`` times, then gives up
#: with ``KilledWorker``; the sweep then submits the trial again, up to this many times in all).
#: [chosen] 3: a trial that kills its worker three times over is not a passing accident.
TRIAL_SUBMISSIONS = 3


def run_sweep(specs, out_dir, *, workers=None, scheduler=None, progress=True, description="trials", session=None,
              follow_up=None):
    """Run the trials whose results are missing; return every trial's result.

    Parameters
    ----------
    specs : sequence of TrialSpec
        Trials of the sweep (duplicates run once), run in this order where no result exists.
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
    follow_up : callable, optional
        ``follow_up(spec, result)`` returns the trials (a sequence of TrialSpec, maybe empty) that
        one finished trial calls for, such as the next speed of a path that still tracks; it is
        called once for each trial of the sweep, its result read from disk or just run. The trials
        it returns join the sweep ahead of those not yet started, so that a chain of trials that
        wait on each other runs beside the independent ones instead of after them: no more than
        one trial per worker is handed to Dask at a time, so the chain's next trial takes the next
        free worker. Which trials run depends only on their results, never on the order in which
        they finish.

    Returns
    -------
    list of dict
        The results (see :func:`execute_trial`): one per spec of ``specs``, in their order, then
        those of the follow-up trials (not among ``specs``) in the order they were called for.
    """
    specs = list(specs)
    if session is not None:
        workers, scheduler = session.workers, session.scheduler
    if workers is not None and int(workers) < 0:
        raise TrialError(f"run_sweep.workers: must be >= 0 (got {workers})")
    out_dir = str(out_dir)
    plan = _Plan(out_dir, follow_up)
    for spec in specs:
        plan.add(spec)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=plan.total_sim_s(), unit="sim s", desc=description, dynamic_ncols=True,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s "
                              "[{elapsed}<{remaining}] {postfix}")

    def show():
        if bar is not None:
            bar.total = plan.total_sim_s()
            bar.n = plan.done_sim_s()
            bar.set_postfix_str(f"trials {len(plan.results)}/{len(plan.specs)}")  # refreshes the bar

    plan.on_change = show
    show()
    try:
        if plan.waiting:
            with folder_lock(out_dir, "this sweep"):
                # a sweep that held the lock before us may have finished some of these meanwhile
                plan.take_finished()
                if plan.waiting and scheduler is None and workers == 0:
                    while plan.waiting:
                        plan.finished(execute_trial(plan.waiting.popleft().to_dict(), out_dir))
                elif plan.waiting and session is not None:
                    client = session.client(list(plan.waiting))
                    _run_on_client(client, session.parallel_trials(), plan, out_dir)
                elif plan.waiting:  # a session of its own, with no more workers than trials
                    own_workers = int(workers) if workers else min(len(plan.waiting), os.cpu_count() or 1)
                    with SweepSession(own_workers, scheduler) as own:
                        client = own.client(list(plan.waiting))
                        _run_on_client(client, own.parallel_trials(), plan, out_dir)
    finally:
        if bar is not None:
            bar.close()
    asked = {spec.key for spec in specs}
    return [plan.results[spec.key] for spec in specs] + [plan.results[key] for key in plan.specs if key not in asked]


class _Plan:
    """The trials of one sweep: all of them by key (in the order they joined), their results so
    far, and those waiting to run (follow-ups at the front)."""

    def __init__(self, out_dir, follow_up):
        self.out_dir, self.follow_up = out_dir, follow_up
        self.specs, self.results, self.waiting = {}, {}, deque()
        self.on_change = None

    def add(self, spec, front=None):
        """Let ``spec`` join (once): its result is read from disk if it exists, else it waits
        (at the end, or appended to ``front`` when given)."""
        if spec.key in self.specs:
            return
        self.specs[spec.key] = spec
        if not self._take_from_disk(spec):
            (front if front is not None else self.waiting).append(spec)

    def _take_from_disk(self, spec):
        """Whether ``spec``'s result exists on disk (then it is taken, its follow-ups added)."""
        done = load_result(self.out_dir, spec)
        if done is not None:
            self._accept(spec, done)
        return done is not None

    def _accept(self, spec, result):
        self.results[spec.key] = result
        if self.follow_up is None:
            return
        front = []
        for more in self.follow_up(spec, result):
            self.add(more, front)
        self.waiting.extendleft(reversed(front))  # ahead of the trials not yet started, in their order

    def finished(self, result):
        """A trial's result, just run."""
        self._accept(self.specs[result["key"]], result)
        if self.on_change is not None:
            self.on_change()

    def take_finished(self):
        """The waiting trials whose results exist now (another sweep wrote them) are taken."""
        waiting, self.waiting = list(self.waiting), deque()
        for spec in waiting:
            if not self._take_from_disk(spec):
                self.waiting.append(spec)
        if self.on_change is not None:
            self.on_change()

    def total_sim_s(self):
        """Simulated seconds of all the sweep's trials (s)."""
        return sum(float(spec.sim_seconds) for spec in self.specs.values())

    def done_sim_s(self):
        """Simulated seconds of the trials with a result (s)."""
        return sum(float(self.specs[key].sim_seconds) for key in self.results)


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
                trials._resolve(spec.runner)(dict(spec.params, config=config, window_s=WARM_UP_S / 2))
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
    warm_up_first : bool
        Run :func:`warm_up` before the local workers start (default); False starts them at once
        (each worker then loads or compiles the kernels itself).
    start_method : {"fork", "spawn", "forkserver"}, optional
        How local workers start; default :data:`WORKER_START_METHOD`.
    """

    def __init__(self, workers=None, scheduler=None, *, warm_up_first=True, start_method=None):
        if workers is not None and int(workers) < 0:
            raise TrialError(f"SweepSession.workers: must be >= 0 (got {workers})")
        if start_method not in (None, "fork", "spawn", "forkserver"):
            raise TrialError(f"SweepSession.start_method: must be fork, spawn or forkserver (got {start_method!r})")
        self.workers, self.scheduler = workers, scheduler
        self.warm_up_first = bool(warm_up_first)
        self.start_method = start_method or WORKER_START_METHOD
        #: Seconds the session's start took: ``warm_up`` (:func:`warm_up`) and ``cluster`` (the
        #: cluster's and the client's start); both 0 until the session starts.
        self.startup_s = {"warm_up": 0.0, "cluster": 0.0}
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
            begin = time.perf_counter()
            if self.warm_up_first:
                warm_up(missing)  # before the workers start: they fork from here with the kernels in memory
            self.startup_s["warm_up"] = time.perf_counter() - begin
            begin = time.perf_counter()
            # (the setting stays for the cluster's life: a worker restarted after a crash forks too)
            with dask.config.set({"distributed.worker.multiprocessing-method": self.start_method}):
                # dashboard on a free port (":0"): several sweeps on one machine do not collide on 8787
                self._cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                             dashboard_address=":0", silence_logs=40)
            self._client = Client(self._cluster)
            self.startup_s["cluster"] = time.perf_counter() - begin
        self._client.register_plugin(_ImportBrianOnWorkers(), name="neurodrone-import-brian")
        return self._client

    def run_calls(self, calls):
        """Run independent calls ``(function, args)`` side by side on the session's cluster where
        it is running with two workers or more (the end of a command: its figures), else one after
        another in this process (one worker would run them one after another too, after their
        transfer: 0.1-0.2 s more for the tracking sweep's two figures, measured).

        The functions and their arguments must pickle (module-level functions, plain data) and
        what they write must be where this process reads it, as for the trials. Returns their
        results in order; where one raises, its exception is raised here."""
        if self._client is None or len(calls) < 2 or self.parallel_trials() < 2:
            return [function(*args) for function, args in calls]
        return self._client.gather([self._client.submit(function, *args, pure=False) for function, args in calls])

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


def _run_on_client(client, parallel, plan, out_dir):
    """Run ``plan``'s waiting trials on ``client``, at most ``parallel`` handed to Dask at a time
    (so that follow-ups, which join at the front, take the next free worker)."""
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

    pending = as_completed()

    def fill():
        while plan.waiting and pending.count() < parallel:
            pending.add(submit(plan.waiting.popleft()))

    fill()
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
        plan.finished(result)
        fill()
