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
from models.loop.trials import WARM_UP_S, closed_loop_spec, warm_up

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux") or compile_ahead.usable_cores() < 2,
                                reason="the helper forks, and only where there are two cores")


def _spec(path, controller="pd", engine="fast"):
    config = ClosedLoopConfig(path=path, controller=controller, disk=DiskSpec(speed_deg_s=800.0), duration_s=1.0,
                              seed=2)
    return closed_loop_spec("tracking", config, engine=engine)


def _signatures(dispatcher):
    return list(dispatcher.signatures)


@pytest.mark.parametrize("path, controller", [("cpu", "pd"), ("snn", "pd"), ("encoder", "snn_pd")])
def test_the_kernels_are_called_with_the_types_of_the_trial(path, controller):
    """After compile_kernels, a short trial of the same kind adds no signature to any of the kernels
    it compiled (each is then loaded from the cache, never compiled a second time)."""
    from models.engine import controller_kernel, vision_kernel
    from models.vision import hough_cpu_compiled, input_queue

    spec = _spec(path, controller)
    compile_ahead.compile_kernels(spec)
    kernels = {}
    if path == "cpu":
        kernels["cpu baseline"] = hough_cpu_compiled._run
    if path == "snn":
        kernels["vision"] = vision_kernel.advance_kernel
        kernels["input queue"] = input_queue.queue_events
    if controller == "snn_pd":
        kernels["spiking PD"] = controller_kernel.advance_controller
    before = {name: _signatures(kernel) for name, kernel in kernels.items()}
    assert before and all(len(s) == 1 for s in before.values()), before
    from models.loop.trials import _resolve

    config = dict(spec.params["config"], duration_s=WARM_UP_S)
    _resolve(spec.runner)(dict(spec.params, config=config, window_s=WARM_UP_S / 2))
    assert {name: _signatures(kernel) for name, kernel in kernels.items()} == before


def test_a_helper_that_raises_is_passed_over(monkeypatch):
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


def test_a_helper_that_hangs_is_stopped_after_the_wait(monkeypatch):
    monkeypatch.setattr(compile_ahead, "compile_kernels", lambda spec: time.sleep(600))
    helper = compile_ahead.start([_spec("cpu")])
    started = time.perf_counter()
    assert helper.wait(0.5) is False
    assert time.perf_counter() - started < 10.0
    assert not helper.process.is_alive()


def test_the_warm_up_waits_for_the_helper_before_its_second_kind(monkeypatch, tmp_path):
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
