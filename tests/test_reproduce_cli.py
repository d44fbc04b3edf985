"""The experiments' command line (models.experiments.reproduce): input checks, outputs, resume, report.

The end-to-end test shrinks the quick demo to 0.3 s on the CPU path (monkeypatched ``QUICK`` and
``PATHS``) and runs it in this process (``--workers 0``) on the real rig and vision where they are
installed. The real
quick demo (3 s at 800 °/s, both paths) is the slow test at the end.
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from models.experiments import reproduce, tracking

ROOT = Path(__file__).resolve().parents[1]
REAL = all(importlib.util.find_spec(m) is not None for m in
           ("plant.dualcopter", "plant.camera", "models.vision.hough_cpu", "models.vision.hough_snn", "models.control.controller_cpu"))


@pytest.mark.parametrize("argv, words", [
    (["--only", "fig7"], ["--only", "fig7", "tracking"]),
    (["--only", ""], ["--only"]),
    (["--workers", "-1"], ["--workers", "-1"]),
    (["--quick", "--only", "table1"], ["--quick"]),
    (["--speed", "3"], ["unrecognized", "--speed"]),
    (["--workers", "two"], ["--workers", "two"]),
    (["--scheduler", "not an address"], ["--scheduler", "not an address"]),
])
def test_bad_input_gives_one_error_line_and_exit_code_2(argv, words, capsys):
    assert reproduce.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    for word in words:
        assert word in lines[0]
    assert "Traceback" not in captured.err and captured.out == ""


def test_bad_input_from_a_real_subprocess_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "models.reproduce", "--only", "nothing", "--out", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: --only") and "Traceback" not in proc.stderr


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert reproduce.main(["--quick", "--out", str(target)]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_only_picks_experiments_in_their_order():
    args = reproduce._parse(["--only", "latency,tracking"])
    assert args.experiments == ["tracking", "latency"]
    assert reproduce._parse([]).experiments == list(reproduce.EXPERIMENTS)
    assert reproduce._parse(["--quick"]).experiments == ["tracking"]


def test_report_puts_every_number_beside_the_papers():
    results = {
        "mode": "full",
        "tracking": {
            "cpu": {"100": {"rmse_deg": 0.9, "lost_track": False, "shift_s": 0.017, "estimate_rmse_deg": 0.3},
                    "1200": {"rmse_deg": 0.46, "lost_track": False, "shift_s": 0.024, "estimate_rmse_deg": 0.27}},
            "snn": {"100": {"rmse_deg": 3.0, "lost_track": False, "shift_s": 0.03, "estimate_rmse_deg": 1.0},
                    "1200": {"rmse_deg": 0.31, "lost_track": False, "shift_s": 0.02, "estimate_rmse_deg": 0.9,
                             "rmse_deg_360": 95.0, "slips_180": 3, "stale_fraction": 0.5,
                             "hough_active_fraction": 0.25,
                             "events_per_step": {"p10": 1.0, "p50": 4.0, "p90": 9.0,
                                                 "on_horizon": {"p10": 0.0, "p50": 2.0, "p90": 5.0}},
                             "relative_speed_deg_s": {"p10": 3.0, "p50": 16.0, "p90": 42.0}}},
        },
        "table1": {"pd/0g": {"+20": 3.97}, "snn_pd/125g": {"-40": 12.5}},
    }
    results["tracking"]["findings"] = reproduce._tracking_findings(results["tracking"])
    assert results["tracking"]["findings"]["snn_lower_error_at_deg_s"] == [1200]
    assert results["tracking"]["findings"]["snn_worse_at_low_speed"] is True
    assert results["tracking"]["findings"]["highest_tracked_deg_s"] == {"snn": 1200, "cpu": 1200}
    text = reproduce.render_report(results)
    assert "| 1200 | 0.46 | no | 24 | 0.31 | 95.00 | 3 | no | 20 |" in text  # modulo 180° and 360°, slips
    assert "| 1200 | snn | 1/4/9 | 0/2/5 | 25.00 | 50.00 | 3/16/42 |" in text  # the starvation diagnostics
    assert "| 1200 | cpu | — | — | — | — | — |" in text
    assert "4.0 / 6.9" in text  # CPU PD +20° without weight: ours / Table I's
    assert "12.5 / 16.0" in text  # adaptive SNN PD −40° with 125 g
    assert "lower than the CPU path's: 1200" in text


@pytest.fixture(scope="module")
def tiny_quick_run(tmp_path_factory):
    if not REAL:
        pytest.skip("the rig or the visions are not installed")
    out = tmp_path_factory.mktemp("reproduce")
    patch = pytest.MonkeyPatch()
    patch.setitem(reproduce.QUICK, "duration_s", 0.3)
    patch.setitem(reproduce.QUICK, "window_s", 0.1)
    # the CPU path only: the spiking one costs its first compile (a minute, cold), and its
    # coupling is tested in test_closed_loop.py; the slow test below runs both
    patch.setattr(tracking, "PATHS", ("cpu",))
    try:
        code = reproduce.main(["--quick", "--out", str(out), "--workers", "0", "--no-progress"])
        trial_files = sorted((out / "trials").rglob("*.json"))
        stamps = {p: p.stat().st_mtime_ns for p in trial_files}
        again = reproduce.main(["--quick", "--out", str(out), "--workers", "0", "--no-progress"])
    finally:
        patch.undo()
    return out, code, again, stamps


def test_quick_run_writes_results_figures_and_report(tiny_quick_run):
    out, code, _, _ = tiny_quick_run
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert results["mode"] == "quick"
    for path in ("cpu",):
        row = results["tracking"][path]["800"]
        # the CPU path tracks the disk at 800 °/s: measured 1.08° (seeded, so deterministic); the
        # bound of 3° leaves room for changes of the camera or estimator that keep the tracking,
        # and lies far below the 20° at which the line counts as lost (models.loop.metrics)
        assert row["lost_track"] is False
        assert 0.0 < row["rmse_deg"] < 3.0
    for figure in ("fig5_tracking_rmse.png", "tracking_traces.png"):
        assert (out / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "| 800 |" in report and "Fig. 5" in report
    assert not list(out.rglob("*.tmp"))
    # the demo runs on the closed loop's defaults, and says which of the rig's disturbances are on
    from plant.disturbances import MECHANISMS as RIG_MECHANISMS

    assert results["tracking"]["rig"]["mechanisms_on"] == []
    assert results["tracking"]["rig"]["mechanisms_off"] == list(RIG_MECHANISMS)
    assert results["tracking"]["rig"]["cpu_host_latency_ms"] == pytest.approx(6.5)
    assert "Rig: disturbances on: none (off: mount_imbalance_on," in report


def test_rig_of_a_trial_names_the_disturbances_switched_on():
    from models.loop.closed_loop import ClosedLoopConfig
    from models.loop.trials import closed_loop_spec

    config = ClosedLoopConfig().with_(vibration_on=True, misalignment_on=True, cpu_host_latency_s=0.0)
    rig = reproduce.rig_of(closed_loop_spec("x", config))
    assert rig["mechanisms_on"] == ["vibration_on", "misalignment_on"]
    assert "vibration_on" not in rig["mechanisms_off"] and len(rig["mechanisms_off"]) == 4
    assert rig["cpu_host_latency_ms"] == 0.0 and rig["cpu_event_latency_ms"] == pytest.approx(4.0)
    assert reproduce._rig_text(rig).startswith("Rig: disturbances on: vibration_on, misalignment_on (off: ")


def test_a_second_run_reuses_every_trial(tiny_quick_run):
    _, _, again, stamps = tiny_quick_run
    assert again == 0 and len(stamps) == 1
    for path, stamp in stamps.items():
        assert path.stat().st_mtime_ns == stamp  # nothing ran again


@pytest.mark.slow
def test_the_readme_quick_demo_runs_both_paths(tmp_path):
    """The main command of the README: 3 s at 800 °/s on both paths. Its wall time is measured by
    ``benchmarks/closed_loop.py``, not here."""
    proc = subprocess.run([sys.executable, "-m", "models.reproduce", "--quick", "--out", str(tmp_path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "tracking   800 °/s  snn: RMSE" in proc.stdout and "tracking   800 °/s  cpu: RMSE" in proc.stdout
    assert "Rig: disturbances on: none" in proc.stdout
