"""The closed loop (models.loop.closed_loop) and its metrics (models.loop.metrics).

Most tests run the loop on the stand-ins of ``closed_loop_standins`` (a linear drone, an
angle-coding camera, a decoding estimator, a moving-average network), whose behaviour is known
analytically, so that each latency and each coupling can be checked exactly; the last tests run
the project's real rig and vision where they are installed (skipped otherwise).
"""

import importlib.util
import json
import math

import numpy as np
import pytest

from models.loop.closed_loop import (PAPER_GAINS, ClosedLoopConfig, ClosedLoopConfigError, DiskSpec,
                                run_closed_loop)
from models.loop.metrics import MetricsError, lost_track_rule, tracking_metrics

import closed_loop_standins as standins


def _have(*modules):
    return all(importlib.util.find_spec(m) is not None for m in modules)


# --- config ------------------------------------------------------------------------------------

def test_config_gains_default_to_the_papers_per_path_and_round_trip_through_json():
    assert ClosedLoopConfig(path="cpu").gains == (3000.0, 900.0)
    assert ClosedLoopConfig(path="snn").gains == (2000.0, 600.0)
    assert ClosedLoopConfig(path="snn", kp=1500).gains == (1500.0, 600.0)
    assert PAPER_GAINS["encoder"] == (3000.0, 900.0)
    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="hand_turns", seed=3), duration_s=2.5,
                              extra_mass_kg=0.125, readout="embedded_cpu", seed=7)
    again = ClosedLoopConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config and hash(again) == hash(config)
    assert config.readout_latency_s == pytest.approx(1.5e-3)
    assert ClosedLoopConfig(path="cpu", readout="embedded_cpu").readout_latency_s == 0.0


@pytest.mark.parametrize("changes, words", [
    ({"path": "gpu"}, ["path", "gpu"]),
    ({"controller": "pid"}, ["controller", "pid"]),
    ({"readout": "usb"}, ["readout", "usb"]),
    ({"duration_s": 0.0005}, ["duration_s", "0.0005"]),
    ({"duration_s": 1.0005}, ["duration_s", "1.0005"]),
    ({"usb_latency_s": -1e-3}, ["usb_latency_s", "-0.001"]),
    ({"kp": -1.0}, ["kp", "-1"]),
])
def test_config_refuses_bad_settings_naming_them(changes, words):
    with pytest.raises(ClosedLoopConfigError) as info:
        ClosedLoopConfig(**changes)
    for word in words:
        assert word in str(info.value)
    with pytest.raises(ClosedLoopConfigError, match="unknown settings"):
        ClosedLoopConfig.from_dict({"path": "cpu", "speed": 3})


# --- latencies, exactly, on stand-ins ----------------------------------------------------------

def _still_drone_config(path, **changes):
    """The drone held still (K_P = K_D = 0) while the disk turns at 100 °/s from t = 0."""
    return ClosedLoopConfig(path=path, kp=0.0, kd=0.0, disk=DiskSpec(speed_deg_s=100.0), **changes)


def test_cpu_path_sees_each_event_after_the_usb_latency_and_one_update():
    """Events every 100 µs code the seen angle. Host time T takes the events with t < T − 4 ms;
    the result is read 1 ms later: the estimate at tick k is the seen angle at t_k − 5.1 ms
    (the newest event before t_k − 5 ms), exactly (to the 0.01° of the code). Each event waits
    4 ms plus the time to the next update: 4 + (1 + 0.9 + … + 0.1)/10 = 4.55 ms on average."""
    config = _still_drone_config("cpu", duration_s=0.2, cpu_host_latency_s=0.0)
    result = run_closed_loop(config, parts=standins.standin_parts(config, vision="cpu"))
    k = np.arange(10, config.n_ticks)
    expected = 100.0 * (k * 1e-3 - 5.1e-3)
    np.testing.assert_allclose(result.estimate_deg[k], expected, atol=0.006)  # 0.005° code + rounding
    assert np.all(np.isnan(result.estimate_deg[:6]))  # nothing before 5.1 ms + the first update
    lat = result.latencies
    # The events of the last 4 ms never reach the host; the mean over the others (a whole number of
    # 1 ms groups but one event) is 4.55 ms to 0.01 ms.
    assert lat["event_to_vision_ms"] == pytest.approx(4.55, abs=0.01)
    assert lat["vision_update_rate_hz"] == pytest.approx(1000.0)
    assert lat["readout_ms"] == 0.0
    assert lat["estimate_delay_ms"] == 5.0  # 5.1 ms, at the 1 ms resolution of the search


def test_cpu_path_default_latency_is_the_measured_12_ms_from_event_to_estimate():
    """With the defaults each event waits USB 4 ms + the host's 6.5 ms + on average 0.55 ms for
    the next update (events every 100 µs), then 1 ms of processing: 12.05 ms, Dimitrova et al.'s
    measured 12 ms plus the stand-in's 0.05 ms of event spacing; the estimate at tick k is the
    seen angle at t_k − 11.6 ms (the newest event before t_k − 11.5 ms, taken by the update at
    t_k − 1 ms and read 1 ms later), 12 ms at the 1 ms resolution of the delay search."""
    from models.loop.closed_loop import CPU_EVENT_TO_ESTIMATE_S

    config = _still_drone_config("cpu", duration_s=0.2)
    assert config.cpu_event_latency_s == pytest.approx(10.5e-3, abs=1e-12)
    result = run_closed_loop(config, parts=standins.standin_parts(config, vision="cpu"))
    lat = result.latencies
    assert lat["event_to_vision_ms"] + lat["vision_processing_ms"] == pytest.approx(
        CPU_EVENT_TO_ESTIMATE_S * 1e3 + 0.05, abs=0.01)
    k = np.arange(20, config.n_ticks)
    np.testing.assert_allclose(result.estimate_deg[k], 100.0 * (k * 1e-3 - 11.6e-3), atol=0.006)
    assert lat["estimate_delay_ms"] == 12.0


def test_snn_path_feeds_events_into_the_same_run_and_smooths_them():
    """The stand-in network (a Brian2 operation at 50 µs steps in the loop's Network) takes each
    event at the next step and averages its last 200 raw values: at tick t_k it has run the steps
    t_k − 50 µs … t_k − 10 ms, whose newest events are on average at t_k − 5.05 ms. The DMA
    read-out adds 0.05 ms before the command reaches the motors."""
    config = _still_drone_config("snn", duration_s=0.3)
    parts = standins.standin_parts(config, vision="snn")
    result = run_closed_loop(config, parts=parts)
    assert parts.vision.snn.steps == 20 * config.n_ticks  # the network ran inside the one run()
    k = np.arange(20, config.n_ticks)
    np.testing.assert_allclose(result.estimate_deg[k], 100.0 * (k * 1e-3 - 5.05e-3), atol=0.006)
    rate = result.estimate_rate_deg_s[k]
    assert np.mean(rate) == pytest.approx(100.0, rel=0.01)
    assert np.max(np.abs(rate - 100.0)) <= 1.0 + 1e-9  # the 0.01° code over the 10 ms span
    lat = result.latencies
    assert lat["readout_ms"] == pytest.approx(0.05)
    assert lat["vision_update_rate_hz"] == pytest.approx(20000.0)
    assert lat["event_to_vision_ms"] == 0.0  # the events fall on the 50 µs grid: no wait
    assert lat["estimate_delay_ms"] == 5.0


def test_snn_path_measures_the_wait_for_the_next_50us_step():
    from models.loop.closed_loop import SpikingVisionPath
    from plant.events import make_events

    class Sink:
        def feed(self, events):
            self.events = events

    path = SpikingVisionPath(Sink())
    path.observe(make_events([1, 2, 3], [0, 0, 0], [10, 60, 125], [1, 0, 1]), 1000)
    # waits to 50, 100, 150 µs: 40, 40, 25 µs
    assert path.latencies()["event_to_vision_ms"] == pytest.approx(0.035, abs=1e-12)


@pytest.mark.parametrize("readout, delay_us", [("dma", 50), ("embedded_cpu", 1500)])
def test_each_command_reaches_the_motors_after_the_readout_latency(readout, delay_us):
    config = ClosedLoopConfig(path="snn", readout=readout, disk=DiskSpec(speed_deg_s=10.0), duration_s=0.05)
    parts = standins.standin_parts(config, vision="snn", controller=standins.CountingController())
    result = run_closed_loop(config, parts=parts)
    # the drone's log: (start µs, duration µs, u); each controller output (0, 1, 2, … : all
    # different) first drives the motors the read-out latency after the tick that computed it
    first_use = {}
    for start_us, _, u in parts.drone.log:
        first_use.setdefault(u, start_us)
    checked = 0
    for k in range(config.n_ticks - 2):
        u = result.command_u[k]
        if u > 0:
            assert first_use[u] == k * 1000 + delay_us
            checked += 1
    assert checked >= config.n_ticks - 4
    assert sum(d for _, d, _ in parts.drone.log) == config.n_ticks * 1000  # no time lost or doubled


# --- closed-loop behaviour against the analytic steady state ----------------------------------

@pytest.fixture(scope="module")
def ramp_run():
    """CPU path on the linear drone θ'' = b·u − c·θ' (b = 1/30, c = 0.5 /s) with the paper's
    gains, the disk at 200 °/s: the steady-state error is c·ω/(b·K_P) = 1.0°."""
    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=200.0), duration_s=3.0, seed=11)
    return config, run_closed_loop(config, parts=standins.standin_parts(config, vision="cpu"))


def test_cpu_path_reaches_the_analytic_steady_state_error_on_a_ramp(ramp_run):
    config, result = ramp_run
    drone = standins.LinearDrone()
    expected_deg = math.degrees(drone.c * math.radians(200.0) / (drone.b * config.gains[0]))
    assert expected_deg == pytest.approx(1.0)
    error = result.disk_true_deg - result.drone_true_deg
    last = error[-1000:]
    # the coded estimate's 0.005° rounding shifts the equilibrium by at most 0.005°
    assert np.mean(last) == pytest.approx(expected_deg, abs=0.01)
    assert np.std(last) < 0.01
    metrics = tracking_metrics(result.t_s, result.drone_encoder_deg, result.disk_encoder_deg,
                               window_s=1.5, max_shift_s=0.3)
    # 1.0° behind at 200 °/s is a delay of 5 ms; what is left is the encoders' noise and 0.1° steps
    assert metrics.shift_s == pytest.approx(0.005, abs=0.0011)
    assert metrics.rmse_deg < 0.15
    assert metrics.rmse_unshifted_deg == pytest.approx(1.0, abs=0.05)
    assert not metrics.lost_track
    assert metrics.drone_speed_deg_s == pytest.approx(200.0, rel=1e-3)


def test_encoder_path_holds_a_set_point():
    config = ClosedLoopConfig(path="encoder", disk=DiskSpec(kind="set_point", angle_deg=20.0), duration_s=3.0)
    result = run_closed_loop(config, parts=standins.standin_parts(config, vision="encoder",
                                                                  disk=DiskSpec(kind="set_point", angle_deg=20.0).build()))
    # no gravity or bias on the stand-in: a PD holds the set point to the encoder's 0.1° steps
    assert np.max(np.abs(result.drone_true_deg[-500:] - 20.0)) < 0.1
    assert np.all(result.disk_encoder_deg == 20.0)


def test_same_seed_gives_the_same_run_and_another_seed_another():
    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=300.0), duration_s=0.5, seed=5)
    runs = [run_closed_loop(c, parts=standins.standin_parts(c, vision="oracle"))
            for c in (config, config, config.with_(seed=6))]
    for name in runs[0].TRACE_NAMES:
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name))
    assert not np.array_equal(runs[0].estimate_deg, runs[2].estimate_deg, equal_nan=True)


# --- metrics -------------------------------------------------------------------------------------

def _synthetic(speed_deg_s=800.0, delay_s=0.12, noise_deg=1.5, offset_deg=0.0, seconds=10.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 1000)) * 1e-3
    disk = speed_deg_s * t
    drone = speed_deg_s * (t - delay_s) + offset_deg + rng.normal(0.0, noise_deg, t.size)
    return t, drone, disk


def test_metrics_remove_the_plant_delay_and_measure_the_noise_left():
    t, drone, disk = _synthetic()
    m = tracking_metrics(t, drone, disk)
    assert m.shift_s == pytest.approx(0.12, abs=1e-9)
    # RMSE of 5000 samples of N(0, 1.5°): 1.5° ± 1.5°·(1/sqrt(2·5000)) ≈ ±0.015°; 5 σ
    assert m.rmse_deg == pytest.approx(1.5, abs=0.075)
    assert m.rmse_unshifted_deg == pytest.approx(96.0, abs=0.5)  # 0.12 s · 800 °/s, wrapped modulo 360
    assert m.window_s == pytest.approx(5.0)
    assert not m.lost_track


def test_metrics_report_the_plant_delay_not_one_a_turn_later():
    # at 1500 °/s a turn takes 240 ms: shifts of 20 ms and 260 ms fit equally well modulo 360°
    t, drone, disk = _synthetic(speed_deg_s=1500.0, delay_s=0.02, noise_deg=0.5, seed=4)
    m = tracking_metrics(t, drone, disk)
    assert m.shift_s == pytest.approx(0.02, abs=1e-9)
    assert m.rmse_deg == pytest.approx(0.5, abs=0.025)  # 5 σ of the RMSE of 5000 samples


def test_metrics_take_the_spiking_path_modulo_180_degrees():
    t, drone, disk = _synthetic(offset_deg=180.0, delay_s=0.1)
    axial = tracking_metrics(t, drone, disk, modulo_deg=180)
    full = tracking_metrics(t, drone, disk, modulo_deg=360)
    assert axial.rmse_deg == pytest.approx(1.5, abs=0.075)
    # modulo 360° the best shift turns the 180° into a delay of 180/800 = 225 ms on top of the 100 ms,
    # beyond the 300 ms searched: the error stays large
    assert full.rmse_deg > 20.0 and full.lost_track


def test_lost_track_rule_by_error_and_by_speed():
    assert lost_track_rule(25.0, 800.0, 800.0)
    assert not lost_track_rule(5.0, 790.0, 800.0)
    assert lost_track_rule(5.0, 700.0, 800.0)  # 12.5 % slower
    assert not lost_track_rule(5.0, 8.0, 0.0)  # speed rule off for a still disk
    assert lost_track_rule(float("nan"), 0.0, 0.0)
    # a drone spinning at its own speed, uniformly out of phase: RMSE ≈ 360/sqrt(12) ≈ 104°
    t = np.arange(10000) * 1e-3
    m = tracking_metrics(t, 500.0 * t, 800.0 * t)
    assert m.lost_track and m.drone_speed_deg_s == pytest.approx(500.0)


def test_metrics_refuse_traces_too_short_for_the_window():
    t, drone, disk = _synthetic(seconds=5.0)
    with pytest.raises(MetricsError, match=r"window \(5.0 s\)"):
        tracking_metrics(t, drone, disk)


# --- the real rig and vision (where installed) -------------------------------------------------

REAL_CPU = _have("plant.dualcopter", "plant.camera", "plant.disk", "plant.encoders", "models.vision.hough_cpu",
                 "models.control.controller_cpu")
REAL_SNN = REAL_CPU and _have("models.vision.hough_snn")


@pytest.mark.skipif(not REAL_CPU, reason="the rig, the camera or the CPU vision is not installed")
def test_real_cpu_path_runs_with_the_paper_latencies():
    config = ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=400.0, spin_up_s=0.2), duration_s=0.6, seed=1)
    result = run_closed_loop(config)
    lat = result.latencies
    assert result.n_events > 1000
    # USB 4 ms + the host's 6.5 ms plus the wait for the next 1 ms update: in [10.5, 11.5] ms
    assert 10.5 <= lat["event_to_vision_ms"] <= 11.5
    assert lat["vision_update_rate_hz"] == pytest.approx(1000.0)
    # the estimate follows the true seen horizon (second half) to a few degrees, a few ms late
    assert lat["estimate_rmse_deg"] < 5.0
    assert 3.0 <= lat["estimate_delay_ms"] <= 15.0


@pytest.mark.slow  # the spiking vision's first Cython compile: 1-4 minutes cold on 2 shared cores
@pytest.mark.skipif(not REAL_SNN, reason="the rig, the camera or the spiking vision is not installed")
def test_real_snn_path_runs_inside_one_brian_run():
    config = ClosedLoopConfig(path="snn", disk=DiskSpec(speed_deg_s=400.0, spin_up_s=0.2), duration_s=0.6, seed=1)
    result = run_closed_loop(config)
    lat = result.latencies
    assert result.n_events > 1000
    assert 0.0 <= lat["event_to_vision_ms"] <= 0.05  # the wait for the next 50 µs step
    assert lat["vision_update_rate_hz"] == pytest.approx(20000.0)
    assert lat["readout_ms"] == pytest.approx(0.05)
    assert np.isfinite(result.estimate_deg[-100:]).all()
    # modulo 180°: the estimate follows the line within its 2° grid plus the 10 ms average's lag
    assert lat["estimate_rmse_deg"] < 8.0


REAL_SNN_PD = _have("plant.dualcopter", "plant.encoders", "models.control.controller_snn")


@pytest.mark.slow  # the spiking PD's first Cython compile takes minutes (375 s measured here, cold)
@pytest.mark.skipif(not REAL_SNN_PD, reason="the rig or the spiking PD is not installed")
def test_real_spiking_pd_closes_the_encoder_loop_one_tick_late():
    """The spiking PD in the loop's one run(): the command decoded at tick k is the network's
    answer to the error and rate set at tick k − 1 (its own reference, ``expected_command``),
    exactly, while the adaptation has not yet moved the feed-forward term (the first 30 ms).
    The drone starts turning at 100 °/s so that the error changes from tick to tick."""
    from models.loop.closed_loop import build_parts

    config = ClosedLoopConfig(path="encoder", controller="snn_pd", disk=DiskSpec(kind="set_point", angle_deg=20.0),
                              duration_s=0.04, rate0_deg_s=100.0)
    parts = build_parts(config)
    result = run_closed_loop(config, parts=parts)
    network = parts.controller.controller

    def answer(k):
        return network.expected_command(math.radians(result.estimate_deg[k]),
                                        math.radians(result.estimate_rate_deg_s[k]))

    for k in range(2, 30):
        assert result.command_u[k] == pytest.approx(answer(k - 1), abs=1e-9)
    assert any(answer(k - 1) != answer(k) for k in range(2, 30))  # the test tells k − 1 from k
    assert result.command_u[2] < 0  # the drone turning away at 100 °/s is braked first


# --- honest metrics: both modulos and the 180° slips ----------------------------------------------

def _slipping_traces(offsets_deg, segment_s=1.0, speed=800.0, noise_deg=0.0, seed=0, ramp_ms=50):
    """A disk at ``speed``; the drone on it plus an offset that moves (within ``ramp_ms``) between
    the given values, one per segment, plus seeded noise."""
    n = int(round(segment_s * 1000)) * len(offsets_deg)
    t = np.arange(n) * 1e-3
    disk = speed * t
    offset = np.repeat(np.asarray(offsets_deg, dtype=float), int(round(segment_s * 1000)))
    ramp = np.ones(ramp_ms) / ramp_ms
    offset = np.convolve(np.concatenate([np.full(ramp_ms - 1, offset[0]), offset]), ramp, mode="valid")
    drone = disk + offset + np.random.default_rng(seed).normal(0.0, noise_deg, n)
    return t, drone, disk


@pytest.mark.parametrize("offsets, slips", [
    ((0, 180, 180, 0, -180), 3),        # three half-turns
    ((0, 360), 2),                      # a whole turn is two slips
    ((0, 100, 0, -100, 0), 0),          # leaving the line by 100° and coming back is none
    ((180, 180), 0),                    # on the other side all along
])
def test_slips_are_counted_against_constructed_traces(offsets, slips):
    from models.loop.metrics import count_slips_180

    _, drone, disk = _slipping_traces(offsets, noise_deg=5.0, seed=len(offsets))
    assert count_slips_180(drone, disk) == slips
    assert count_slips_180(np.mod(drone, 360.0), np.mod(disk, 360.0)) == slips  # wrapped encoders


def test_rmse_says_its_modulo_and_the_360_degree_one_counts_the_slips():
    """A drone that sits 180° off the disk half the window: modulo 180° only the noise (2°) is left;
    modulo 360° the 180° half counts (RMSE sqrt((180² + 2²)/2) ≈ 127°); one slip."""
    from models.loop.metrics import tracking_metrics

    t, drone, disk = _slipping_traces((0, 180), segment_s=2.5, noise_deg=2.0, ramp_ms=1)
    m = tracking_metrics(t, drone, disk, modulo_deg=180.0, window_s=5.0, max_shift_s=0.0)
    assert m.modulo_deg == 180.0
    assert m.rmse_deg == pytest.approx(2.0, rel=0.05)  # the noise alone (5000 samples)
    assert m.rmse_deg_360 == pytest.approx(math.sqrt((180.0 ** 2 + 2.0 ** 2) / 2), rel=0.03)
    assert m.slips_180 == 1
    d = m.to_dict()
    assert isinstance(d["slips_180"], int) and d["rmse_deg_360"] == m.rmse_deg_360
    m360 = tracking_metrics(t, drone, disk, modulo_deg=360.0, window_s=5.0, max_shift_s=0.0)
    assert m360.rmse_deg == m360.rmse_deg_360 == pytest.approx(m.rmse_deg_360)


def test_the_plant_samples_of_a_tick_hold_each_time_once():
    """A tick whose command changes inside it steps the plant in two pieces, and each piece returns
    its start sample: the samples handed on (to the encoder path's window) keep each time once."""
    from models.loop.runner import _Loop

    pieces = [(np.array([0.010, 0.0105, 0.0107]), np.array([1.0, 2.0, 3.0])),   # start sample, then on
              (np.array([0.0107, 0.011]), np.array([3.0, 4.0]))]                 # starts where the first ended
    t_s, roll_deg = _Loop._samples_after(pieces, 10_000)
    np.testing.assert_array_equal(t_s, [0.0105, 0.0107, 0.011])
    np.testing.assert_array_equal(roll_deg, [2.0, 3.0, 4.0])
