"""``python -m models.hough``: CSV output, plots, both estimators, bad input, atomic writes."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from horizon_events import constant_speed, rotating_horizon_events
from models.vision import hough_file as hough
from plant.angles import full_difference
from plant.event_io import write_events

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """60 ms of a horizon turning at 600 °/s from 20°, with its true angle, as .npz."""
    events, t_us, angle = rotating_horizon_events(constant_speed(600.0, 20.0), 0.06, seed=7)
    path = tmp_path_factory.mktemp("cli") / "disk.npz"
    write_events(path, events, 240, 180, angle_t_us=t_us, angle_deg=angle)
    return path, t_us, angle


def _one_error_line(captured):
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def test_cpu_writes_a_1khz_csv_that_follows_the_true_angle(recording, tmp_path, capsys):
    path, t_true, angle_true = recording
    out, plot = tmp_path / "angles.csv", tmp_path / "angles.png"
    assert hough.main([str(path), "--estimator", "cpu", "--out", str(out), "--plot", str(plot)]) == 0
    assert out.read_text().splitlines()[0] == "t_us,angle_deg"
    t_us, angle = hough.read_angles_csv(out)
    assert np.all(np.diff(t_us) == 1000)
    settled = t_us >= 25_000
    truth = np.interp(t_us - 1500, t_true, np.unwrap(angle_true, period=360.0))
    # the full angle, within 0.5° once the 1.5 ms window lag is removed (CSV keeps 4 decimals)
    assert np.max(np.abs(full_difference(angle[settled], truth[settled]))) < 0.5
    assert np.all((angle[np.isfinite(angle)] > -180) & (angle[np.isfinite(angle)] <= 180))
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "with an estimate (cpu)" in capsys.readouterr().out


def test_snn_writes_the_networks_1khz_series(recording, tmp_path, monkeypatch):
    """The CLI hands the recording's chunks to models.vision.hough_stream.stream_angles_snn and writes its 1 kHz output."""
    from models.vision import hough_stream

    path, _, _ = recording
    seen = {}

    def fake_stream_angles_snn(open_chunks, width, height, params=None, engine="brian2", progress=None):
        seen["n"], seen["size"] = sum(len(chunk) for chunk in open_chunks()), (width, height)
        t_1khz = np.arange(1000, 61_000, 1000)
        return np.arange(50, 60_000, 50), np.zeros(1199), t_1khz, np.linspace(-89.5, 89.5, len(t_1khz))

    monkeypatch.setattr(hough_stream, "stream_angles_snn", fake_stream_angles_snn)
    out = tmp_path / "snn.csv"
    assert hough.main([str(path), "--estimator", "snn", "--engine", "brian2", "--out", str(out),
                       "--plot", str(tmp_path / "snn.png")]) == 0
    t_us, angle = hough.read_angles_csv(out)
    assert seen["size"] == (240, 180) and seen["n"] > 1000
    np.testing.assert_array_equal(t_us, np.arange(1000, 61_000, 1000))
    np.testing.assert_allclose(angle, np.linspace(-89.5, 89.5, 60), atol=1e-4)


@pytest.mark.parametrize("make_args, expected", [
    (lambda d, rec: [str(d / "missing.aedat4"), "--estimator", "cpu", "--out", str(d / "a.csv")], "no such file"),
    (lambda d, rec: [str(d / "events.mp4"), "--estimator", "cpu", "--out", str(d / "a.csv")], "extension"),
    (lambda d, rec: [str(rec), "--estimator", "gpu", "--out", str(d / "a.csv")], "invalid choice"),
    (lambda d, rec: [str(rec), "--estimator", "cpu"], "--out"),
    (lambda d, rec: [str(rec), "--estimator", "cpu", "--out", str(d / "nowhere" / "a.csv")], "does not exist"),
    (lambda d, rec: [str(rec), "--estimator", "cpu", "--out", str(d)], "is a folder"),
    (lambda d, rec: [str(rec), "--estimator", "cpu", "--out", str(d / "a.csv"), "--width", "0"], "--width"),
])
def test_bad_input_is_one_error_line_and_exit_code_2(recording, tmp_path, capsys, make_args, expected):
    (tmp_path / "events.mp4").write_bytes(b"not events")
    with pytest.raises(SystemExit) as stopped:
        code = hough.main(make_args(tmp_path, recording[0]))
        raise SystemExit(code)
    assert stopped.value.code == 2
    assert expected in _one_error_line(capsys.readouterr())
    assert not (tmp_path / "a.csv").exists()


def test_a_truncated_file_is_an_error_line(tmp_path, capsys):
    bad = tmp_path / "cut.aedat4"
    bad.write_bytes(b"#!AER-DAT4.0\r\n\x00\x01")
    assert hough.main([str(bad), "--estimator", "cpu", "--out", str(tmp_path / "a.csv")]) == 2
    assert str(bad) in _one_error_line(capsys.readouterr())


def test_a_failed_write_keeps_the_old_csv(recording, tmp_path, monkeypatch):
    out = tmp_path / "angles.csv"
    out.write_text("t_us,angle_deg\n1000,1.0\n")

    def failing_replace(source, target):
        raise OSError("disk full")

    import neurodrone_common.atomic

    monkeypatch.setattr(neurodrone_common.atomic.os, "replace", failing_replace)  # the one rename of the writers
    assert hough.main([str(recording[0]), "--estimator", "cpu", "--out", str(out)]) == 2
    assert out.read_text() == "t_us,angle_deg\n1000,1.0\n"
    assert [p.name for p in tmp_path.iterdir()] == ["angles.csv"]  # no temporary file left behind


def test_module_runs_from_the_command_line(tmp_path):
    result = subprocess.run([sys.executable, "-m", "models.hough", str(tmp_path / "none.npz"), "--estimator", "cpu",
                             "--out", str(tmp_path / "a.csv")], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().startswith("error: ") and len(result.stderr.strip().splitlines()) == 1


def test_snn_evidence_cleanup_raw_20khz_on_the_compiled_kernel(tmp_path, capsys):
    """--cleanup evidence --rate 20khz --engine fast: one row per 50 µs step, following the disk."""
    from plant.angles import axial_difference
    from plant.camera import record_spinning_disk

    events, t_true, angle_true = record_spinning_disk(600.0, 0.06, seed=5)
    path = tmp_path / "disk.npz"
    write_events(path, events, 240, 180, angle_t_us=t_true, angle_deg=angle_true)
    out = tmp_path / "raw.csv"
    assert hough.main([str(path), "--estimator", "snn", "--out", str(out), "--cleanup", "evidence",
                       "--rate", "20khz", "--engine", "fast"]) == 0
    t_us, angle = hough.read_angles_csv(out)
    assert np.all(np.diff(t_us) == 50)
    settled = (t_us >= 10_000) & np.isfinite(angle)
    assert settled.sum() > 800
    truth = np.interp(t_us[settled], t_true, np.unwrap(angle_true, period=360.0))
    # the evidence rule's raw read-out (2° bins, lag included): 0.79° measured here, 0.95° at
    # 600 °/s in models.experiments.vision_accuracy's sweep; the ruler's raw read-out gives 4.3° here
    assert np.mean(np.abs(axial_difference(angle[settled], truth))) < 1.5
    assert "20 kHz" in capsys.readouterr().out


def test_cpu_refuses_the_20khz_rate(recording, tmp_path, capsys):
    path, _, _ = recording
    code = hough.main([str(path), "--estimator", "cpu", "--out", str(tmp_path / "a.csv"), "--rate", "20khz"])
    assert code == 2 and "1 kHz only" in _one_error_line(capsys.readouterr())
