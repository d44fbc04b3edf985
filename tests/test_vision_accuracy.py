"""The accuracy evaluation: scores against analytic cases, one short sweep, the command line.

The full sweeps (0–1500 °/s, both estimators, the issue's goals; the ruler clean-up and the
evidence clean-up, on the compiled kernel) are ``@pytest.mark.slow``.
"""

import json
import types

import numpy as np
import pytest

from horizon_events import constant_speed, rotating_horizon_events
from models.experiments import vision_accuracy as va
from models.experiments import vision_runs
from models.vision.principal_axis import fit_rate_deg_s, principal_axis_angles
from plant.angles import wrap_axial, wrap_full


def _ideal_record(speed_deg_s, duration_s, seed):
    return rotating_horizon_events(constant_speed(speed_deg_s, 0.0), duration_s, seed=seed, noise_rate_hz=5000)


def _fake_snn(speed, lag_us=5000, step_deg=2.0, calls=None):
    """Stand-in for the spiking network (``vision_runs._run_spiking_network``): the true axial angle,
    delayed and quantised to 2° neurons; ``calls`` (a list) collects the (rule, engine) asked for."""
    def run_spiking_network(events, width, height, cleanup_rule, engine):
        if calls is not None:
            calls.append((cleanup_rule, engine))
        t_raw = np.arange(50, int(events["t"][-1]) + 50, 50)
        raw = wrap_axial(np.round(speed * (t_raw - lag_us) * 1e-6 / step_deg) * step_deg)
        t_1khz = np.arange(1000, int(events["t"][-1]) + 1000, 1000)
        smooth = wrap_axial(speed * (t_1khz - lag_us) * 1e-6)
        return t_raw, raw, t_1khz, smooth

    return run_spiking_network


def test_scores_of_a_delayed_estimate_are_its_lag_and_no_error():
    speed = 800.0
    truth_t = np.arange(0, 200_001, 100)
    truth = wrap_full(speed * truth_t * 1e-6)
    t = np.arange(1000, 200_001, 1000)
    estimate = wrap_full(speed * (t - 2500) * 1e-6)
    scores = va.series_accuracy(t, estimate, truth_t, truth, 360, 50_000)
    # analytic: the error is ω·lag = 2.0°, the lag 2.5 ms, nothing left after removing it
    assert scores["mae_deg"] == pytest.approx(2.0, abs=1e-9)
    assert scores["lag_ms"] == pytest.approx(2.5)
    assert scores["mae_lag_corrected_deg"] == pytest.approx(0.0, abs=1e-9)
    assert scores["update_rate_hz"] == pytest.approx(1000.0)
    assert scores["fraction_with_estimate"] == 1.0
    # held between 1 ms updates it is, on average, another half period old: ω·(2.5 + 0.475) ms
    # (scored every 50 µs: the mean age of the newest estimate is 0.475 ms, less 0.2 µs for the
    # span's last grid point, which falls on an update)
    assert scores["mae_held_deg"] == pytest.approx(800.0 * 2.975e-3, abs=1e-3)


def test_axial_scores_ignore_the_side_and_count_missing_estimates():
    truth_t = np.arange(0, 100_001, 100)
    truth = wrap_full(300.0 * truth_t * 1e-6 + 100.0)
    t = np.arange(0, 100_001, 50)
    estimate = wrap_axial(300.0 * t * 1e-6 + 100.0 + 1.0)  # 1° off, axial
    estimate[: len(t) // 4] = np.nan
    scores = va.series_accuracy(t, estimate, truth_t, truth, 180)
    assert scores["mae_deg"] == pytest.approx(1.0, abs=1e-6)
    assert scores["fraction_with_estimate"] == pytest.approx(0.75, abs=1e-3)
    assert scores["update_rate_hz"] == pytest.approx(0.75 * 20_000, rel=1e-3)
    # full-angle scoring of the same axial estimate sees the 180° ambiguity
    assert va.series_accuracy(t, estimate, truth_t, truth, 360)["mae_deg"] > 40


def test_no_estimate_gives_undefined_errors():
    scores = va.series_accuracy(np.arange(0, 1000, 50), np.full(20, np.nan), [0, 1000], [0.0, 0.0], 180)
    assert scores["fraction_with_estimate"] == 0.0 and scores["update_rate_hz"] == 0.0
    assert np.isnan(scores["mae_deg"]) and np.isnan(scores["lag_ms"])


@pytest.fixture(scope="module")
def short_sweep():
    """CPU and a stand-in network on the ideal disk at 0 and 900 °/s, 0.12 s each."""
    rows = []
    for speed in (0.0, 900.0):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(vision_runs, "_run_spiking_network", _fake_snn(speed))
            rows.append(va.evaluate_speed(speed, 0.12, ("snn", "cpu"), seed=1, record=_ideal_record))
    return rows


def test_sweep_scores_the_cpu_baseline(short_sweep):
    cpu = short_sweep[1]["estimators"]["cpu"]
    # ideal events: the lag is the 3 ms window's middle, 1.5 ms (±0.25 ms); nothing left after it
    assert cpu["lag_ms"] == pytest.approx(1.5, abs=0.25)
    assert cpu["mae_deg"] == pytest.approx(900.0 * 1.5e-3, abs=0.3)
    assert cpu["mae_lag_corrected_deg"] < 0.2
    assert cpu["mae_axial_deg"] == pytest.approx(cpu["mae_deg"], abs=1e-9)  # the dark side is right
    assert cpu["update_rate_hz"] == pytest.approx(1000.0, rel=0.01) and cpu["fresh_fraction"] == 1.0


def test_sweep_scores_the_network_output(short_sweep):
    est = short_sweep[1]["estimators"]
    # the stand-in lags 5 ms; its 2° quantisation leaves 0.5° mean error (uniform in ±1°)
    assert est["snn"]["lag_ms"] == pytest.approx(5.0, abs=0.05)
    assert est["snn_raw"]["lag_ms"] == pytest.approx(5.0, abs=0.3)
    assert est["snn_raw"]["mae_lag_corrected_deg"] == pytest.approx(0.5, abs=0.05)
    assert est["snn_raw"]["update_rate_hz"] == pytest.approx(20_000, rel=0.01)


def test_a_still_disk_gives_no_cpu_estimate(short_sweep):
    cpu = short_sweep[0]["estimators"]["cpu"]
    assert cpu["fraction_with_estimate"] == 0.0 and np.isnan(cpu["mae_deg"])


def test_goals_and_report_are_rendered_from_the_rows(short_sweep):
    checks = va.goals(short_sweep)
    texts = [t for t, _ in checks]
    # at 900 °/s: the stand-in lags 5 ms (4.5°), the CPU 1.5 ms (1.35°): the "lower error" goal fails
    assert any("snn_raw error below the CPU baseline's at 900" in t for t in texts)
    assert dict(checks)[next(t for t in texts if "snn_raw error below" in t)] is False
    report = va.markdown_report({"config": {"duration_s": 0.12}, "sweep": short_sweep, "real": None})
    assert "| 900 |" in report and "## Goals" in report
    assert "ruler clean-up" in report  # the rule of a result without one is the default


def test_raw_output_is_set_beside_the_cpu_baseline(short_sweep):
    """The table for the goal "lower error than the CPU at 900 °/s and above": both errors modulo
    180° with the lag, the same numbers as the rows (exactly)."""
    comparison = va.raw_against_cpu(short_sweep)
    assert [c["speed_deg_s"] for c in comparison] == [0.0, 900.0]
    at_900 = comparison[1]
    est = short_sweep[1]["estimators"]
    assert at_900["cpu_mae_axial_deg"] == est["cpu"]["mae_axial_deg"]
    assert at_900["snn_raw_mae_deg"] == est["snn_raw"]["mae_deg"]
    assert at_900["snn_mae_deg"] == est["snn"]["mae_deg"]
    # the stand-in's 5 ms lag at 900 °/s costs 4.5°, the CPU's 1.5 ms 1.35°: not below
    assert at_900["snn_raw_mae_deg"] == pytest.approx(4.5, abs=0.6) and at_900["raw_below_cpu"] is False
    assert comparison[0]["raw_below_cpu"] is None  # a still disk: the CPU has no estimate
    report = va.markdown_report({"config": {"duration_s": 0.12, "cleanup_rule": "evidence"}, "sweep": short_sweep,
                                 "real": None})
    assert "## Raw 20 kHz read-out against the CPU baseline (evidence clean-up)" in report
    row = next(line for line in report.splitlines() if line.startswith("| 900 | 1.") or line.startswith("| 900 | 0."))
    assert row.endswith("| no |") and f"| {at_900['snn_raw_mae_deg']:.2f} |" in row


def test_command_line_passes_the_cleanup_rule_and_records_it(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(vision_runs, "_run_spiking_network", _fake_snn(900.0, calls=calls))
    out = tmp_path / "acc"
    argv = ["--speeds", "900", "--duration", "0.08", "--no-real", "--out", str(out), "--cleanup", "evidence"]
    assert va.main(argv) == 0
    assert calls == [("evidence", "fast")]
    result = json.loads((out / "accuracy.json").read_text())
    assert result["config"]["cleanup_rule"] == "evidence" and result["config"]["engine"] == "fast"
    assert result["sweep"][0]["cleanup_rule"] == "evidence"
    raw = result["sweep"][0]["estimators"]["snn_raw"]
    assert result["raw_against_cpu"][0]["snn_raw_mae_deg"] == raw["mae_deg"]
    assert "(evidence clean-up)" in (out / "accuracy.md").read_text()
    calls.clear()
    assert va.main(argv[:-2] + ["--engine", "brian2"]) == 0
    assert calls == [("ruler", "brian2")]  # the defaults: the ruler, and the engine asked for
    from models.vision.hough_snn import CLEANUP_RULES

    cleanup = next(a for a in va.build_parser()._actions if a.dest == "cleanup")
    assert tuple(cleanup.choices) == CLEANUP_RULES  # the command line offers every rule of the network
    assert json.loads((out / "accuracy.json").read_text())["config"]["cleanup_rule"] == "ruler"


def test_bad_network_options_are_refused_with_their_name():
    with pytest.raises(va.VisionAccuracyError, match=r"evaluate_speed.cleanup_rule: must be one of ruler, evidence"):
        va.evaluate_speed(900.0, 0.1, ("cpu",), cleanup_rule="votes", record=_ideal_record)
    with pytest.raises(va.VisionAccuracyError, match=r"run_estimators.engine: must be one of fast, brian2 \(got 'gp"):
        va.run_estimators(np.zeros(0), 240, 180, ("cpu",), engine="gpu")


def test_principal_axis_recovers_the_rate_of_a_turning_line():
    events, t_us, angle = rotating_horizon_events(constant_speed(-1300.0, 70.0), 0.08, seed=2)
    trace = principal_axis_angles(events, window_us=1000)
    assert np.all(np.isfinite(trace.axial_deg))
    # analytic: a line through the centre: the orientation is the true angle at the window centre
    truth = wrap_axial(70.0 - 1300.0 * trace.t_us * 1e-6)
    assert np.max(np.abs(wrap_axial(trace.axial_deg - truth))) < 0.5
    assert fit_rate_deg_s(trace.t_us, trace.unwrapped_deg) == pytest.approx(-1300.0, rel=0.005)


def test_spin_interval_finds_the_busy_part():
    quiet = rotating_horizon_events(constant_speed(20.0), 0.1, seed=3)[0]
    busy = rotating_horizon_events(constant_speed(1000.0), 0.05, seed=3)[0]
    busy["t"] += 100_000
    events = np.concatenate([quiet, busy])
    start, end = va.spin_interval(events)
    assert start == pytest.approx(100_000, abs=10_000) and end == pytest.approx(150_000, abs=10_000)


def test_command_line_writes_json_markdown_and_plot(tmp_path, capsys):
    out = tmp_path / "acc"
    assert va.main(["--speeds", "300", "--duration", "0.08", "--estimators", "cpu", "--no-real", "--out", str(out)]) == 0
    result = json.loads((out / "accuracy.json").read_text())
    cpu = result["sweep"][0]["estimators"]["cpu"]
    # the simulated camera at 300 °/s: the CPU follows it to within 0.5° once its lag is removed
    assert cpu["mae_lag_corrected_deg"] < 0.5 and 1.0 < cpu["lag_ms"] < 5.0
    assert "| 300 |" in (out / "accuracy.md").read_text()
    assert (out / "accuracy.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, expected", [(["--speeds", "fast"], "--speeds"), (["--duration", "0.01"], "--duration"),
                                            (["--estimators", "gpu"], "--estimators"),
                                            (["--cleanup", "votes"], "--cleanup"), (["--engine", "gpu"], "--engine"),
                                            (["--data", "/nonexistent/shared/data"], "--data")])
def test_command_line_refuses_bad_options(argv, expected, tmp_path, capsys):
    try:
        code = va.main(argv + ["--no-real", "--out", str(tmp_path / "acc")])
    except SystemExit as stopped:
        code = stopped.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ") and expected in err[0]
    assert not (tmp_path / "acc").exists()


@pytest.fixture(scope="module")
def full_sweep_goals():
    """Both estimators on the simulated camera, 0–1500 °/s, 0.5 s each, the ruler clean-up on the
    compiled kernel (about 15 s)."""
    from models.brian_setup import configure_brian

    configure_brian()
    rows = [va.evaluate_speed(speed, 0.5, ("snn", "cpu")) for speed in va.SPEEDS_DEG_S]
    return va.goals(rows)


#: Goals the twin does not meet with the ruler clean-up, the default (measured 2026-12-14, see the
#: issue notes): the 20 kHz read-out scatters 3-5° about the line (several Hough angles cross the
#: threshold in one step and the clean-up picks by rank), and the 200-sample average that removes
#: the scatter lags 5-6 ms, which at >= 900 °/s costs more than the CPU baseline's whole error (its
#: lag is 1.5 ms). The evidence clean-up meets the read-out's goals (the test after these).
UNMET_GOALS = ("snn (20 kHz read-out) within 2°", "below the CPU baseline")


@pytest.mark.slow
def test_full_sweep_meets_the_goals_it_meets(full_sweep_goals):
    """The 1 kHz spiking estimate within 2° after its lag from 300 to 1200 °/s, and the rest."""
    checked = [(text, passed) for text, passed in full_sweep_goals if not any(u in text for u in UNMET_GOALS)]
    assert any("1 kHz moving average" in text for text, _ in checked)
    failed = [text for text, passed in checked if not passed]
    assert not failed, failed


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the spiking estimate is not better than the CPU baseline here (see UNMET_GOALS)")
def test_full_sweep_spiking_estimate_beats_the_cpu_baseline_at_high_speed(full_sweep_goals):
    failed = [text for text, passed in full_sweep_goals if any(u in text for u in UNMET_GOALS) and not passed]
    assert not failed, failed


@pytest.fixture(scope="module")
def evidence_sweep():
    """Both estimators, 300–1500 °/s, 0.5 s each, the evidence clean-up on the compiled kernel
    (about 30 s): {speed: estimators}."""
    from models.brian_setup import configure_brian

    configure_brian()
    rows = [va.evaluate_speed(speed, 0.5, ("snn", "cpu"), cleanup_rule="evidence") for speed in
            (300.0, 600.0, 900.0, 1200.0, 1500.0)]
    return {row["speed_deg_s"]: row["estimators"] for row in rows}


@pytest.mark.slow
@pytest.mark.parametrize("speed", [900.0, 1200.0, 1500.0])
def test_evidence_raw_output_beats_the_cpu_baseline_at_high_speed(evidence_sweep, speed):
    """The vision-accuracy goal: the raw 20 kHz estimate's MAE, lag included, below the CPU baseline's, both
    modulo 180° (strictly below; measured 0.99°, 0.99°, 1.10° against 1.31°, 1.72°, 2.13°)."""
    est = evidence_sweep[speed]
    assert est["snn_raw"]["mae_deg"] < est["cpu"]["mae_axial_deg"]
    assert est["snn_raw"]["fraction_with_estimate"] == 1.0  # an estimate at every step


@pytest.mark.slow
@pytest.mark.parametrize("speed", [300.0, 600.0, 900.0, 1200.0])
def test_evidence_raw_output_within_2_degrees(evidence_sweep, speed):
    """The vision-accuracy goal: the raw 20 kHz estimate within 2° of the truth from 300 to 1200 °/s, lag
    included (so also after it; measured 0.95–1.08°); its lag is at most 0.5 ms (measured 0.25–0.35 ms)."""
    raw = evidence_sweep[speed]["snn_raw"]
    assert raw["mae_deg"] <= 2.0
    assert raw["mae_lag_corrected_deg"] <= raw["mae_deg"] <= 2.0
    assert raw["lag_ms"] <= 0.5


def _spin_between_still_parts():
    """Still for 60 ms, 1000 °/s for 100 ms, still for 60 ms (background noise throughout)."""
    def angle_fn(t_s):
        return 30.0 + 1000.0 * np.clip(np.asarray(t_s, float) - 0.06, 0.0, 0.1)

    events, _, _ = rotating_horizon_events(angle_fn, 0.22, noise_rate_hz=2000, seed=9)
    return types.SimpleNamespace(events=events, width=240, height=180, path="spin.npz")


def test_wheel_check_measures_the_spin_and_the_still_parts():
    result = va.wheel_check(_spin_between_still_parts(), ("cpu",))
    assert result["spin_ms"][0] == pytest.approx(60, abs=10) and result["spin_ms"][1] == pytest.approx(160, abs=10)
    assert result["reference_rate_deg_s"] == pytest.approx(1000.0, rel=0.03)
    cpu = result["estimators"]["cpu"]
    assert cpu["rate_ok"] and cpu["rate_ratio"] == pytest.approx(1.0, abs=0.03) and cpu["monotonic"] > 0.95
    assert cpu["still_before_deg"] == 0.0 and cpu["still_after_deg"] < 0.5


def test_still_check_flags_a_spinning_line():
    spinning = va.still_check(_spin_between_still_parts(), ("cpu",))["estimators"]["cpu"]
    assert not spinning["no_spin"] and spinning["one_way"] > 0.9
