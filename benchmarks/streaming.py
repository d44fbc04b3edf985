"""Peak memory and throughput of ``python -m models.hough`` on a long recording, chunk by chunk.

A synthetic recording (seeded) of a straight edge turning at 360 °/s through the centre of a
346×260 sensor, 2 M events/s with 10 % uniform noise, is written chunk by chunk as HDF5 into a
temporary folder (deleted afterwards); the command line then estimates its angle with the CPU
baseline, in a child process whose peak resident memory (its own ``VmHWM``,
:func:`benchmarks._child.peak_rss_mib`) and wall time are measured. Rows: peak memory (goal: at most 1 GiB for 100 M events) and events per second.
The number of events: 100 M, 2 M with ``--quick``, or ``NEURODRONE_STREAM_EVENTS``.
"""

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._child import run_module_measured
from plant.event_io import open_writer
from plant.events import empty_events

#: Sensor of the synthetic recording (a DAVIS346), pixels.
WIDTH, HEIGHT = 346, 260
#: Event rate of the synthetic recording, events/s, and its edge's speed, deg/s.
RATE_EV_S, SPEED_DEG_S = 2_000_000, 360.0


def synthetic_chunks(n_events, seed=0, chunk_s=0.5):
    """The synthetic recording, ``chunk_s`` at a time (time-ordered EVENT_DTYPE arrays)."""
    rng = np.random.default_rng(seed)
    per_chunk = int(RATE_EV_S * chunk_s)
    made, start_us = 0, 0
    while made < n_events:
        n = min(per_chunk, n_events - made)
        t = np.sort(start_us + rng.integers(0, int(chunk_s * 1e6), n))
        theta = np.deg2rad(SPEED_DEG_S * t * 1e-6)
        r = rng.uniform(-HEIGHT / 2, HEIGHT / 2, n)
        x = np.rint((WIDTH - 1) / 2 + r * np.cos(theta) + rng.normal(0, 0.5, n))
        y = np.rint((HEIGHT - 1) / 2 - r * np.sin(theta) + rng.normal(0, 0.5, n))
        noise = rng.random(n) < 0.1
        x[noise] = rng.integers(0, WIDTH, noise.sum())
        y[noise] = rng.integers(0, HEIGHT, noise.sum())
        keep = (x >= 0) & (x < WIDTH) & (y >= 0) & (y < HEIGHT)
        events = empty_events(int(keep.sum()))
        events["x"], events["y"], events["t"] = x[keep], y[keep], t[keep]
        events["p"] = np.where(noise[keep], rng.integers(0, 2, int(keep.sum())), r[keep] > 0)
        yield events
        made += n
        start_us += int(chunk_s * 1e6)


def write_synthetic(path, n_events):
    """Write the synthetic recording to ``path`` chunk by chunk; returns the events written."""
    with open_writer(path, WIDTH, HEIGHT) as writer:
        for chunk in synthetic_chunks(n_events):
            writer.write(chunk)
    return writer.n_events


def measure(path, estimator="cpu", extra=()):
    """Run the command line on ``path`` in a child; (wall s, peak RSS MiB of that child).

    The peak is the child's own (:func:`benchmarks._child.run_module_measured`), not its
    ``ru_maxrss``, which starts at this process's peak."""
    out = Path(path).with_suffix(".csv")
    return run_module_measured("models.hough", str(path), "--estimator", estimator, "--out", str(out), *extra)


def run(quick=False):
    """Write the synthetic recording, run the CPU estimator over it; returns the benchmark rows."""
    n_events = int(os.environ.get("NEURODRONE_STREAM_EVENTS", 2_000_000 if quick else 100_000_000))
    with tempfile.TemporaryDirectory(dir=os.environ.get("NEURODRONE_STREAM_DIR")) as folder:
        path = Path(folder) / "long.h5"
        start = time.perf_counter()
        written = write_synthetic(path, n_events)
        write_s = time.perf_counter() - start
        wall, peak_mib = measure(path)
    note = f"{written / 1e6:.0f} M events, {written / RATE_EV_S:.0f} s of a 346x260 recording (HDF5)"
    return [
        {"name": "hough cpu streamed: peak memory", "value": peak_mib, "unit": "MiB", "goal": "<= 1024",
         "note": note + ", the child's own peak (VmHWM)"},
        {"name": "hough cpu streamed: throughput", "value": written / wall / 1e6, "unit": "M events/s", "goal": "",
         "note": f"{wall:.0f} s wall, reading included; writing the file: {written / write_s / 1e6:.1f} M events/s"},
    ]


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(f"{row['name']:<36} {row['value']:>10.4g} {row['unit']:<11} goal {row['goal']:<7} {row['note']}")
