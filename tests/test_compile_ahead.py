"""The helper that compiles a sweep's vision and controller kernels ahead (models.loop.compile_ahead).

What it must do: call each kind's kernels with the very types its trials call them with (else
the trial compiles a second version and the helper saved nothing), and never be able to break a
sweep: a helper that raises, or hangs, is passed over and stopped.
"""

import sys
import time

import pytest

from models.loop import compile_ahead
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.sweeps import WARM_UP_S, warm_up
from models.loop.trials import closed_loop_spec

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or compile_ahead.usable_cores() < 2,
                                reason="the helper forks, and only where there are two cores")


#: Parts built by compile_kernels, kept to the end (Brian2 warns about network objects collected unrun).
_KEPT = []


def _spec(path, controller="pd", engine="fast"):
    config = ClosedLoopConfig(path=path, controller=controller, disk=DiskSpec(speed_deg_s=800.0), duration_s=1.0,
                              seed=2)
    return closed_loop_spec("tracking", config, engine=engine)


def _signatures(dispatcher):
    return list(dispatcher.signatures)


@pytest.fixture
def empty_cache(monkeypatch):
    """As on a fresh machine: no kernel counts as cached, so that start() starts a helper."""
    monkeypatch.setattr(compile_ahead, "_in_cache", lambda dispatcher: False)


@pytest.mark.parametrize("path, controller, names", [
    ("cpu", "pd", {"_run"}), ("snn", "pd", {"advance_kernel", "queue_events"}),
    ("encoder", "snn_pd", {"advance_controller"})])
def test_the_kernels_are_called_with_the_types_of_the_trial(path, controller, names):
    """compile_kernels compiles (or loads) each kernel of kernels_of, one version each, and a short
    trial of the same kind then adds no signature to any of them (each is loaded from the cache,
    never compiled a second time); afterwards each is found in Numba's cache. (Other tests in the
    same process may have called a kernel with other types before: only the versions this test
    adds count.)"""
    spec = _spec(path, controller)
    kernels = {kernel.py_func.__name__: kernel for kernel in compile_ahead.kernels_of(spec)}
    assert set(kernels) == names
    earlier = {name: set(_signatures(kernel)) for name, kernel in kernels.items()}
    _KEPT.append(compile_ahead.compile_kernels(spec))
    before = {name: _signatures(kernel) for name, kernel in kernels.items()}
    assert all(len(set(before[name]) - earlier[name]) <= 1 for name in kernels), before
    assert all(before[name] for name in kernels), before
    from models.loop.trials import _resolve

    config = dict(spec.params["config"], duration_s=WARM_UP_S)
    _resolve(spec.runner)(dict(spec.params, config=config, window_s=WARM_UP_S / 2))
    assert {name: _signatures(kernel) for name, kernel in kernels.items()} == before
    assert all(compile_ahead._in_cache(kernel) for kernel in kernels.values())


def test_no_helper_when_every_kernel_is_cached():
    """A warm start: the kernels are in the cache (the test above put them there), no helper."""
    specs = [_spec("cpu"), _spec("snn")]
    for spec in specs:
        _KEPT.append(compile_ahead.compile_kernels(spec))
    assert compile_ahead.start(specs) is None


def test_a_kernel_without_a_cache_counts_as_not_cached():
    from numba import njit

    @njit(cache=False)
    def plain(x):
        return x + 1

    plain(1)
    assert compile_ahead._in_cache(plain) is False


def test_a_helper_that_raises_is_passed_over(empty_cache, monkeypatch):
    """The helper's exception ends only the helper: wait() says it failed, the warm-up runs every kind."""
    def fails(spec):
        raise RuntimeError("no compiler")

    monkeypatch.setattr(compile_ahead, "compile_kernels", fails)
    helper = compile_ahead.start([_spec("cpu")])
    assert helper is not None
    assert helper.wait(60.0) is False
    assert not helper.process.is_alive()

    import models.loop.trials as trials

    ran = []
    monkeypatch.setattr(trials, "_resolve", lambda runner: lambda params: ran.append(params["config"]["path"]))
    assert warm_up([_spec("cpu"), _spec("snn")]) == 2
    assert ran == ["cpu", "snn"]


def test_a_helper_that_hangs_is_stopped_after_the_wait(empty_cache, monkeypatch):
    monkeypatch.setattr(compile_ahead, "compile_kernels", lambda spec: time.sleep(600))
    helper = compile_ahead.start([_spec("cpu")])
    started = time.perf_counter()
    assert helper.wait(0.5) is False
    assert time.perf_counter() - started < 10.0
    assert not helper.process.is_alive()


def test_the_warm_up_waits_for_the_helper_before_its_second_kind(empty_cache, monkeypatch, tmp_path):
    """The first kind's warm-up runs beside the helper; the second starts only once the helper is done."""
    import models.loop.trials as trials

    done = tmp_path / "helper-done"
    seen = []

    def slow_helper(spec):
        time.sleep(0.5)
        done.write_text("x")

    monkeypatch.setattr(compile_ahead, "compile_kernels", slow_helper)
    monkeypatch.setattr(trials, "_resolve",
                        lambda runner: lambda params: seen.append((params["config"]["path"], done.exists())))
    assert warm_up([_spec("cpu"), _spec("snn")]) == 2
    assert seen == [("cpu", False), ("snn", True)]


def test_no_helper_on_one_core(monkeypatch):
    monkeypatch.setattr(compile_ahead, "usable_cores", lambda: 1)
    assert compile_ahead.start([_spec("cpu")]) is None
    assert compile_ahead.start([]) is None
