"""The tracking sweep past 1200 °/s: each path's next speed follows its last result, and the order in
which trials finish (one worker or several) changes neither the trials run nor the table."""

import random

import pytest

from models.experiments import tracking
from models.loop import sweeps


class FakeContext:
    """A context whose trials lose the line at and above a set speed per path (no Dask, no rig).

    Its sweep keeps its trials in :func:`models.loop.sweeps.run_sweep`'s own plan (follow-ups join ahead
    of the trials not yet started) and hands them out as the sweep hands them to Dask: ``parallel``
    trials are in flight at once and finish in an order drawn from ``order_seed`` (several workers
    whose trials take different times)."""

    quick = False
    seed = 0
    engine = "fast"

    def __init__(self, tmp_path, lose_at, parallel, base_losses=(), order_seed=0):
        self.out, self.lose_at, self.parallel, self.base_losses = tmp_path, lose_at, parallel, set(base_losses)
        self.order = random.Random(order_seed)
        self.ran, self.sweeps = [], 0
        self.session = sweeps.SweepSession(workers=0)  # never started: the figures are drawn in this process

    def arrays(self, spec):
        return None  # the fake trials keep no traces

    def arrays_path(self, spec):
        return self.out / "no_traces.npz"

    def _result(self, spec):
        path, speed = tracking.trial_path_speed(spec)
        self.ran.append((path, speed))
        lost = speed >= self.lose_at[path] or (path, speed) in self.base_losses
        tracking_metrics = {"rmse_deg": float(speed) / 100.0, "lost_track": lost, "shift_s": 0.0,
                            "drone_speed_deg_s": speed, "disk_speed_deg_s": speed, "modulo_deg": 180.0,
                            "window_s": 5.0}
        return {"key": spec.key, "summary": {"tracking": tracking_metrics, "latencies": {},
                                            "n_events": 0, "wall_s": 0.0, "duration_s": 10.0}}

    def sweep(self, specs, description, follow_up=None):
        self.sweeps += 1
        plan = sweeps._Plan(str(self.out / "trials"), follow_up)  # no results on disk: every trial runs
        for spec in specs:
            plan.add(spec)
        running = []
        while plan.waiting or running:
            while plan.waiting and len(running) < self.parallel:
                running.append(plan.waiting.popleft())
            spec = running.pop(self.order.randrange(len(running)))  # one of the running trials ends
            plan.finished(self._result(spec))
        return list(plan.results.values())


def _tables(tmp_path, parallel, **kwargs):
    ctx = FakeContext(tmp_path, parallel=parallel, **kwargs)
    out = tracking.run_tracking(ctx)
    return {p: {s: row["lost_track"] for s, row in out[p].items()} for p in tracking.PATHS}, ctx.ran, ctx.sweeps


@pytest.mark.parametrize("parallel, order_seed", [(2, 0), (2, 1), (3, 2), (8, 3)])
def test_any_number_of_workers_runs_the_same_trials_and_gives_the_same_table(tmp_path, parallel, order_seed):
    lose_at = {"snn": 1400, "cpu": 2000}
    one, ran_one, sweeps_one = _tables(tmp_path / "one", 1, lose_at=lose_at)
    many, ran_many, sweeps_many = _tables(tmp_path / "many", parallel, lose_at=lose_at, order_seed=order_seed)
    assert many == one
    # the base speeds, then each path one speed at a time up to its first loss and no further
    assert sorted(int(s) for s in one["snn"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400]
    assert sorted(int(s) for s in one["cpu"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400, 1600, 1800, 2000]
    assert one["snn"]["1400"] is True and one["cpu"]["2000"] is True and one["cpu"]["1800"] is False
    assert len(ran_one) == 14 + 1 + 4 and len(set(ran_one)) == len(ran_one)
    assert sorted(ran_many) == sorted(ran_one)  # no trial run ahead and thrown away, none missing
    assert sweeps_one == sweeps_many == 1  # one sweep: no rounds that wait for each other


def test_one_worker_runs_the_chain_of_faster_speeds_first(tmp_path):
    _, ran, _ = _tables(tmp_path, 1, lose_at={"snn": 1400, "cpu": 1800})
    # the 1200 °/s trials first, each next speed as soon as the one before has kept the line
    assert ran[:5] == [("snn", 1200), ("snn", 1400), ("cpu", 1200), ("cpu", 1400), ("cpu", 1600)]
    assert ran[5] == ("cpu", 1800)
    assert [speed for _, speed in ran[6:]] == sorted([s for s in tracking.BASE_SPEEDS_DEG_S if s < 1200] * 2,
                                                     reverse=True)


def test_a_loss_among_the_base_speeds_keeps_the_higher_base_speeds(tmp_path):
    # the base sweep records all seven speeds even when a path loses the line in between
    tables, _, _ = _tables(tmp_path, 4, lose_at={"snn": 1600, "cpu": 1600}, base_losses={("cpu", 1000)})
    assert tables["cpu"]["1000"] is True and tables["cpu"]["1200"] is False
    assert sorted(int(s) for s in tables["cpu"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400, 1600]


def test_a_loss_at_the_top_base_speed_runs_nothing_faster(tmp_path):
    tables, ran, _ = _tables(tmp_path, 2, lose_at={"snn": 1200, "cpu": 1400})
    assert max(int(s) for s in tables["snn"]) == 1200 and max(int(s) for s in tables["cpu"]) == 1400
    assert len(ran) == 14 + 1


def test_the_highest_speed_bounds_the_chain(tmp_path):
    tables, ran, _ = _tables(tmp_path, 8, lose_at={"snn": 10_000, "cpu": 10_000})
    assert max(int(s) for s in tables["snn"]) == tracking.MAX_SPEED_DEG_S
    assert max(speed for _, speed in ran) == tracking.MAX_SPEED_DEG_S


def test_a_row_is_scored_again_from_its_traces_only_for_another_code_version():
    """This version's summary is its own score; a result of another version is scored again with
    the metrics as they are now (here: the drone 2° behind a disk at 100 °/s, which is the plant's
    delay of 20 ms: RMSE 0 after that shift)."""
    import numpy as np

    from models.loop.trials import code_version

    t = np.arange(0.0, 10.0, 1e-3)
    arrays = {"t_s": t, "disk_encoder_deg": 100.0 * t, "drone_encoder_deg": 100.0 * t - 2.0,
              "estimate_deg": np.zeros_like(t)}

    class Traces:
        def arrays(self, spec):
            return arrays

    stored = {"rmse_deg": 999.0, "lost_track": True, "shift_s": 0.0, "drone_speed_deg_s": 100.0,
              "disk_speed_deg_s": 100.0, "modulo_deg": 360.0, "window_s": 5.0}
    summary = {"tracking": stored, "latencies": {}, "n_events": 0, "wall_s": 0.0, "duration_s": 10.0,
               "estimate_unchanged_fraction": 0.0}
    ours = tracking.tracking_row({"key": "k", "summary": summary, "code_version": code_version()}, Traces(), None)
    assert ours["rmse_deg"] == 999.0 and ours["lost_track"] is True
    older = tracking.tracking_row({"key": "k", "summary": summary, "code_version": "0" * 16}, Traces(), None)
    assert older["rmse_deg"] < 1e-6 and older["lost_track"] is False
    assert older["shift_s"] == pytest.approx(0.02, abs=1e-3)
