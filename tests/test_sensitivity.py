"""The sensitivity study of Fig. 5 (models.experiments.sensitivity): verdicts, registry, a quick sweep end to end."""

import json
from types import SimpleNamespace

import pytest

import models.loop.trials as trials
from models.experiments import reproduce, sensitivity
from models.loop.closed_loop import CPU_HOST_LATENCY_S, ClosedLoopConfig, ClosedLoopConfigError, build_parts
from models.experiments.sensitivity import Mechanism, SensitivityError, verdicts
from plant.disturbances import MECHANISMS as RIG_MECHANISMS
from plant.disturbances import RigDisturbances


def _table(snn, cpu, lost=()):
    """Rows from {speed: rmse} per path; ``lost``: spiking speeds marked lost."""
    return {"snn": {str(s): {"rmse_deg": r, "lost_track": s in lost} for s, r in snn.items()},
            "cpu": {str(s): {"rmse_deg": r, "lost_track": False} for s, r in cpu.items()}}


def test_verdicts_of_the_papers_pattern():
    """Spiking worse at low speed, better at high speed, both rising, tracked to 1200 °/s: all four."""
    v = verdicts(_table({100: 3.0, 400: 3.5, 1000: 4.0, 1200: 4.5, 1400: 9.0},
                        {100: 1.0, 400: 2.0, 1000: 5.0, 1200: 6.0, 1400: 8.0}))
    assert (v["a"], v["b"], v["c"], v["d"]) == (True, True, True, True)
    assert "1200 °/s: spiking 4.50° vs CPU 6.00°" in v["reasons"]["a"]


def test_verdicts_of_todays_starved_twin():
    """Spiking worse everywhere and flat, lost at 1200 °/s: (a) no, (b) yes, (c) no, (d) no."""
    v = verdicts(_table({100: 15.0, 400: 15.0, 1000: 14.0, 1200: 60.0}, {100: 0.6, 400: 0.6, 1000: 0.7, 1200: 0.7},
                        lost={1200}))
    assert v["a"] is False and v["b"] is True and v["d"] is False
    assert "lost at 1200 °/s" == v["reasons"]["d"]
    # Spearman with tied ranks averaged: spiking ranks 2.5, 2.5, 1, 4 -> ρ 0.32; CPU 1.5, 1.5, 3.5, 3.5 -> 0.89
    assert v["c"] is False
    assert v["reasons"]["c"].startswith("snn ρ = 0.32, cpu ρ = 0.89")


def test_verdicts_flat_or_falling_error_is_not_rising_and_a_lost_high_speed_is_not_below():
    v = verdicts(_table({200: 5.0, 1000: 1.0, 1200: 0.5}, {200: 1.0, 1000: 1.0, 1200: 1.0}, lost={1200}))
    assert v["c"] is False  # spiking falls, CPU flat (ρ 0)
    assert v["a"] is False  # 1200 °/s is below the CPU's but lost
    assert v["b"] is True


def test_verdicts_say_none_where_the_speeds_are_missing():
    v = verdicts(_table({600: 2.0}, {600: 1.0}))
    assert v["a"] is None and v["b"] is None and v["c"] is None and v["d"] is None
    assert v["reasons"]["a"] == "no high speed in the rows"


def test_registry_entries_are_checked_and_every_level_builds_a_config():
    names = [m.name for m in sensitivity.MECHANISMS]
    assert len(set(names)) == len(names)
    for m in sensitivity.MECHANISMS:
        assert m.source and m.default in [label for label, _ in m.levels]
    with pytest.raises(SensitivityError, match="level 'x'.*leak_rate_hz"):
        Mechanism(name="bad", description="", source="", levels=(("x", {"camera": {"leak_rate_hz": -1.0}}),),
                  default="x")
    with pytest.raises(SensitivityError, match="default"):
        Mechanism(name="bad", description="", source="", levels=(("x", {}),), default="y")


def test_all_at_defaults_combines_each_mechanisms_default_level_and_is_the_closed_loops_default():
    rows = {(name, label): (changes, paths, engine) for name, label, changes, paths, engine in sensitivity.study_rows()}
    changes, paths, engine = rows[(sensitivity.ALL_DEFAULTS, "defaults")]
    assert paths == ("snn", "cpu") and engine == "fast"
    assert changes["cpu_host_latency_s"] == pytest.approx(6.5e-3)  # the CPU baseline's measured 12 ms
    assert changes["hough"] == {"cleanup_rule": "ruler", "hough_decay_reading": "voltage", "memory_self_weight": 1.0,
                                "input_spikes": "graded"}
    assert not any(changes[switch] for switch in RIG_MECHANISMS)  # the rig's mechanisms are off by default
    # what python -m models.reproduce runs: the closed loop's defaults, the same trial as the baseline
    assert sensitivity.apply_changes(ClosedLoopConfig(), changes) == ClosedLoopConfig()
    assert sensitivity.engine_for({"hough": {"hough_decay_reading": "current"}}) == "brian2"


def test_all_on_at_nominal_switches_every_rig_mechanism_on_at_its_defaults():
    rows = {(name, label): changes for name, label, changes, _, _ in sensitivity.study_rows()}
    config = sensitivity.apply_changes(ClosedLoopConfig(), rows[(sensitivity.ALL_ON_NOMINAL, "nominal")])
    assert config.disturbances == RigDisturbances(**{switch: True for switch in RIG_MECHANISMS})
    assert config.cpu_host_latency_s == CPU_HOST_LATENCY_S


def test_every_rig_mechanism_is_an_entry_over_its_own_range():
    """off / low / nominal / high from plant.disturbances: the switch, each setting at its range's
    weak or strong end (the weak end of the distance, frequency and lever arm is the high one)."""
    entries = {m.name: m for m in sensitivity.MECHANISMS}
    rig = sensitivity.rig_mechanisms()
    assert len(rig) == len(RIG_MECHANISMS)
    for m, (switch, ranges) in zip(rig, RIG_MECHANISMS.items()):
        assert entries[m.name] is not None and [lb for lb, _ in m.levels] == ["off", "low", "nominal", "high"]
        assert m.changes("off") == {switch: False} and m.changes("nominal") == {switch: True}
        assert m.default == "off" and m.speeds_deg_s is None
        for setting, (lo, hi, _) in ranges.items():
            weak, strong = (hi, lo) if setting in sensitivity.WEAKER_WHEN_LARGER else (lo, hi)
            assert m.changes("low")[setting] == weak and m.changes("high")[setting] == strong
    vibration = entries["vibration"]
    low = RigDisturbances(**vibration.changes("low")).vibration_angle_amplitude_deg
    high = RigDisturbances(**vibration.changes("high")).vibration_angle_amplitude_deg
    assert low < RigDisturbances(vibration_on=True).vibration_angle_amplitude_deg < high
    # one entry per physical mechanism: no separate arm weight, leak or shot-noise entries beside them
    assert not {"rotating_imbalance", "background_activity", "shot_noise"} & set(entries)


def test_an_entry_with_its_own_speeds_runs_at_those_of_the_protocols():
    entry = Mechanism(name="some", description="", source="", levels=(("x", {}),), default="x",
                      speeds_deg_s=(100, 400, 1600))
    assert sensitivity.row_speeds("some", (400, 1200, 1600), mechanisms=(entry,)) == (400, 1600)
    assert sensitivity.row_speeds("vibration", sensitivity.SPEEDS_DEG_S) == sensitivity.SPEEDS_DEG_S
    assert sensitivity.row_speeds(sensitivity.ALL_ON_NOMINAL, (400, 1200)) == (400, 1200)


def test_config_overrides_at_their_default_are_left_out_and_others_reach_the_parts():
    assert ClosedLoopConfig(camera={"leak_rate_hz": 0.1}) == ClosedLoopConfig()
    config = ClosedLoopConfig(path="cpu", camera={"leak_rate_hz": 0.2}, duration_s=0.01)
    assert config.camera == (("leak_rate_hz", 0.2),)
    assert ClosedLoopConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert build_parts(config).camera.params.leak_rate_hz == 0.2
    with pytest.raises(ClosedLoopConfigError, match="hough: unknown HoughParameters settings \\['dt'\\]"):
        ClosedLoopConfig(hough={"dt": 1})


def test_cli_takes_sensitivity_only_when_named():
    assert "sensitivity" not in reproduce._parse([]).experiments
    assert reproduce._parse(["--quick", "--only", "sensitivity"]).experiments == ["sensitivity"]
    with pytest.raises(reproduce.UsageError):
        reproduce._parse(["--quick", "--only", "table1"])


def test_quick_study_runs_end_to_end_and_resumes(tmp_path, monkeypatch):
    """Two mechanisms (one on the CPU path only), the quick protocol at 400 and 1200 °/s: every row,
    the diagnostics beside it, the verdicts, the figure; a second run executes no trial."""
    entries = {m.name: m for m in sensitivity.MECHANISMS}
    registry = (entries["vibration"], entries["cpu_latency"])
    args = SimpleNamespace(quick=True, out=str(tmp_path), workers=0, scheduler=None, seed=0, engine="fast",
                           no_progress=True)
    ctx = reproduce.Context(args)
    study = sensitivity.run_sensitivity(ctx, mechanisms=registry)
    assert set(study["rows"]) == {"baseline", "vibration", "cpu_latency", "all at defaults", "all on at nominal"}
    row = study["rows"]["vibration"]["high"]["snn"]["1200"]
    assert row["events_per_step"]["p50"] >= 0 and 0 <= row["stale_fraction"] <= 1
    assert row["rmse_deg_360"] >= row["rmse_deg"] - 1e-9
    # the CPU latency acts on the CPU path only: its spiking rows are the baseline's
    assert study["rows"]["cpu_latency"]["0 ms on the host"]["snn"] == study["rows"]["baseline"]["defaults"]["snn"]
    assert study["rows"]["cpu_latency"]["6.5 ms on the host"]["cpu"] == study["rows"]["baseline"]["defaults"]["cpu"]
    # a rig mechanism's "off" level is the baseline's trial
    assert study["rows"]["vibration"]["off"] == study["rows"]["baseline"]["defaults"]
    assert set(study["verdicts"]["cpu_latency"]["6.5 ms on the host"]) >= {"a", "b", "c", "d", "reasons"}
    assert (tmp_path / "sensitivity_rmse.png").stat().st_size > 10_000
    text = sensitivity.render_sensitivity(study)
    assert "| cpu_latency | 6.5 ms on the host | 1200 | cpu |" in text and "### Verdicts" in text
    assert "| all on at nominal | nominal | 400 | snn |" in text
    holding = [label for label, v in study["verdicts"]["cpu_latency"].items() if v["b"]]
    line = next(ln for ln in text.splitlines() if ln.startswith("- **cpu_latency**"))
    assert f"(b) above it at low speed: {', '.join(holding) if holding else 'at no level'};" in line

    def no_more_trials(*_args, **_kwargs):
        raise AssertionError("a finished trial ran again")

    monkeypatch.setattr(trials, "execute_trial", no_more_trials)
    again = sensitivity.run_sensitivity(reproduce.Context(args), mechanisms=registry)
    assert json.dumps(again["rows"], sort_keys=True) == json.dumps(study["rows"], sort_keys=True)
