"""Sweeps whose trials call for more trials (``run_sweep(..., follow_up=...)``): each follow-up runs
once, ahead of the trials not yet started, on one worker, on Dask's workers and when resumed."""

import json
import subprocess
import sys

from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.sweeps import run_sweep
from models.loop.trials import TrialSpec

from test_trials import _env, _sweep_script

#: The chain's trials (seeds 10, 11, 12: each calls for the next) and the independent ones (0-3).
CHAIN = (10, 11, 12)


def _spec(seed, log, sleep_s):
    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=100.0 + 10.0 * seed), duration_s=0.1, seed=seed)
    return TrialSpec(experiment="standin", runner="closed_loop_standins:standin_trial",
                     params={"config": config.to_dict(), "sleep_s": sleep_s, "log": str(log)}, sim_seconds=0.1,
                     label=f"seed {seed}")


def _specs(log, independent_sleep_s=0.0):
    return [_spec(CHAIN[0], log, 0.0)] + [_spec(seed, log, independent_sleep_s) for seed in range(4)]


def _follow_up(log):
    def follow_up(spec, result):
        seed = spec.params["config"]["seed"]
        return [_spec(seed + 1, log, 0.0)] if seed in CHAIN[:-1] else []
    return follow_up


def _starts(log):
    return [json.loads(line)["start"] for line in log.read_text().splitlines() if '"start"' in line]


def test_follow_ups_run_once_ahead_of_the_rest_and_come_back_after_the_specs(tmp_path):
    log = tmp_path / "runs.log"
    specs = _specs(log)
    results = run_sweep(specs, tmp_path / "out", workers=0, progress=False, follow_up=_follow_up(log))
    seeds = [r["spec"]["params"]["config"]["seed"] for r in results]
    assert seeds == [10, 0, 1, 2, 3, 11, 12]  # the specs in their order, then the follow-ups
    assert _starts(log) == [10, 11, 12, 0, 1, 2, 3]  # each follow-up ran next, ahead of the rest


def test_a_resumed_sweep_reads_the_chain_from_disk_and_runs_only_what_is_missing(tmp_path):
    log = tmp_path / "runs.log"
    out = tmp_path / "out"
    first = run_sweep(_specs(log), out, workers=0, progress=False, follow_up=_follow_up(log))
    (out / "standin" / f"{first[-1]['key']}.json").unlink()  # the chain's last trial lost
    asked = []

    def follow_up(spec, result):
        asked.append(spec.params["config"]["seed"])
        return _follow_up(log)(spec, result)

    again = run_sweep(_specs(log), out, workers=0, progress=False, follow_up=follow_up)
    assert _starts(log)[7:] == [12]  # only the missing trial ran again
    assert sorted(asked) == [0, 1, 2, 3, 10, 11, 12]  # every trial's result went through follow_up once
    assert [r["summary"] for r in again] == [r["summary"] for r in first]


def test_on_two_dask_workers_the_chain_takes_the_next_free_worker(tmp_path):
    """Chain trials are short, the independent ones take 0.8 s: with two workers the chain
    runs to its end on one worker while the other works through the independent trials."""
    log = tmp_path / "runs.log"
    specs = _specs(log, independent_sleep_s=0.8)
    out = tmp_path / "out"
    script = _sweep_script(tmp_path, specs, f"""
        from test_sweep_follow_up import _follow_up
        from pathlib import Path
        results = run_sweep(specs, {str(out)!r}, workers=2, progress=False, follow_up=_follow_up(Path({str(log)!r})))
        print(json.dumps([r["spec"]["params"]["config"]["seed"] for r in results]))
    """)
    done = subprocess.run([sys.executable, str(script)], env=_env(), timeout=300, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [10, 0, 1, 2, 3, 11, 12]
    starts = _starts(log)
    assert sorted(starts) == [0, 1, 2, 3, 10, 11, 12]  # each trial ran once
    # the whole chain started before the second independent trial: it never waited behind them
    assert max(starts.index(seed) for seed in CHAIN) < starts.index(1)
