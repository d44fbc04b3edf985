"""Sweeps under faults (models.loop.trials): a worker process killed during a trial, two sweeps into
one folder, Ctrl-C; the finished results are always kept whole."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from models.loop.sweeps import run_sweep
from models.loop.trials import SweepLockedError, TrialSpec, folder_lock, load_result, result_path
from test_trials import _env, _standin_specs
from test_trials import _sweep_script as _script  # the shared script writer; this module's adds the body


def _sweep_script(tmp_path, specs, out, workers):
    return _script(tmp_path, specs, f"""
        try:
            results = run_sweep(specs, {str(out)!r}, workers={workers}, progress=False)
        except KeyboardInterrupt:
            sys.exit(130)
        print(json.dumps([r["key"] for r in results]))
    """)


def test_a_worker_killed_during_a_trial_is_rerun_and_the_sweep_finishes(tmp_path):
    """Trial 0's first run kills its own worker process halfway (trial 1 runs beside it). Dask is
    told to give a task up at the first death of its worker (allowed-failures 0, as after its own
    retries are spent): the sweep submits the trial again, finishes, and every result equals a run
    without faults."""
    log = tmp_path / "runs.log"
    out = tmp_path / "sweep"
    standins = _standin_specs(2, log=log)
    specs = [TrialSpec(standins[0].experiment, "closed_loop_standins:worker_killing_trial", standins[0].params,
                       standins[0].sim_seconds, standins[0].label), standins[1]]
    env = dict(_env(), DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0")
    result = subprocess.run([sys.executable, str(_sweep_script(tmp_path, specs, out, workers=2))], env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1]) == [s.key for s in specs]
    assert sorted(p.name for p in tmp_path.glob("killed_*")) == ["killed_0"]  # killed once
    runs = [json.loads(line) for line in log.read_text().splitlines()]
    assert sorted(r["end"] for r in runs if "end" in r) == [0, 1]  # each finished once (trial 0 on its rerun)
    fresh = run_sweep(_standin_specs(2), tmp_path / "fresh", workers=0, progress=False)
    assert [load_result(out, s)["summary"] for s in specs] == [r["summary"] for r in fresh]
    assert not list(out.rglob("*.tmp"))


def test_a_second_sweep_into_the_same_folder_refuses(tmp_path):
    """While a sweep runs into a folder, another one into it stops at once with an error naming
    the folder and the holder; the first one's results are whole."""
    out = tmp_path / "sweep"
    specs = _standin_specs(2, sleep_s=1.0)
    first = subprocess.Popen([sys.executable, str(_sweep_script(tmp_path, specs, out, workers=0))], env=_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out / ".lock").exists():
            time.sleep(0.05)
        time.sleep(0.3)
        with pytest.raises(SweepLockedError, match=rf"{out}: in use by another run \(pid {first.pid}, lock .*\.lock\)"):
            run_sweep(specs, out, workers=0, progress=False)
    finally:
        stdout, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr[-2000:]
    assert all(load_result(out, s) is not None for s in specs)
    # the lock went with the first sweep: the folder is free again, and nothing is left to run
    assert [r["key"] for r in run_sweep(specs, out, workers=0, progress=False)] == [s.key for s in specs]


def test_the_lock_of_a_killed_sweep_does_not_block_the_next(tmp_path):
    out = tmp_path / "sweep"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from models.loop.trials import folder_lock
        with folder_lock({str(out)!r}):
            print("locked", flush=True)
            time.sleep(60)
    """)], env=_env(), stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(SweepLockedError):
        with folder_lock(out):
            pass
    holder.kill()
    holder.wait(timeout=30)
    with folder_lock(out):
        pass


def test_ctrl_c_keeps_the_finished_trials_and_leaves_no_partial_file(tmp_path):
    """SIGINT to the sweep's process group after its first result: exit 130, every result file
    whole (and each a result that load_result accepts), no temporary file; the next run does the rest."""
    out = tmp_path / "sweep"
    specs = _standin_specs(4, sleep_s=0.5)
    proc = subprocess.Popen([sys.executable, str(_sweep_script(tmp_path, specs, out, workers=0))], env=_env(),
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("standin/*.json")):
        assert proc.poll() is None, "the sweep ended before writing a result"
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr[-2000:]
    written = list(out.glob("standin/*.json"))
    assert 1 <= len(written) < len(specs)
    assert all(load_result(out, s) is not None for s in specs if result_path(out, s).exists())
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert all(r is not None for r in run_sweep(specs, out, workers=0, progress=False))


def test_reproduce_into_a_folder_in_use_is_one_error_line_and_exit_2(tmp_path, capsys):
    """python -m models.reproduce --out DIR while another run holds DIR: nothing runs, nothing is written."""
    from models.experiments import reproduce

    out = tmp_path / "reproduce"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from models.loop.trials import folder_lock
        with folder_lock({str(out)!r}):
            print("locked", flush=True)
            time.sleep(60)
    """)], env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert reproduce.main(["--only", "core_map", "--out", str(out), "--no-progress"]) == 2
    finally:
        holder.kill()
        holder.wait(timeout=30)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --out {out}: in use by another run (pid {holder.pid}")
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


@pytest.mark.parametrize("module, runner, argv", [
    ("models.experiments.vision_accuracy", "evaluate_speed", ["--speeds", "300", "--no-real"]),
    ("models.experiments.adaptation", "run_experiment", ["--quick"]),
])
def test_ctrl_c_in_the_other_commands_exits_130_and_writes_nothing(tmp_path, monkeypatch, capsys, module, runner, argv):
    import importlib

    command = importlib.import_module(module)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(command, runner, interrupted)
    out = tmp_path / "out"
    assert command.main([*argv, "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert list(out.iterdir()) == []
