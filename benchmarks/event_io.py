"""Speed of reading and writing event files (plant.event_io).

Rows: reading 30,000 lines of Event Camera Dataset text (the size of the shared ECD cuts; the goal
"well under a second" is the project's goal), reading/writing NPZ and HDF5 of one million events, and
reading the other formats (AEDAT4, Prophesee EVT 3.0 / EVT 2.1 / DAT, jAER AEDAT 2.0, a ROS 1 bag),
as events per second. The files are synthetic (seeded) and written to a temporary folder (the
formats without a library writer by the tests' documented writers), so the benchmark needs no
shared data.
"""

import tempfile
from pathlib import Path

import numpy as np

from benchmarks._child import REPO
from benchmarks._timing import best_of
from plant.event_io import read_events, write_events
from plant.events import make_events


def _best_time(function, repeats):
    return best_of(repeats, function)[0]


def _synthetic(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10**6, n))
    return make_events(rng.integers(0, 240, n), rng.integers(0, 180, n), t, rng.integers(0, 2, n))


def run(quick=False):
    """Measure the readers and writers; returns the benchmark rows."""
    repeats = 2 if quick else 5
    n_binary = 200_000 if quick else 1_000_000
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        text_events = _synthetic(30_000)
        text = "".join(f"{t / 1e6:.9f} {x} {y} {p}\n" for x, y, t, p in text_events.tolist())
        (folder / "events.txt").write_text(text)
        seconds = _best_time(lambda: read_events(folder / "events.txt"), repeats)
        rows.append({"name": "read ECD text, 30k lines", "value": seconds, "unit": "s", "goal": "<= 0.1",
                     "note": f"best of {repeats}; goal: well under 1 s"})
        events = _synthetic(n_binary, seed=1)
        for suffix in (".npz", ".h5"):
            path = folder / f"events{suffix}"
            write_s = _best_time(lambda: write_events(path, events, 240, 180), repeats)
            read_s = _best_time(lambda: read_events(path), repeats)
            for action, value in (("write", write_s), ("read", read_s)):
                rows.append({"name": f"{action} {suffix[1:].upper()}", "value": n_binary / value / 1e6,
                             "unit": "M events/s", "goal": ">= 10",
                             "note": f"{n_binary:,} events, best of {repeats}"
                             + (", atomic (temp file, fsync, rename)" if action == "write" else "")})
        rows.extend(_other_formats(folder, repeats, quick))
    return rows


def _other_formats(folder, repeats, quick):
    """Read speed of the formats written by a library (or the tests' writers), as M events/s."""
    import sys

    sys.path.insert(0, str(REPO / "tests"))
    import event_file_writers as writers

    n = 200_000 if quick else 1_000_000
    events = writers.sample_events(n=n, width=346, height=260, seed=2)
    cases = {
        "AEDAT4 (aedat; written by faery)": ("a.aedat4", lambda p: write_events(p, events, 346, 260)),
        "Prophesee EVT 3.0 (faery)": ("a.raw", lambda p: writers.write_evt(p, events, 346, 260, "evt3")),
        "Prophesee EVT 2.1 (NumPy here)": ("b.raw", lambda p: writers.write_evt21(p, events, 346, 260)),
        "Prophesee DAT (faery)": ("a.dat", lambda p: writers.write_dat(p, events, 346, 260)),
        "jAER AEDAT 2.0 (NumPy here)": ("a.aedat", lambda p: writers.write_aedat2(p, events[events["y"] < 180][:n],
                                                                                   chip="DAVIS346", height=260)),
    }
    rows = []
    for name, (file_name, write) in cases.items():
        path = folder / file_name
        write(path)
        count = len(read_events(path))
        seconds = _best_time(lambda: read_events(path), repeats)
        rows.append({"name": f"read {name}", "value": count / seconds / 1e6, "unit": "M events/s", "goal": ">= 10",
                     "note": f"{count:,} events, best of {repeats}"})
    try:
        n_bag = 20_000 if quick else 100_000  # rosbags' message writer is slow (one object per event)
        bag = writers.write_rosbag(folder / "a.bag", events[:n_bag], 346, 260)
        seconds = _best_time(lambda: read_events(bag), repeats)
        rows.append({"name": "read ROS 1 bag (rosbags + NumPy payload)", "value": n_bag / seconds / 1e6,
                     "unit": "M events/s", "goal": ">= 10", "note": f"{n_bag:,} events in 500-event messages, best of {repeats}"})
    except ImportError:
        pass
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['name']:<28} {row['value']:>10.4g} {row['unit']:<11} goal {row['goal']:<7} {row['note']}")
