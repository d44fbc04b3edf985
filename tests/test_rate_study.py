"""The rate and spin-up study's command (python -m models.loop.rate_study): its rows and its table."""

import pytest

from models.loop.config import SNN_RATES, ClosedLoopConfig
from models.loop.rate_study import SPIN_UPS_S, main, study_rows


def test_the_rows_change_one_thing_from_the_default_spiking_path():
    rows = study_rows(speeds=(800.0,), rigs=("default",))
    default = ClosedLoopConfig(path="snn").with_(disk={"speed_deg_s": 800.0}).to_dict()
    rate_rows = [config for labels, config in rows if labels["study"] == "rate"]
    assert [config.get("snn_rate", "difference_10ms") for config in rate_rows] == list(SNN_RATES)
    assert rate_rows[SNN_RATES.index("difference_10ms")] == default
    unwrap_rows = [config for labels, config in rows if labels["study"] == "unwrap"]
    assert [config.get("snn_rate", "difference_10ms") for config in unwrap_rows] == list(SNN_RATES)
    assert all(config["snn_unwrap"] is True for config in unwrap_rows)
    for labels, config in rows:
        changed = {key for key in config if config[key] != default.get(key)} | (set(default) - set(config))
        expected = {"rate": {"snn_rate"}, "unwrap": {"snn_rate", "snn_unwrap"}}.get(labels["study"])
        if expected is not None:
            assert changed <= expected
        else:  # the spin-up rows: the disk, and the drone's start or the path
            assert changed <= {"disk", "rate0_deg_s", "path"}
    ramps = sorted(config["disk"]["spin_up_s"] for labels, config in rows
                   if labels["variant"].startswith("ramp") and labels["path"] == "cpu")
    assert ramps == sorted(SPIN_UPS_S)


def test_the_quick_command_prints_the_table(capsys):
    assert main(["--quick", "--studies", "rate", "--variants", "difference_10ms"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-3].startswith("| rig | °/s | study")
    assert out[-1].startswith("| default | 400 | rate | difference_10ms | snn |")


def test_bad_input_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--workers", "0"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_the_coaxial_check_pairs_the_two_kernels_per_seed():
    from models.loop.rate_study import GENERAL_LINE_COAXIAL, coaxial_rows

    rows = coaxial_rows(1200.0, seeds=(0, 3))
    assert [(labels["variant"], config["seed"]) for labels, config in rows] == [
        ("seed 0", 0), ("seed 0", 0), ("seed 3", 3), ("seed 3", 3)]
    coaxial, general = rows[0][1], rows[1][1]
    assert not coaxial["disturbances"]["misalignment_on"]
    assert all(general["disturbances"][key] == value for key, value in GENERAL_LINE_COAXIAL.items())


def test_the_trace_reports_the_wrapped_and_the_unwrapped_run(capsys):
    assert main(["--trace", "--quick", "--speeds", "800"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "snn_unwrap=" in line]
    assert [("snn_unwrap=False" in line, "snn_unwrap=True" in line) for line in lines] == [(True, False), (False, True)]
    assert all("'intervals'" in line and "'max_lag_deg'" in line for line in lines)
