"""The adaptation experiment: the closed loops, the outputs of the command line, and (slow) Table I."""

import json
import math

import numpy as np
import pytest

from models.experiments import adaptation
from models.brian_setup import configure_brian
from models.control.controller_cpu import CpuPD
from models.control.controller_snn import ControllerParameters
from plant.rig import PAPER_EXTRA_MASS_KG

PARAMS = ControllerParameters()


class CpuPdAsSpikingController:
    """The CPU PD behind the spiking controller's interface: ``set_input`` computes the command,
    ``command`` returns it at the next tick, as the spiking PD answers one period later."""

    def __init__(self):
        self.pd = CpuPD(3000.0, 900.0)
        self.u = 0.0
        self.hosts = []

    def set_input(self, error_rad, rate_rad_s):
        self.u = self.pd.command(error_rad, rate_rad_s)

    def command(self, default=0.0):
        return self.u

    def add_host_operation(self, host):
        self.hosts.append(host)

    def run(self, duration_s):
        for _ in range(int(round(duration_s * 1000))):
            for host in self.hosts:
                host()

    def b_count(self):
        return None, None

    def weights(self):
        return None, None, None

    def reward_spike_times(self):
        return None, None


def test_both_trials_see_the_same_encoder_feedback():
    """The spiking trial's host loop, driving the CPU PD, gives exactly run_pd_loop's commands:
    both controllers of Table I are fed by the one EncoderFeedbackPath, the same way."""
    set_points, segment, lead_in = (20.0, -20.0), 0.4, 0.2
    reference = adaptation.run_cpu_trial(PAPER_EXTRA_MASS_KG, set_points, segment, seed=3, lead_in_s=lead_in)
    hosted = adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, set_points, segment, seed=3, lead_in_s=lead_in,
                                      controller=CpuPdAsSpikingController())
    np.testing.assert_array_equal(hosted.u, reference.u)   # tolerance: none (same arithmetic)
    np.testing.assert_array_equal(hosted.roll_deg, reference.roll_deg)
    # and the set point switches where the schedule says (0° lead-in, then +20°, then −20°)
    np.testing.assert_array_equal(hosted.set_point_deg[[0, 199, 200, 599, 600, 999]], [0, 0, 20, 20, -20, -20])


def test_cpu_pd_with_weight_leaves_about_20_degrees():
    """The paper: without adaptation the 125 g leave a steady-state error of roughly 20°."""
    trace = adaptation.run_cpu_trial(PAPER_EXTRA_MASS_KG, (20.0,), 6.0)
    offset = adaptation.steady_state_error(trace, (20.0,), 6.0)["+20"]
    assert -25.0 < offset < -15.0     # tolerance: ±5° about the paper's "roughly 20°" (the mass pulls roll down)
    free = adaptation.run_cpu_trial(0.0, (20.0,), 6.0)
    assert abs(adaptation.steady_state_error(free, (20.0,), 6.0)["+20"]) < 0.5


@pytest.fixture(scope="module")
def snn_with_weight():
    configure_brian()
    return adaptation.run_snn_trial(PAPER_EXTRA_MASS_KG, (20.0,), 8.0)


def test_adaptive_snn_removes_the_offset(snn_with_weight):
    trace = snn_with_weight
    offset = adaptation.steady_state_error(trace, (20.0,), 8.0)["+20"]
    # tolerance: the adaptation stops below its threshold sqrt(ε) = 2° of error (plus a bin)
    assert abs(offset) < PARAMS.error_threshold_deg + 0.5
    # the feed-forward term learnt is positive (the mass pulls the roll negative) and of the
    # size of the gravity torque: m g L cos(20°) / (N per unit · L) ≈ 1050 units ≈ 51 B neurons
    ff_end = (trace.b_count[-1] - PARAMS.b_zero) * PARAMS.b_gain_u
    gravity_u = PAPER_EXTRA_MASS_KG * 9.80665 * math.cos(math.radians(20.0)) / 1.1e-3
    assert ff_end == pytest.approx(gravity_u, abs=PARAMS.kp * math.radians(PARAMS.error_threshold_deg) + 2 * PARAMS.bin_u)
    # the adaptation is visible: R+ fired, FF+ -> B weights grew, and more than R- and FF- -> B
    assert len(trace.r_plus_t_s) > len(trace.r_minus_t_s)
    assert trace.w_plus[-1] > 20 and trace.w_plus[-1] + trace.w_minus[-1] > 20
    assert np.all(np.diff(trace.w_plus) >= 0) and np.all(np.diff(trace.w_minus) <= 0)


def test_snn_commands_are_output_code_values(snn_with_weight):
    u = snn_with_weight.u[1:]
    steps = (u + PARAMS.u_max) / PARAMS.bin_u
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.all(np.abs(u) <= PARAMS.u_max + 1e-9)


def test_experiment_writes_results_table_and_plots(tmp_path):
    results = adaptation.run_experiment(tmp_path, set_points_deg=(20.0, -20.0), segment_s=0.3, lead_in_s=0.1)
    data = json.loads((tmp_path / "results.json").read_text())
    assert set(data["rmse_deg"]) == {"snn_adaptive", "cpu_pd"}
    for controller in data["rmse_deg"].values():
        assert set(controller) == {"no_weight", "with_weight"}
        for cells in controller.values():
            assert set(cells) == {"+20", "-20"} and all(v > 0 for v in cells.values())
    assert data["rmse_deg"] == results["rmse_deg"]
    table = (tmp_path / "table.md").read_text()
    # the table shows the computed cells (one decimal, as the table writes them)
    for controller in data["rmse_deg"].values():
        for cells in controller.values():
            assert all(f"{v:.1f}" in table for v in cells.values())
    assert "Why cells differ" in table
    # computed behaviour: the 125 g pull the CPU PD's roll down (negative; a steady-state error of
    # about 20°, see test_cpu_pd_with_weight_leaves_about_20_degrees), so in these short segments
    # the weight holds the roll back from +20° and helps it towards −20°
    cpu = data["rmse_deg"]["cpu_pd"]
    assert cpu["with_weight"]["+20"] > cpu["no_weight"]["+20"], cpu
    assert cpu["with_weight"]["-20"] < cpu["no_weight"]["-20"], cpu
    for name in ("roll.png", "adaptation.png", "traces.npz"):
        assert (tmp_path / name).stat().st_size > 1000
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("argv, message", [
    (["--lead-in", "-1"], "lead_in_s"),
    (["--seed", "x"], "invalid int"),
    (["--protocol", "both"], "--protocol"),
])
def test_command_line_refuses_bad_input(tmp_path, capsys, argv, message):
    code = adaptation.main(["--out", str(tmp_path / "out")] + argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("error: ") and message in err[-1]


def test_command_line_refuses_a_file_as_folder(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert adaptation.main(["--out", str(target)]) == 2
    assert capsys.readouterr().err.startswith("error: --out")


@pytest.fixture
def cython_brian_target(monkeypatch):
    """Brian2 on the Cython target for one test (the NumPy target of the suite is ~6x slower on the
    spiking controller), the previous target restored afterwards."""
    import brian2 as b2

    previous = b2.prefs.codegen.target
    monkeypatch.setenv("NEURODRONE_TARGET", "cython")
    yield
    b2.prefs.codegen.target = previous


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_full_experiment_reproduces_the_papers_claims(tmp_path, cython_brian_target):
    """Table I's claims on the full 6 × 10 s schedule (10-15 minutes on the Cython target)."""
    results = adaptation.run_experiment(tmp_path)
    offset_cpu = results["steady_state_error_deg"]["cpu_pd"]["with_weight"]
    # the CPU PD keeps a steady-state error of roughly 20° (tolerance: 10°..25°, cos(roll) dependence)
    assert all(10.0 < abs(v) < 25.0 for v in offset_cpu.values())
    ratio_cpu = results["rmse_ratio_with_to_without"]["cpu_pd"]
    assert results["mean_rmse_ratio_with_to_without"]["cpu_pd"] > 1.5
    assert max(ratio_cpu.values()) > 2.0
    # the adaptive SNN keeps its RMSE with the weight within 1.3× of its RMSE without it
    ratio_snn = results["rmse_ratio_with_to_without"]["snn_adaptive"]
    assert all(r < 1.3 for r in ratio_snn.values()), ratio_snn


def test_both_commands_give_the_same_table_i(tmp_path, monkeypatch, capsys):
    """``python -m models.reproduce --only table1`` and ``python -m models.adaptation`` run the same
    trials through the same code (models.experiments.table1): the same cells, to the last bit, and
    the paper's numbers from the one copy. Shortened: 0.1 s lead-in, 0.25 s per set point."""
    from models.experiments import paper_numbers, reproduce, table1

    monkeypatch.setattr(table1, "SEGMENT_S", 0.25)
    monkeypatch.setattr(table1, "LEAD_IN_S", 0.1)
    configure_brian()
    code = reproduce.main(["--only", "table1", "--out", str(tmp_path / "reproduce"), "--workers", "0",
                           "--no-progress"])
    assert code == 0
    ours = json.loads((tmp_path / "reproduce" / "results.json").read_text())["table1"]
    direct = adaptation.run_experiment(tmp_path / "adaptation")
    assert direct["protocol"] == "continuous" and direct["segment_s"] == 0.25 and direct["lead_in_s"] == 0.1
    for (controller, condition), key in reproduce.TABLE1_KEYS.items():
        assert ours[key] == direct["rmse_deg"][controller][condition]   # tolerance: none
        assert set(ours[key]) == {"+20", "-20", "+30", "-30", "+40", "-40"}
    assert ours["table"]["steady_state_error_deg"] == direct["steady_state_error_deg"]
    assert direct["paper_rmse_deg"] is paper_numbers.PAPER_TABLE_I
    report = (tmp_path / "reproduce" / "report.md").read_text()
    cell = direct["rmse_deg"]["cpu_pd"]["with_weight"]["-40"]
    assert f"{cell:.1f} / 19.7" in report        # ours beside the paper's, CPU PD −40° with 125 g


def test_separate_protocol_is_one_fresh_run_per_set_point(tmp_path):
    """``--protocol separate``: each set point its own run from rest at 0° (no lead-in); each cell
    equals a run of that set point alone."""
    results = adaptation.run_experiment(tmp_path, set_points_deg=(20.0, -20.0), segment_s=0.3, protocol="separate")
    assert results["protocol"] == "separate" and results["lead_in_s"] == 0.0
    for mass, condition in ((0.0, "no_weight"), (PAPER_EXTRA_MASS_KG, "with_weight")):
        alone = adaptation.run_cpu_trial(mass, (-20.0,), 0.3)
        assert results["rmse_deg"]["cpu_pd"][condition]["-20"] == adaptation.segment_rmse(alone, (-20.0,), 0.3)["-20"]
    # the run to −20° starts from rest at 0°: its error at the start is the whole step
    traces = np.load(tmp_path / "traces.npz")
    roll = traces["cpu_pd__no_weight__roll_deg"]
    assert len(roll) == 600 and abs(roll[300]) < 1e-9 and abs(roll[0]) < 1e-9
    with pytest.raises(adaptation.AdaptationError, match="protocol"):
        adaptation.run_experiment(tmp_path, protocol="both")
