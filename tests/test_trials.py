"""Sweeps (models.loop.trials): keys, atomic results, resume after a kill, determinism, Dask.

The sweep tests run trials of the stand-in loop (``closed_loop_standins.standin_trial``: the
oracle vision on the linear drone, about 0.1 s each plus a chosen sleep), so that killing and
resuming a sweep takes seconds; one test runs the real closed-loop runner where the rig is
installed.
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.sweeps import run_sweep
from models.loop.trials import TrialError, TrialSpec, closed_loop_spec, execute_trial, load_result, result_path

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent


def _standin_specs(n, log=None, sleep_s=0.0, duration_s=0.2):
    specs = []
    for seed in range(n):
        config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=100.0 + 50.0 * seed), duration_s=duration_s,
                                  seed=seed)
        params = {"config": config.to_dict(), "sleep_s": sleep_s}
        if log is not None:
            params["log"] = str(log)
        specs.append(TrialSpec(experiment="standin", runner="closed_loop_standins:standin_trial", params=params,
                               sim_seconds=duration_s, label=f"seed {seed}"))
    return specs


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _sweep_script(tmp_path, specs, body, name="sweep.py"):
    """Write ``specs`` to tmp_path/specs.json and a script that loads them as ``specs`` and then
    runs ``body`` (its lines indented under the script's ``if __name__ == "__main__":``); return
    the script's path. ``json``, ``sys``, ``SweepSession``, ``run_sweep`` and ``TrialSpec`` are
    imported for the body."""
    spec_file = tmp_path / "specs.json"
    spec_file.write_text(json.dumps([s.to_dict() for s in specs]))
    script = tmp_path / name
    script.write_text(textwrap.dedent(f"""
        import json, sys
        from models.loop.sweeps import SweepSession, run_sweep
        from models.loop.trials import TrialSpec
        if __name__ == "__main__":  # Dask's worker processes import this file again
            specs = [TrialSpec(**d) for d in json.load(open({str(spec_file)!r}))]
    """) + textwrap.indent(textwrap.dedent(body).strip("\n") + "\n", "    "))
    return script


def test_key_depends_on_what_the_trial_computes_only():
    spec = _standin_specs(1)[0]
    relabelled = TrialSpec(spec.experiment, spec.runner, spec.params, spec.sim_seconds, label="another label")
    assert relabelled.key == spec.key and len(spec.key) == 16
    changed = dict(spec.params, sleep_s=0.5)
    assert TrialSpec(spec.experiment, spec.runner, changed, spec.sim_seconds).key != spec.key
    with pytest.raises(TrialError, match="experiment"):
        TrialSpec("../escape", spec.runner, spec.params)
    with pytest.raises(TrialError, match="runner"):
        TrialSpec("ok", "no_colon", {})
    with pytest.raises(TrialError, match="JSON"):
        TrialSpec("ok", "a:b", {"x": object()})


def test_results_are_written_whole_and_unreadable_ones_count_as_missing(tmp_path):
    specs = _standin_specs(2)
    results = run_sweep(specs, tmp_path, workers=0, progress=False)
    assert [r["key"] for r in results] == [s.key for s in specs]
    for spec in specs:
        path = result_path(tmp_path, spec)
        assert load_result(tmp_path, spec)["summary"] == json.loads(path.read_text())["summary"]
        assert path.with_suffix(".npz").exists()
    assert not list(tmp_path.rglob("*.tmp"))  # nothing half-written left behind
    # a truncated file (a crash of something else) is not a result: the trial runs again
    broken = result_path(tmp_path, specs[0])
    broken.write_text(broken.read_text()[:20])
    assert load_result(tmp_path, specs[0]) is None
    again = run_sweep(specs, tmp_path, workers=0, progress=False)
    assert again[0]["summary"] == results[0]["summary"]


def test_progress_bar_counts_trials_and_simulated_seconds(tmp_path, capsys):
    specs = _standin_specs(3, duration_s=0.1)
    run_sweep(specs, tmp_path, workers=0, progress=True, description="sweep")
    err = capsys.readouterr().err
    assert "trials 3/3" in err and "0.3/0.3 sim s" in err


def test_a_sweep_killed_halfway_resumes_running_only_what_is_missing(tmp_path):
    """Start a sweep of 4 trials on a Dask local cluster in a subprocess, kill its whole process
    group as soon as the first result file appears, start it again: the trials that had finished
    are not run again and their files are untouched; every other trial runs once more; in the
    end every result exists and equals an uninterrupted run's."""
    log = tmp_path / "runs.log"
    out = tmp_path / "sweep"
    specs = _standin_specs(4, log=log, sleep_s=0.5)
    script = _sweep_script(tmp_path, specs, f"""
        run_sweep(specs, {str(out)!r}, workers=1, progress=False)
    """)
    proc = subprocess.Popen([sys.executable, str(script)], env=_env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not list(out.glob("standin/*.json")):
            assert proc.poll() is None, "the sweep ended before writing a result"
            time.sleep(0.05)
        assert list(out.glob("standin/*.json")), "no result within 120 s"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its Dask scheduler and workers
        proc.wait(timeout=30)
    time.sleep(0.5)
    finished = {s.key: result_path(out, s).read_bytes() for s in specs if load_result(out, s) is not None}
    mtimes = {key: result_path(out, s).stat().st_mtime_ns for s in specs for key in [s.key] if key in finished}
    assert 1 <= len(finished) < len(specs)
    started_before = [json.loads(line) for line in log.read_text().splitlines()]

    results = run_sweep(specs, out, workers=0, progress=False)

    runs = [json.loads(line) for line in log.read_text().splitlines()][len(started_before):]
    rerun_seeds = sorted(r["start"] for r in runs if "start" in r)
    missing_seeds = sorted(s.params["config"]["seed"] for s in specs if s.key not in finished)
    assert rerun_seeds == missing_seeds  # only what was missing ran, each once
    for spec in specs:
        if spec.key in finished:
            assert result_path(out, spec).read_bytes() == finished[spec.key]
            assert result_path(out, spec).stat().st_mtime_ns == mtimes[spec.key]
    assert all(r is not None for r in results)
    fresh = run_sweep(_standin_specs(4), tmp_path / "fresh", workers=0, progress=False)  # no sleep, no log
    assert [r["summary"] for r in results] == [r["summary"] for r in fresh]


def test_the_same_seed_gives_the_same_results_twice(tmp_path):
    specs = _standin_specs(2)
    first = run_sweep(specs, tmp_path / "a", workers=0, progress=False)
    second = run_sweep(specs, tmp_path / "b", workers=0, progress=False)
    assert [r["summary"] for r in first] == [r["summary"] for r in second]
    for spec in specs:
        a = np.load(result_path(tmp_path / "a", spec).with_suffix(".npz"))
        b = np.load(result_path(tmp_path / "b", spec).with_suffix(".npz"))
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name])
    assert first[0]["summary"] != first[1]["summary"]


@pytest.mark.skipif(importlib.util.find_spec("plant.camera") is None or importlib.util.find_spec("models.vision.hough_cpu") is None,
                    reason="the rig or the CPU vision is not installed")
def test_closed_loop_runner_is_deterministic_on_the_real_rig(tmp_path):
    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=300.0, spin_up_s=0.1), duration_s=0.1, seed=3)
    spec = closed_loop_spec("tracking", config, window_s=0.04)
    one = execute_trial(spec.to_dict(), str(tmp_path / "one"))
    two = execute_trial(spec.to_dict(), str(tmp_path / "two"))
    strip = lambda s: {k: v for k, v in s.items() if k != "wall_s"}  # noqa: E731  (wall time differs)
    assert strip(one["summary"]) == strip(two["summary"])
    assert one["summary"]["tracking"]["modulo_deg"] == 360.0
    assert one["summary"]["n_events"] > 0


def test_the_fast_runner_chooses_its_engine_by_argument_not_by_replacing_a_function(monkeypatch):
    """The compiled runner hands its parts builder to the trial; nothing of models.loop.closed_loop is
    replaced while it runs (a replaced function would leak into other trials of a threaded worker)."""
    import models.loop.closed_loop as closed_loop
    import models.engine.fast_vision as fast_vision
    import models.loop.trials as trials

    original = closed_loop.run_closed_loop
    seen = {}

    def spy(params, build_parts=None):
        seen["builder"] = build_parts
        seen["run_closed_loop"] = closed_loop.run_closed_loop
        return {}, {}

    monkeypatch.setattr(trials, "closed_loop_trial", spy)
    fast_vision.closed_loop_trial({"config": {}})
    assert seen["builder"] is fast_vision.build_fast_parts
    assert seen["run_closed_loop"] is original


def test_the_warm_up_runs_each_kind_of_closed_loop_trial_once_briefly(monkeypatch):
    """warm_up runs one short trial per (runner, path, controller) of the closed-loop runners, with
    the trial's own settings but WARM_UP_S long; other runners are left alone."""
    import models.loop.sweeps as sweeps
    import models.loop.trials as trials

    calls = []

    def spy(params):
        calls.append(params)
        return {}, {}

    monkeypatch.setattr(trials, "_resolve", lambda runner: spy)
    cpu = [closed_loop_spec("tracking", ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=s), duration_s=10.0),
                            window_s=5.0) for s in (100.0, 800.0)]
    snn = closed_loop_spec("tracking", ClosedLoopConfig(path="snn", duration_s=10.0), engine="fast")
    encoder = closed_loop_spec("table1", ClosedLoopConfig(path="encoder", controller="snn_pd", duration_s=10.0))
    assert sweeps.warm_up([*cpu, snn, encoder, *_standin_specs(2)], compile_ahead_on=False) == 3
    assert [c["config"]["path"] for c in calls] == ["cpu", "snn", "encoder"]
    assert all(c["config"]["duration_s"] == sweeps.WARM_UP_S and c["window_s"] == sweeps.WARM_UP_S / 2 for c in calls)
    assert calls[0]["config"]["disk"] == cpu[0].params["config"]["disk"]  # the first of its kind, as it is
    assert cpu[0].params["config"]["duration_s"] == 10.0  # the specs themselves untouched


def test_a_warm_up_that_fails_is_passed_over(monkeypatch):
    """A kind whose short run raises is not counted and does not stop the others' warm-ups."""
    import models.loop.sweeps as sweeps
    import models.loop.trials as trials

    ran = []

    def runner(params):
        if params["config"]["path"] == "cpu":
            raise ValueError("needs a longer run")
        ran.append(params["config"]["path"])
        return {}, {}

    monkeypatch.setattr(trials, "_resolve", lambda name: runner)
    specs = [closed_loop_spec("tracking", ClosedLoopConfig(path=path, duration_s=10.0)) for path in ("cpu", "encoder")]
    assert sweeps.warm_up(specs, compile_ahead_on=False) == 1
    assert ran == ["encoder"]


@pytest.mark.skipif(importlib.util.find_spec("plant.camera") is None or importlib.util.find_spec("models.vision.hough_cpu") is None,
                    reason="the rig or the CPU vision is not installed")
def test_the_warm_up_runs_the_real_runner_and_writes_nothing(tmp_path, monkeypatch):
    """The real closed-loop runner takes the warm-up's short settings (metrics included) and the
    warm-up leaves no file behind."""
    import models.loop.sweeps as sweeps

    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=800.0), duration_s=3.0, seed=1)
    monkeypatch.chdir(tmp_path)
    assert sweeps.warm_up([closed_loop_spec("tracking_quick", config, window_s=1.5)]) == 1
    assert not list(tmp_path.iterdir())


def test_a_session_names_a_bad_start_method_and_has_not_started():
    from models.loop.sweeps import SweepSession

    with pytest.raises(TrialError, match="start_method.*threads"):
        SweepSession(1, start_method="threads")
    assert SweepSession(1).startup_s == {"warm_up": 0.0, "cluster": 0.0}


def test_local_workers_fork_on_linux():
    import models.loop.sweeps as sweeps

    assert sweeps.WORKER_START_METHOD == ("fork" if sys.platform.startswith("linux") else "spawn")


def test_a_session_keeps_one_cluster_for_several_sweeps(tmp_path):
    """Two sweeps in one SweepSession run on the same worker process (one cluster started once);
    calls beside them (run_calls) run on two workers or more, else here; two sweeps without a
    session each start their own, and every result equals the in-process one."""
    log = tmp_path / "runs.log"
    specs = _standin_specs(4, log=log)
    script = _sweep_script(tmp_path, specs, f"""
        assert SweepSession(workers=0).run_calls([(divmod, (7, 2))]) == [(3, 1)]  # not started: here
        with SweepSession(workers=1) as session:
            run_sweep(specs[:2], {str(tmp_path / "a")!r}, progress=False, session=session)
            assert session.parallel_trials() == 1
            # stand-ins are not closed-loop trials: nothing to warm up, far less than the cluster's start
            assert set(session.startup_s) == {{"warm_up", "cluster"}}
            assert 0 <= session.startup_s["warm_up"] < session.startup_s["cluster"]
            run_sweep(specs[2:], {str(tmp_path / "a")!r}, progress=False, session=session)
            # calls beside the sweeps (a command's figures): with one worker, in this process
            import operator, os
            assert session.run_calls([(operator.add, (1, 2)), (os.getpid, ())]) == [3, os.getpid()]
        with SweepSession(workers=2) as pair:
            pair.client([])  # started, nothing to warm up
            # with two workers side by side on them, the results in order, an exception raised here
            answers = pair.run_calls([(operator.add, (1, 2)), (os.getpid, ()), (os.getpid, ())])
            assert answers[0] == 3 and os.getpid() not in answers[1:], answers
            try:
                pair.run_calls([(operator.truediv, (1, 0)), (operator.add, (1, 1))])
                raise SystemExit("run_calls swallowed the call's exception")
            except ZeroDivisionError:
                pass
        run_sweep(specs[:2], {str(tmp_path / "b")!r}, workers=1, progress=False)
        run_sweep(specs[2:], {str(tmp_path / "b")!r}, workers=1, progress=False)
    """, name="session.py")
    done = subprocess.run([sys.executable, str(script)], env=_env(), timeout=300, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    starts = [json.loads(line) for line in log.read_text().splitlines() if '"start"' in line]
    pids = [entry["pid"] for entry in starts]
    assert len(pids) == 8
    assert len(set(pids[:4])) == 1  # the session's two sweeps: one worker process
    assert pids[4] != pids[6] and pids[4] not in pids[:4]  # without a session: a cluster per sweep
    reference = run_sweep(specs, tmp_path / "c", workers=0, progress=False)
    for folder in ("a", "b"):
        again = run_sweep(specs, tmp_path / folder, workers=0, progress=False)  # all loaded, none run
        assert [r["summary"] for r in again] == [r["summary"] for r in reference]
