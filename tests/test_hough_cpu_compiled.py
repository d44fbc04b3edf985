"""The CPU baseline's compiled engine against its NumPy definition: every output of every update.

:mod:`models.vision.hough_cpu_compiled` promises NumPy's outputs within floating-point rounding (its
votes and peak are integer sums, its Kalman filter the same operations; only the side
correlation sums in another order). Here both engines run on simulated recordings at several
speeds and both directions, on real DAVIS240C and DAVIS346 recordings, and update by update
with irregular periods, empty updates and a buffer that must grow; the traces must agree in
every update: the same updates with a measurement and with a state (NaN pattern), the same
``fresh`` flags, angles and rates within 1e-9 (deg, deg/s).
"""

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from horizon_events import constant_speed, rotating_horizon_events
from models.vision.hough_cpu import CpuHoughEstimator, CpuHoughError, CpuHoughParameters, cpu_estimator, run_cpu_estimator
from models.vision.hough_cpu_compiled import CompiledCpuHoughEstimator
from models.vision.hough_cpu_votes import angle_bins, exact_inverse

NUMPY = CpuHoughParameters(engine="numpy")
#: Largest difference allowed between the engines' angles and rates (deg, deg/s): rounding only.
TOLERANCE = 1e-9


def _data_dir():
    configured = os.environ.get("NEURODRONE_SHARED_DATA")
    return Path(configured) if configured else Path(__file__).resolve().parents[2] / "shared" / "data"


def assert_same_trace(reference, compiled):
    assert np.array_equal(reference.t_us, compiled.t_us)
    assert np.array_equal(reference.fresh, compiled.fresh)
    for name in ("angle_deg", "rate_deg_s", "measured_axial_deg"):
        a, b = getattr(reference, name), getattr(compiled, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        finite = np.isfinite(a)
        assert np.max(np.abs(a[finite] - b[finite]), initial=0.0) <= TOLERANCE, name


def test_the_compiled_engine_is_the_default():
    assert CpuHoughParameters().engine == "compiled"
    assert isinstance(cpu_estimator(240, 180), CompiledCpuHoughEstimator)
    assert isinstance(cpu_estimator(240, 180, NUMPY), CpuHoughEstimator)
    with pytest.raises(CpuHoughError, match="engine"):
        CpuHoughParameters(engine="fortran")


@pytest.mark.parametrize("r_step_px", [2.0, 1.5])
def test_every_pixel_votes_into_numpys_bins(r_step_px):
    """Every pixel's bin at every angle, by the kernel's arithmetic (the multiplication by the
    inverse of a power-of-two step, and the division otherwise) against NumPy's table."""
    params = CpuHoughParameters(r_step_px=r_step_px)
    reference = CpuHoughEstimator(240, 180, replace(params, engine="numpy"))
    compiled = CompiledCpuHoughEstimator(240, 180, params)
    assert (exact_inverse(r_step_px) != 0) == (r_step_px == 2.0)
    pixels = np.arange(240 * 180)
    expected = reference._table_rows(pixels) - (np.arange(len(reference.theta_deg)) * reference.n_r)[None, :]
    dx = (pixels % 240 - (240 - 1) / 2.0).astype(np.float32)
    dy = (pixels // 240 - (180 - 1) / 2.0).astype(np.float32)
    r_max, r_step = np.float32(compiled.r_max_px), np.float32(r_step_px)
    got = np.empty((2, len(pixels)), dtype=np.int32)
    for k in range(len(compiled.theta_deg)):
        angle_bins(len(pixels), dx, dy, compiled._sin32[k], compiled._cos32[k], r_max, r_step,
                   np.float32(exact_inverse(r_step_px)), got, k % 2)
        assert np.array_equal(got[k % 2], expected[:, k]), k


@pytest.mark.parametrize("speed,angle0", [(300.0, 30.0), (-300.0, 150.0), (1200.0, -120.0), (-2500.0, 10.0)])
def test_synthetic_horizon(speed, angle0):
    events, _, _ = rotating_horizon_events(constant_speed(speed, angle0), 0.08, noise_rate_hz=20_000, seed=2)
    assert_same_trace(run_cpu_estimator(events, 240, 180, NUMPY), run_cpu_estimator(events, 240, 180))


@pytest.mark.parametrize("speed", [300.0, 1200.0])
def test_simulated_camera(speed):
    from plant.camera import record_spinning_disk

    events, _, _ = record_spinning_disk(speed, 0.08, seed=0)
    reference = run_cpu_estimator(events, 240, 180, NUMPY, t_start_us=0, t_end_us=80_000)
    assert np.count_nonzero(reference.fresh) > 60  # the comparison covers a tracking estimator
    assert_same_trace(reference, run_cpu_estimator(events, 240, 180, t_start_us=0, t_end_us=80_000))


REAL = [("wheel_davis346", "wheel_11_34_58_crop100.aedat4"), ("wheel_davis346", "wheel_11_36_31_crop100.aedat4"),
        ("ecd_rotation_cuts", "shapes_rotation/events.txt"), ("ecd_rotation_cuts", "dynamic_rotation/events.txt")]


@pytest.mark.parametrize("folder,name", REAL, ids=[Path(n).parent.name or Path(n).stem for _, n in REAL])
def test_real_recordings(folder, name):
    from plant.event_io import read_events

    path = _data_dir() / folder / name
    if not path.is_file():
        pytest.skip(f"no recording {path}")
    recording = read_events(path)
    events = recording.events
    if len(events) > 60_000:  # the NumPy reference's time: the spin's start is enough
        events = events[:60_000]
    reference = run_cpu_estimator(events, recording.width, recording.height, NUMPY)
    assert np.count_nonzero(reference.fresh) > 10
    assert_same_trace(reference, run_cpu_estimator(events, recording.width, recording.height))


def test_update_by_update_with_irregular_periods_and_growing_buffers():
    """The closed loop's use: one update call at a time, here at irregular times (two at the same
    time, gaps longer than the window, empty calls) and with a burst of events larger than the
    compiled engine's first buffers."""
    events, _, _ = rotating_horizon_events(constant_speed(800.0, 20.0), 0.06, noise_rate_hz=50_000, seed=4)
    rng = np.random.default_rng(5)
    times = np.unique(np.concatenate([np.cumsum(rng.integers(200, 1800, 80)), [30_000, 30_000]]))
    times = np.sort(np.concatenate([times, [30_000], times[40:42] + 7000]))
    burst = np.repeat(events[(events["t"] > 20_000) & (events["t"] < 24_000)], 3)
    reference = CpuHoughEstimator(240, 180, NUMPY)
    compiled = CompiledCpuHoughEstimator(240, 180)
    start = 0
    fused = 0
    for k, t in enumerate(times):
        stop = int(np.searchsorted(events["t"], t))
        chunk = events[start:stop] if k % 9 else events[:0]
        if k == 30:
            chunk = np.concatenate([chunk, burst])
        start = stop
        expected = reference.update(chunk, t)
        got = compiled.update(chunk, t)
        assert (expected[0] is None) == (got[0] is None)
        if expected[0] is not None:
            assert abs(expected[0] - got[0]) <= TOLERANCE and abs(expected[1] - got[1]) <= TOLERANCE
        assert reference.fresh == compiled.fresh and reference.peak_votes == compiled.peak_votes
        assert np.isnan(reference.measured_axial_deg) == np.isnan(compiled.measured_axial_deg)
        fused += reference.fresh
    assert fused > 20
    assert len(compiled._events[0]) > 4096  # the burst made the event buffer grow


def test_errors_are_numpys():
    compiled = CompiledCpuHoughEstimator(40, 30)
    events = np.zeros(1, dtype=[("x", "i2"), ("y", "i2"), ("t", "i8"), ("p", "i1")])
    events["x"] = 40
    with pytest.raises(CpuHoughError, match=r"event coordinates must lie in \[0, 40\)"):
        compiled.update(events, 1000)
    compiled.update(events[:0], 2000)
    with pytest.raises(CpuHoughError, match="must not go back in time"):
        compiled.update(events[:0], 1000)
    with pytest.raises(CpuHoughError, match="width"):
        CompiledCpuHoughEstimator(0, 30)


def test_other_parameters_are_honoured():
    params = CpuHoughParameters(theta_step_deg=2.0, r_step_px=3.0, window_us=5000, min_peak_votes=10)
    events, _, _ = rotating_horizon_events(constant_speed(-600.0, 70.0), 0.05, noise_rate_hz=20_000, seed=6)
    assert_same_trace(run_cpu_estimator(events, 240, 180, replace(params, engine="numpy")),
                      run_cpu_estimator(events, 240, 180, params))


def test_count_pixels_lists_every_distinct_pixel_once():
    """The distinct-pixel lists against np.unique: the pixels with one event first, then the others
    with their counts; the float32 offsets NumPy's table uses; the count array left all zero."""
    from models.vision.hough_cpu_votes import count_pixels

    rng = np.random.default_rng(8)
    xs = rng.integers(0, 240, 3000).astype(np.int32)
    ys = rng.integers(0, 180, 3000).astype(np.int32)
    xs[:400], ys[:400] = xs[400:800], ys[400:800]  # repeated pixels
    shift = 8  # rows of 256 >= 240 columns
    delta = np.zeros(180 << shift, dtype=np.int32)
    touched = np.zeros(3001, dtype=np.int64)
    dx, dy, count = np.zeros(3001, np.float32), np.zeros(3001, np.float32), np.zeros(3001, np.int32)
    lo, hi = 100, 2900
    n, n_single = count_pixels(xs, ys, lo, hi, shift, 119.5, 89.5, delta, touched, dx, dy, count)
    pixels, counts = np.unique(ys[lo:hi].astype(np.int64) * 240 + xs[lo:hi], return_counts=True)
    assert n == len(pixels) and n_single == np.count_nonzero(counts == 1) and 0 < n_single < n
    assert not delta.any()
    got = {(float(a), float(b)): 1 for a, b in zip(dx[:n_single], dy[:n_single])}
    got.update({(float(a), float(b)): int(c) for a, b, c in zip(dx[n_single:n], dy[n_single:n], count[n_single:n])})
    expected = {(float(np.float32(p % 240 - 119.5)), float(np.float32(p // 240 - 89.5))): int(c)
                for p, c in zip(pixels, counts)}
    assert got == expected


def test_repeated_pixels_and_hot_pixels():
    """Updates where many pixels have several events (each event repeated 1 to 4 times, and a few
    hot pixels firing all the time): the counted votes are NumPy's."""
    events, _, _ = rotating_horizon_events(constant_speed(700.0, -40.0), 0.05, noise_rate_hz=10_000, seed=9)
    rng = np.random.default_rng(10)
    events = np.repeat(events, rng.integers(1, 5, len(events)))
    hot = np.zeros(4000, dtype=events.dtype)
    hot["x"], hot["y"] = rng.choice([3, 100, 200], 4000), rng.choice([7, 90], 4000)
    hot["t"], hot["p"] = np.sort(rng.integers(0, 50_000, 4000)), 1
    events = np.sort(np.concatenate([events, hot]), order="t", kind="stable")
    assert_same_trace(run_cpu_estimator(events, 240, 180, NUMPY), run_cpu_estimator(events, 240, 180))


def test_an_update_with_more_distinct_pixels_than_the_first_lists():
    """One update with noise over the whole sensor (more distinct pixels than the lists first
    hold): the lists grow and the votes stay NumPy's; an empty update and one long after the
    window follow."""
    rng = np.random.default_rng(11)
    noise = np.zeros(30_000, dtype=[("x", "i2"), ("y", "i2"), ("t", "i8"), ("p", "i1")])
    noise["x"], noise["y"], noise["p"] = rng.integers(0, 240, 30_000), rng.integers(0, 180, 30_000), 1
    line, _, _ = rotating_horizon_events(constant_speed(300.0, 60.0), 0.01, noise_rate_hz=0, seed=12)
    reference, compiled = CpuHoughEstimator(240, 180, NUMPY), CompiledCpuHoughEstimator(240, 180)
    for chunk, t in ((line[line["t"] < 5000], 5000), (noise, 6000), (line[:0], 7000), (line[line["t"] >= 5000], 20_000)):
        assert reference.update(chunk, t) == compiled.update(chunk, t)
        assert reference.peak_votes == compiled.peak_votes and reference.fresh == compiled.fresh
    assert len(compiled._pixels[0]) > 4096  # the distinct-pixel lists grew
    assert reference.peak_votes > 0


def test_run_checks_the_coordinates_before_any_update():
    compiled = CompiledCpuHoughEstimator(40, 30)
    events = np.zeros(3, dtype=[("x", "i2"), ("y", "i2"), ("t", "i8"), ("p", "i1")])
    events["t"] = [500, 1500, 2500]
    events["y"][2] = 30
    with pytest.raises(CpuHoughError, match=r"got x in \[0, 0\], y in \[0, 30\]"):
        compiled.run(events, np.array([1000, 2000, 3000]), np.array([0, 1, 2, 3]))
    assert not compiled._s.any()  # nothing happened: the first update's event was not counted
