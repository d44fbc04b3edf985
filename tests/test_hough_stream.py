"""Both estimators chunk by chunk (models.vision.hough_stream, the CLI): the whole-array outputs, row
for row; --start/--end; an interrupt leaves no file."""

import numpy as np
import pytest

from horizon_events import constant_speed, rotating_horizon_events
from models.vision import hough_file as hough, hough_stream
from plant.event_io import read_events, write_events
from plant.event_io import stream as event_stream


def chunked(events, size):
    return [events[i:i + size] for i in range(0, len(events), size)]


@pytest.fixture(scope="module")
def disk_events():
    """60 ms of a horizon turning at 600 °/s, on an absolute time base (not a multiple of 1 ms)."""
    events, t_us, angle = rotating_horizon_events(constant_speed(600.0, 20.0), 0.06, seed=7)
    events["t"] += 1_700_000_123_457
    return events, t_us + 1_700_000_123_457, angle


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("size", [1, 97, 5000, 10**6])
def test_cpu_chunks_give_the_whole_array_rows(disk_events, size, engine):
    from models.vision.hough_cpu import CpuHoughParameters, estimate_angles_cpu

    events = disk_events[0]
    params = CpuHoughParameters(engine=engine)
    reference = estimate_angles_cpu(events, 240, 180, params)
    blocks = list(hough_stream.stream_angles_cpu(chunked(events, size), 240, 180, params))
    for got, expected in zip((np.concatenate([b[k] for b in blocks]) for k in range(3)), reference):
        np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("engine", ["fast", "brian2"])
def test_snn_chunks_give_the_whole_array_outputs(disk_events, engine):
    events = disk_events[0]
    events = events[events["t"] < events["t"][0] + 15_000]
    if engine == "fast":
        from models.engine.fast_vision import estimate_angles_fast as whole
    else:
        from models.vision.hough_snn import estimate_angles_snn as whole
    reference = whole(events, 240, 180)
    got = hough_stream.stream_angles_snn(lambda: iter(chunked(events, 333)), 240, 180, engine=engine)
    for a, b in zip(got, reference):
        np.testing.assert_array_equal(a, b)


def test_cli_streams_to_the_same_csv_as_the_whole_array_path(disk_events, tmp_path, monkeypatch):
    """python -m models.hough in chunks of 1000 events writes the CSV of estimate() on all events."""
    events, t_true, angle_true = disk_events
    path = tmp_path / "disk.h5"
    write_events(path, events, 240, 180, angle_t_us=t_true, angle_deg=angle_true)
    monkeypatch.setattr(event_stream, "DEFAULT_CHUNK_EVENTS", 1000)
    for estimator, extra in (("cpu", []), ("snn", ["--engine", "fast"])):
        out, reference = tmp_path / f"{estimator}.csv", tmp_path / f"{estimator}_whole.csv"
        assert hough.main([str(path), "--estimator", estimator, "--out", str(out), *extra]) == 0
        hough.write_angles_csv(reference, *hough.estimate(events, 240, 180, estimator, engine="fast"))
        assert out.read_bytes() == reference.read_bytes()


def test_start_and_end_take_a_part_of_the_recording(disk_events, tmp_path):
    """--start 0.02 --end 0.045: the estimate of the events from 20 ms to 45 ms after the first."""
    events = disk_events[0]
    path = tmp_path / "disk.npz"
    write_events(path, events, 240, 180)
    out, reference = tmp_path / "part.csv", tmp_path / "part_whole.csv"
    assert hough.main([str(path), "--estimator", "cpu", "--out", str(out), "--start", "0.02", "--end", "0.045"]) == 0
    t0 = int(events["t"][0])
    part = read_events(path, start_us=t0 + 20_000, end_us=t0 + 45_000).events
    assert part["t"][0] >= t0 + 20_000 and part["t"][-1] < t0 + 45_000 and len(part) > 1000
    hough.write_angles_csv(reference, *hough.estimate(part, 240, 180, "cpu"))
    assert out.read_bytes() == reference.read_bytes()


@pytest.mark.parametrize("window, expected", [
    (["--start", "0.03", "--end", "0.01"], "--end 0.01 s must be after --start 0.03 s"),
    (["--start", "5"], "has no events from --start 5 s to --end its end"),
    (["--end", "-1"], "--end: must be a finite number of seconds >= 0"),
    (["--start", "nan"], "--start: must be a finite number of seconds >= 0"),
])
def test_bad_windows_are_one_error_line(disk_events, tmp_path, capsys, window, expected):
    path = tmp_path / "disk.npz"
    write_events(path, disk_events[0], 240, 180)
    with pytest.raises(SystemExit) as stopped:
        raise SystemExit(hough.main([str(path), "--estimator", "cpu", "--out", str(tmp_path / "a.csv"), *window]))
    assert stopped.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
    assert not (tmp_path / "a.csv").exists()


def test_interrupt_keeps_the_old_csv_and_leaves_no_partial_file(disk_events, tmp_path, monkeypatch, capsys):
    """Ctrl-C (KeyboardInterrupt) after some rows are written: exit 130, the old CSV intact."""
    path = tmp_path / "disk.npz"
    write_events(path, disk_events[0], 240, 180)
    out = tmp_path / "angles.csv"
    out.write_text("t_us,angle_deg\n1000,1.0\n")
    real = hough_stream.stream_angles_cpu

    def interrupted(chunks, width, height, params=None):
        for block in real(chunks, width, height, params):
            yield block
            raise KeyboardInterrupt

    monkeypatch.setattr(event_stream, "DEFAULT_CHUNK_EVENTS", 500)
    monkeypatch.setattr(hough_stream, "stream_angles_cpu", interrupted)
    assert hough.main([str(path), "--estimator", "cpu", "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert out.read_text() == "t_us,angle_deg\n1000,1.0\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["angles.csv", "disk.npz"]


def test_a_file_damaged_past_the_first_chunk_is_one_error_line_and_no_csv(disk_events, tmp_path, monkeypatch, capsys):
    """The damage is found while streaming, after rows were computed: still one line, no file."""
    events = disk_events[0].copy()
    events["x"][len(events) // 2] = 400  # outside the 240-pixel width
    path = tmp_path / "late_damage.npz"
    np.savez(path, x=events["x"], y=events["y"], t=events["t"], p=events["p"], width=240, height=180)
    monkeypatch.setattr(event_stream, "DEFAULT_CHUNK_EVENTS", 1000)
    out = tmp_path / "a.csv"
    assert hough.main([str(path), "--estimator", "cpu", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"event {len(events) // 2}: x=400 outside the sensor width 240" in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["late_damage.npz"]


def test_progress_bar_passes_the_chunks_through(disk_events):
    """Below PROGRESS_MIN_EVENTS the chunks are handed on as they are; above (or unknown) they go
    through a tqdm bar (shown on a terminal only) unchanged."""
    chunks = chunked(disk_events[0], 1000)
    progress = hough._progress_bar("disk")
    small = iter(chunks)
    assert progress(small, hough.PROGRESS_MIN_EVENTS - 1) is small
    for n_events in (hough.PROGRESS_MIN_EVENTS, None):
        passed = list(progress(iter(chunks), n_events))
        assert len(passed) == len(chunks) and all(a is b for a, b in zip(passed, chunks))
