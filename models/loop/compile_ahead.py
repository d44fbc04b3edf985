"""A sweep's vision and controller kernels compiled ahead, in a helper process, on a second core.

On an empty Numba cache a sweep's start-up is mostly compiling: its warm-up
(:func:`models.loop.sweeps.warm_up`) runs one short trial of each kind, which compiles, one after
another in one process, the rig's kernels (the camera's, the dual-copter's, the loop's counters)
and each kind's own: its vision path's (the spiking Hough network's kernel and its input queue,
or the CPU baseline's) and its spiking controller's. These own kernels take no input from the
camera, so :func:`start` forks a helper process that builds each kind's parts and calls just
them once on a tiny input (:func:`compile_kernels`), on the other core, while this process runs
the warm-up trials and compiles the rig's. Numba writes what the helper compiles into its cache
(``cache=True``); when this process reaches such a kernel afterwards it loads it from there
(milliseconds) instead of compiling it (seconds).

The helper only saves time and never changes a result: a kernel loaded from the cache is the
machine code this process would have compiled from the same source. Whatever happens to the
helper (an exception, a crash, a hang: :meth:`Helper.wait` gives up after :data:`WAIT_S` and
stops it), this process compiles whatever is not in the cache itself, as without a helper. A
helper runs only where processes can fork (Linux: it starts with everything this process has
imported, in milliseconds) and this process may use two cores or more.
"""

import multiprocessing
import os
import sys

import numpy as np

__all__ = ["WAIT_S", "Helper", "start", "compile_kernels", "kernels_of", "usable_cores"]

#: Longest wait (s) for the helper once this process needs its kernels [chosen]: 300 s, several
#: times the longest helper measured (its whole job: about 20 CPU s, 60 s wall on 2 cores shared
#: with other work). Waiting costs nothing while it works (this process would compile the same
#: kernels in as long); past this it is taken for hung and stopped.
WAIT_S = 300.0


def usable_cores():
    """Cores this process may run on (its CPU affinity where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def compile_kernels(spec):
    """Compile (or load from Numba's cache) the kernels of ``spec``'s vision path and controller.

    ``spec`` is a closed-loop :class:`models.loop.trials.TrialSpec`: its parts are built as its
    runner builds them (the compiled engines for the ``"fast"`` runner) and each compiled part
    is called once on a tiny input: the spiking vision's feed and step kernels
    (:meth:`models.engine.fast_vision.FastHoughNetwork.warm_up`), the CPU baseline's update
    (an update without events), the spiking PD's step kernel (one step). Parts without a Numba
    kernel (Brian2's networks, the NumPy estimator, the CPU PD, the encoder path) are left alone;
    nothing runs the camera, the plant or the loop: the warm-up's first trial needs their kernels
    at its start, before a helper started beside it could have them ready. Call this only in a
    process whose state does not matter (the helper).

    Returns
    -------
    models.loop.parts.LoopParts
        The parts, used: keep them until the process ends (Brian2 warns about network objects
        collected without having run).
    """
    from models.engine.fast_controller import FastPDController
    from models.engine.fast_vision import FastHoughNetwork, build_fast_parts
    from models.loop.config import ClosedLoopConfig
    from models.loop.parts import build_parts
    from models.loop.trials import CLOSED_LOOP_RUNNERS
    from models.vision.hough_cpu_compiled import CompiledCpuHoughEstimator
    from plant.events import EVENT_DTYPE

    config = ClosedLoopConfig.from_dict(spec.params["config"])
    build = build_fast_parts if spec.runner == CLOSED_LOOP_RUNNERS["fast"] else build_parts
    parts = build(config)
    snn = getattr(parts.vision, "snn", None)
    if isinstance(snn, FastHoughNetwork):
        snn.warm_up()
    estimator = getattr(parts.vision, "estimator", None)
    if isinstance(estimator, CompiledCpuHoughEstimator):
        estimator.update(np.zeros(0, dtype=EVENT_DTYPE), 0)
    controller = getattr(parts.controller, "controller", None)
    if isinstance(controller, FastPDController):
        controller.advance(1)
    return parts


def kernels_of(spec):
    """The Numba dispatchers :func:`compile_kernels` compiles for ``spec`` (a list, maybe empty)."""
    from models.loop.trials import CLOSED_LOOP_RUNNERS

    config = spec.params.get("config", {}) if isinstance(spec.params, dict) else {}
    fast = spec.runner == CLOSED_LOOP_RUNNERS["fast"]
    kernels = []
    if config.get("path") == "snn" and fast:
        from models.engine.vision_kernel import advance_kernel
        from models.vision.input_queue import queue_events

        kernels += [advance_kernel, queue_events]
    if config.get("path") == "cpu":
        from models.vision.hough_cpu_compiled import _run

        kernels.append(_run)
    if config.get("controller") == "snn_pd" and fast:
        from models.engine.controller_kernel import advance_controller

        kernels.append(advance_controller)
    return kernels


def _in_cache(dispatcher):
    """Whether Numba's cache holds a version of ``dispatcher`` compiled from its present source.

    Read from Numba's cache index (not a public interface: any error counts as "no", and a
    helper then starts as on an empty cache).
    """
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001
        return False


def _helper_main(specs):
    """The helper process: :func:`compile_kernels` of each spec in turn; exit code 1 if one failed."""
    failed = 0
    kept = []
    for spec in specs:
        try:
            kept.append(compile_kernels(spec))
        except Exception:  # noqa: BLE001  (this process compiles it then, and reports its errors)
            failed = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(failed)  # no interpreter shutdown: nothing of the parent's (atexit, locks) runs here


class Helper:
    """A started helper process (see the module docstring)."""

    def __init__(self, process):
        self.process = process

    def wait(self, timeout_s=WAIT_S):
        """Wait until the helper has finished (at most ``timeout_s``; then it is stopped).

        Returns
        -------
        bool
            Whether it finished every kernel of its specs (exit code 0).
        """
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.stop()
            return False
        return self.process.exitcode == 0

    def stop(self):
        """Stop the helper if it still runs (what it has cached stays usable)."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join()


def start(specs):
    """Fork a helper that runs :func:`compile_kernels` of each of ``specs`` (in order).

    Returns
    -------
    Helper or None
        None where no helper runs: nothing to compile (no specs, or every kernel of
        :func:`kernels_of` already in Numba's cache: a warm start, where the helper's build of
        the parts would only take CPU time), fewer than two usable cores, no ``fork`` start
        method, or the fork failed (this process then compiles everything itself, as ever).
    """
    specs = list(specs)
    if usable_cores() < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return None
    if all(_in_cache(kernel) for spec in specs for kernel in kernels_of(spec)):
        return None
    try:
        process = multiprocessing.get_context("fork").Process(target=_helper_main, args=(specs,),
                                                              name="neurodrone-compile-ahead", daemon=True)
        sys.stdout.flush()
        sys.stderr.flush()
        process.start()
    except OSError:
        return None
    return Helper(process)
