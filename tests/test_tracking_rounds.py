"""The tracking sweep's rounds past 1200 °/s: running next speeds ahead changes no table entry."""

import pytest

from models.experiments import tracking


class FakeContext:
    """A context whose trials lose the line at and above a set speed per path (no Dask, no rig)."""

    quick = False
    seed = 0
    engine = "fast"

    def __init__(self, tmp_path, lose_at, parallel, base_losses=()):
        self.out, self.lose_at, self.parallel, self.base_losses = tmp_path, lose_at, parallel, set(base_losses)
        self.ran, self.rounds = [], 0

    def parallel_trials(self):
        return self.parallel

    def arrays(self, spec):
        return None

    def sweep(self, specs, description):
        self.rounds += 1
        results = []
        for spec in specs:
            config = spec.params["config"]
            path, speed = config["path"], int(config["disk"]["speed_deg_s"])
            self.ran.append((path, speed))
            lost = speed >= self.lose_at[path] or (path, speed) in self.base_losses
            tracking_metrics = {"rmse_deg": float(speed) / 100.0, "lost_track": lost, "shift_s": 0.0,
                                "drone_speed_deg_s": speed, "disk_speed_deg_s": speed, "modulo_deg": 180.0,
                                "window_s": 5.0}
            results.append({"key": spec.key, "summary": {"tracking": tracking_metrics, "latencies": {},
                                                        "n_events": 0, "wall_s": 0.0, "duration_s": 10.0}})
        return results


def _tables(tmp_path, parallel, **kwargs):
    ctx = FakeContext(tmp_path, parallel=parallel, **kwargs)
    out = tracking.run_tracking(ctx)
    return {p: {s: row["lost_track"] for s, row in out[p].items()} for p in tracking.PATHS}, ctx.ran, ctx.rounds


@pytest.mark.parametrize("parallel", [2, 3, 8])
def test_running_speeds_ahead_gives_the_table_of_one_speed_per_round(tmp_path, parallel):
    lose_at = {"snn": 1400, "cpu": 2000}
    one, ran_one, rounds_one = _tables(tmp_path / "one", 1, lose_at=lose_at)
    many, ran_many, rounds_many = _tables(tmp_path / "many", parallel, lose_at=lose_at)
    assert many == one
    # one speed per round: the base speeds, then each path up to its first loss and no further
    assert sorted(int(s) for s in one["snn"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400]
    assert sorted(int(s) for s in one["cpu"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400, 1600, 1800, 2000]
    assert len(ran_one) == 14 + 1 + 4
    assert set(ran_one) <= set(ran_many)  # the speeds run ahead are extra trials, never missing ones
    # the base round, (1400, 1400), then cpu alone: 1600, 1800, 2000 one per round, or two or more at once
    assert rounds_one == 5
    assert rounds_many == {2: 4, 3: 3, 8: 2}[parallel]


def test_a_loss_among_the_base_speeds_keeps_the_higher_base_speeds(tmp_path):
    # the base sweep records all seven speeds even when a path loses the line in between
    tables, _, _ = _tables(tmp_path, 4, lose_at={"snn": 1600, "cpu": 1600}, base_losses={("cpu", 1000)})
    assert tables["cpu"]["1000"] is True and tables["cpu"]["1200"] is False
    assert sorted(int(s) for s in tables["cpu"]) == list(tracking.BASE_SPEEDS_DEG_S) + [1400, 1600]


def test_the_highest_speed_bounds_the_rounds(tmp_path):
    tables, ran, _ = _tables(tmp_path, 8, lose_at={"snn": 10_000, "cpu": 10_000})
    assert max(int(s) for s in tables["snn"]) == tracking.MAX_SPEED_DEG_S
    assert max(speed for _, speed in ran) == tracking.MAX_SPEED_DEG_S
