"""``python -m plant.camera --out``: the recording goes to the file chunk by chunk; an interrupt
leaves no file."""

import numpy as np
import pytest

from plant.camera import recording as camera
from plant.event_io import read_events


def test_out_is_written_chunk_by_chunk_with_the_one_shot_events(tmp_path, capsys):
    """0.25 s is three chunks of RECORD_CHUNK_US; the file holds record_spinning_disk's events."""
    assert camera.RECORD_CHUNK_US * 2 < 250_000
    out = tmp_path / "disk.h5"
    assert camera.main(["--speed", "900", "--duration", "0.25", "--out", str(out), "--seed", "3"]) == 0
    events, angle_t_us, angle_deg = camera.record_spinning_disk(900.0, 0.25, seed=3)
    recording = read_events(out)
    np.testing.assert_array_equal(recording.events, events)
    np.testing.assert_array_equal(recording.angle_deg, angle_deg)
    assert f"{len(events):,} events" in capsys.readouterr().out


def test_interrupt_during_recording_leaves_no_file(tmp_path, monkeypatch, capsys):
    out = tmp_path / "disk.npz"
    real = camera.spinning_disk_chunks

    def interrupted(*args, **kwargs):
        chunks, angle_t_us, angle_deg = real(*args, **kwargs)

        def generate():
            yield next(chunks)
            raise KeyboardInterrupt
        return generate(), angle_t_us, angle_deg

    monkeypatch.setattr(camera, "spinning_disk_chunks", interrupted)
    assert camera.main(["--speed", "900", "--duration", "0.25", "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["disk.aedat4", "disk.txt"])
def test_out_refuses_formats_without_the_truth(tmp_path, capsys, name):
    assert camera.main(["--speed", "900", "--duration", "0.01", "--out", str(tmp_path / name)]) == 2
    assert "extension must be one of .h5, .hdf5, .npz" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
