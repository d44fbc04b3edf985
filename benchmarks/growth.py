"""How the cost grows with the sensor: camera and spiking vision for four sensor sizes.

For each sensor (240×180, the DAVIS240C; 346×260, the DAVIS346; 640×480 (VGA) and 1280×720 (HD)),
in a process of its own: the event camera (:class:`plant.camera.EventCamera` of that size) sees
the disk turn at :data:`SPEED_DEG_S` in front of a still drone, 1 ms at a time, and the spiking
Hough network of that size (:class:`models.engine.fast_vision.FastHoughNetwork`, built by Brian2 and run
by the compiled kernel) is fed each millisecond and computes its 20 steps, as in the closed loop.

Measured per simulated second: camera time, network time, events; and the process's peak memory
(:func:`benchmarks._child.peak_rss_mib`; Python, Brian2's description of the network and the camera's per-pixel
state included). If the cost grows with the number of events, the time per event stays about
constant across sizes while the pixels × steps grow 21-fold from the smallest to the largest.
"""

import json
import os
import sys
import time

from benchmarks._child import peak_rss_mib, run_child

#: Sensor sizes (pixels) [chosen: the DAVIS 240 of the paper up to 1280×720].
SENSORS = ((240, 180), (346, 260), (640, 480), (1280, 720))
#: Disk speed, the same for every sensor (°/s) [chosen: 120 °/s keeps the HD sensor's event rate
#: (about 10× the DAVIS240's: a longer horizon with more pixels on it) well below the camera's
#: 10 M events/s read-out limit, which 360 °/s reached].
SPEED_DEG_S = 120.0
#: Simulated time per sensor (s) [chosen: 0.5 s, 60° of the horizon's turn, 10,000 steps]; quick 0.1 s.
DURATION_S = 0.5


def measure(width, height, duration_s, speed_deg_s=SPEED_DEG_S):
    """Camera and network cost for one sensor size, in this process (a dict of figures)."""
    import numpy as np

    from models.brian_setup import configure_brian
    from models.engine.fast_vision import FastHoughNetwork
    from plant.camera import CameraParameters, EventCamera

    configure_brian()
    wall0 = time.perf_counter()
    camera = EventCamera(CameraParameters(width=int(width), height=int(height)), seed=0)
    network = FastHoughNetwork(width=int(width), height=int(height))
    network.warm_up()  # compile (or load from Numba's cache)
    build_s = time.perf_counter() - wall0
    camera_s = network_s = 0.0
    n_events = 0
    n_ms = int(round(duration_s * 1000))
    for k in range(n_ms):
        t_us = np.array([k * 1000.0, (k + 1) * 1000.0])
        start = time.perf_counter()
        events = camera.events_until(t_us, speed_deg_s * t_us * 1e-6)
        middle = time.perf_counter()
        network.feed(events)
        network.advance(20)
        end = time.perf_counter()
        camera_s += middle - start
        network_s += end - middle
        n_events += len(events)
    return {"width": int(width), "height": int(height), "duration_s": float(duration_s), "n_events": n_events,
            "camera_s": camera_s, "network_s": network_s, "build_s": build_s,
            "n_synapses": int(len(network.compiled.post)),
            "peak_rss_mib": peak_rss_mib(),
            "load_average": os.getloadavg()[0]}


def _in_subprocess(width, height, duration_s, timeout=1800):
    return run_child("benchmarks.growth", width, height, duration_s, timeout=timeout)


def rows_from(results):
    """Benchmark rows from the figures of each sensor."""
    rows = []
    for r in results:
        sim = r["duration_s"]
        total = (r["camera_s"] + r["network_s"]) / sim
        rows.append({
            "name": f"growth {r['width']}x{r['height']}: time per simulated s", "value": total, "unit": "s/s",
            "goal": "", "note": f"camera {r['camera_s'] / sim:.3g} + network {r['network_s'] / sim:.3g} s/s; "
                                f"{r['n_events'] / sim / 1e3:.0f} k events/s; "
                                f"{1e6 * (r['camera_s'] + r['network_s']) / max(r['n_events'], 1):.2f} µs/event; "
                                f"{r['n_synapses'] / 1e6:.2f} M synapses"})
        rows.append({
            "name": f"growth {r['width']}x{r['height']}: peak memory", "value": r["peak_rss_mib"], "unit": "MiB",
            "goal": "< 1024",
            "note": f"whole process (Brian2 description + kernel + camera); build {r['build_s']:.1f} s"})
    small, large = results[0], results[-1]

    def per_s(r):
        return (r["camera_s"] + r["network_s"]) / r["duration_s"]

    time_ratio = per_s(large) / per_s(small)
    event_ratio = (large["n_events"] / large["duration_s"]) / max(small["n_events"] / small["duration_s"], 1)
    pixel_ratio = (large["width"] * large["height"]) / (small["width"] * small["height"])
    # time per simulated second = fixed + per_event · events per second (least squares over the sizes)
    import numpy as np

    rate = np.array([r["n_events"] / r["duration_s"] for r in results])
    cost = np.array([per_s(r) for r in results])
    pixels = np.array([r["width"] * r["height"] for r in results], dtype=float)
    per_event, fixed = np.polyfit(rate, cost, 1)
    residual = float(np.sqrt(np.mean((cost - (fixed + per_event * rate)) ** 2)))
    per_pixel, fixed_pixels = np.polyfit(pixels, cost, 1)
    residual_pixels = float(np.sqrt(np.mean((cost - (fixed_pixels + per_pixel * pixels)) ** 2)))
    rows.append({"name": "growth: cost per event (fit over the sizes)", "value": per_event * 1e6, "unit": "µs/event",
                 "goal": "",
                 "note": f"time per simulated s = {fixed:.3g} s + {per_event * 1e6:.3g} µs × events/s; rms residual "
                         f"{residual:.3g} s/s (a fit in pixels instead leaves {residual_pixels:.3g})"})
    rows.append({
        "name": f"growth: time ratio {large['width']}x{large['height']} / {small['width']}x{small['height']}",
        "value": time_ratio, "unit": "x", "goal": f"~ events ratio, << pixels ratio {pixel_ratio:.1f}",
        "note": f"events ratio {event_ratio:.2f}, pixels x steps ratio {pixel_ratio:.1f}; "
                f"disk at {SPEED_DEG_S:g} deg/s"})
    return rows


def run(quick=False):
    """Measure; returns benchmark rows (see :mod:`benchmarks`)."""
    duration = 0.1 if quick else DURATION_S
    return rows_from([_in_subprocess(w, h, duration) for w, h in SENSORS])


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        print(json.dumps(measure(int(argv[1]), int(argv[2]), float(argv[3]))), flush=True)
        return 0
    import benchmarks.__main__ as table

    print(table.format_table(run(quick="--quick" in argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
