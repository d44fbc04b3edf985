"""The chip path's rate and the disk's spin-up, measured in the closed loop: one table.

``python -m models.loop.rate_study [--quick] [--speeds ...] [--rigs ...] [--workers N] [--out FILE]``

Each row is one 10 s trial on the compiled engine (the paper's protocol: the RMSE over the last
5 s), for one change from the twin's spiking path at a time:

* the rate reading of the error (:data:`models.loop.config.SNN_RATES`);
* the host's unwrapping of the axial estimate (``snn_unwrap``), with each rate reading;
* the disk's spin-up: its ramp's length over :data:`SPIN_UPS_S`; the drone and the disk already
  at speed at t = 0 (no spin-up in the trial); the disk at speed from t = 0 with the drone at
  rest (a step of the speed);

on two rigs (:data:`RIGS`), with the CPU path beside each spin-up for comparison. The columns:
RMSE modulo 180° (spiking) or 360° (CPU) and modulo 360°, the 180° slips and the loss of track in
the window (:mod:`models.loop.metrics`), the fraction of its ticks with the command at its limit
(±3700), the fraction with a stale estimate (:mod:`models.loop.starvation`) and the drone's mean
lag behind the disk's speed (°/s) over the whole run.

``--quick`` runs 2 s trials (window 1 s) at one speed on the default rig: the same code path for
the tests, no result to quote.

``--trace`` prints instead where the loop first falls 90° behind the disk and what the command
does there, with the estimate wrapped and unwrapped (:func:`slip_trace`).

``--coaxial-check`` measures instead whether the camera's general-line kernel, on a geometrically
coaxial rig (:data:`GENERAL_LINE_COAXIAL`), draws the events of the coaxial kernel
(:func:`kernel_difference`) and how far the closed loop's RMSE spreads over seeds with either
(:func:`coaxial_rows`).
"""

from concurrent.futures import ProcessPoolExecutor

import numpy as np

from neurodrone_common.cli import exit_command
from models.loop.config import SNN_RATES, ClosedLoopConfig, DiskSpec

__all__ = ["RIGS", "SPIN_UPS_S", "SPEEDS_DEG_S", "study_rows", "run_row", "format_table", "main"]

#: The rigs of the study. ``"default"``: the twin's defaults (every mechanism of
#: :mod:`plant.disturbances` off). ``"vibration_high"``: the mount's vibration at the strong end of
#: each of its sourced ranges, the sensitivity study's ``high`` level (40 Hz, 30 m/s², lever arm
#: 0.03 m: 0.9° of turn about the optical axis) [other: ArduPilot's 30 m/s² "acceptable"], the one
#: level at which the spiking vision is not starved (stale under 1 % of the ticks at 100-800 °/s).
RIGS = {
    "default": {},
    "vibration_high": {"vibration_on": True, "vibration_frequency_hz": 40.0, "vibration_accel_m_s2": 30.0,
                       "vibration_lever_arm_m": 0.03},
}

#: Spin-up times of the disk tried (s) [chosen]: 2, 4 (the twin's default,
#: :attr:`plant.rig.RigParameters.disk_spin_up_s`) and 8 s, and 0 with the drone launched at the
#: disk's speed. The paper says only that the speed "was kept constant for 10 s" and that the
#: first 5 s were left out "to ignore initial transient effects"; neither it nor Dimitrova et al.
#: 2020 (abstract) gives the wheel's ramp.
SPIN_UPS_S = (2.0, 4.0, 8.0)

#: The misalignment's ``low`` level of the sensitivity study: every offset and tilt 0, the disk at
#: 0.5 m, focal length 199 px. Geometrically coaxial (the horizon through the image centre), but
#: drawn by the camera's general-line kernel (``horizon_through_centre=False``).
GENERAL_LINE_COAXIAL = {"misalignment_on": True, "disk_axis_offset_mm": 0.0, "disk_axis_tilt_deg": 0.0,
                        "camera_offset_mm": 0.0, "camera_tilt_deg": 0.0, "disk_distance_m": 0.5,
                        "focal_length_px": 199.0}

#: Seeds of the coaxial check (:func:`coaxial_rows`) [chosen]: five, enough to show the spread.
CHECK_SEEDS = (0, 1, 2, 3, 4)

#: Speeds of the study (°/s): low, middle and the paper's highest tracked speed.
SPEEDS_DEG_S = (400.0, 800.0, 1200.0)

#: The controller's limit |u| [paper: u ∈ [-3700, 3700]].
U_LIMIT = 3700.0


def study_rows(speeds=SPEEDS_DEG_S, rigs=tuple(RIGS), duration_s=10.0, readings=SNN_RATES, spin_ups=SPIN_UPS_S,
               seed=0):
    """The rows of the study: a list of (labels dict, config dict); a ``seed`` other than 0 is
    named in each row's variant."""
    rows = []
    for rig in rigs:
        for speed in speeds:
            base = ClosedLoopConfig(path="snn", duration_s=duration_s, seed=int(seed),
                                    disk=DiskSpec(speed_deg_s=float(speed)))
            base = base.with_(**RIGS[rig])

            def add(study, variant, config):
                rows.append(({"rig": rig, "speed": float(speed), "study": study,
                              "variant": variant if seed == 0 else f"{variant}, seed {seed}",
                              "path": config.path}, config.to_dict()))

            for reading in readings:
                add("rate", reading, base.with_(snn_rate=reading))
            for reading in readings:
                add("unwrap", f"{reading} + unwrap", base.with_(snn_rate=reading, snn_unwrap=True))
            for path in ("snn", "cpu"):
                for spin_up in spin_ups:
                    if path == "snn" and spin_up == 4.0:
                        continue  # the rate study's default row
                    add("spin-up", f"ramp {spin_up:g} s",
                        base.with_(path=path, disk=DiskSpec(speed_deg_s=float(speed), spin_up_s=spin_up)))
                add("spin-up", "at speed",
                    base.with_(path=path, disk=DiskSpec(speed_deg_s=float(speed), spin_up_s=0.0),
                               rate0_deg_s=float(speed)))
                add("spin-up", "step, drone at rest",
                    base.with_(path=path, disk=DiskSpec(speed_deg_s=float(speed), spin_up_s=0.0)))
    return rows


def coaxial_rows(speed_deg_s=1200.0, seeds=CHECK_SEEDS, duration_s=10.0):
    """Rows of the coaxial check: the default spiking path with the coaxial camera and with the
    general-line camera at :data:`GENERAL_LINE_COAXIAL`, for each seed."""
    rows = []
    for seed in seeds:
        base = ClosedLoopConfig(path="snn", duration_s=duration_s, seed=int(seed),
                                disk=DiskSpec(speed_deg_s=float(speed_deg_s)))
        general = base.with_(**GENERAL_LINE_COAXIAL)
        for rig, config in (("coaxial kernel", base), ("general-line kernel, r = 0", general)):
            rows.append(({"rig": rig, "speed": float(speed_deg_s), "study": "coaxial", "variant": f"seed {seed}",
                          "path": "snn"}, config.to_dict()))
    return rows


def kernel_difference(speed_deg_s=1200.0, duration_s=10.0):
    """Replay one closed-loop run's seen horizon (default spiking path, seed 0, linear between its
    1 ms ticks at the 50 µs samples) through the coaxial camera and through the general-line
    camera at :data:`GENERAL_LINE_COAXIAL`; count where their events differ.

    Returns
    -------
    dict
        ``events`` (each camera's total), ``ticks``, ``ticks_count_differs`` (ticks with a
        different number of events), ``ticks_set_differs`` (ticks of equal counts whose events
        differ as sets), ``events_compared`` (the events of the ticks of equal counts) and
        ``events_t_differs`` (those of them whose time differs, each tick's events sorted by
        time, x, y and polarity), ``max_t_difference_us`` the largest such difference (µs).
    """
    from models.engine.fast_vision import build_fast_parts
    from models.loop.parts import build_parts
    from models.loop.runner import run_closed_loop

    base = ClosedLoopConfig(path="snn", duration_s=duration_s, disk=DiskSpec(speed_deg_s=float(speed_deg_s)))
    result = run_closed_loop(base, parts=build_fast_parts(base))
    seen = result.disk_true_deg - result.drone_true_deg
    coaxial = build_parts(base).camera
    general = build_parts(base.with_(**GENERAL_LINE_COAXIAL)).camera
    out = {"events": [0, 0], "ticks": len(seen) - 1, "ticks_count_differs": 0, "ticks_set_differs": 0,
           "events_t_differs": 0, "events_compared": 0, "max_t_difference_us": 0}
    order = ["t", "x", "y", "p"]
    for k in range(len(seen) - 1):
        t_us = 1000.0 * k + 50.0 * np.arange(21)
        angles = np.interp(t_us, [1000.0 * k, 1000.0 * (k + 1)], seen[k:k + 2])
        a = coaxial.events_until(t_us.copy(), angles.copy())
        b = general.events_until(t_us.copy(), angles.copy())
        out["events"][0] += len(a)
        out["events"][1] += len(b)
        if len(a) != len(b):
            out["ticks_count_differs"] += 1
            continue
        a, b = np.sort(a, order=order), np.sort(b, order=order)
        if not np.array_equal(a, b):
            out["ticks_set_differs"] += 1
        out["events_compared"] += len(a)
        dt = np.abs(a["t"].astype(np.int64) - b["t"].astype(np.int64))
        out["events_t_differs"] += int(np.count_nonzero(dt))
        out["max_t_difference_us"] = max(out["max_t_difference_us"], int(dt.max()) if len(dt) else 0)
    return out


def slip_trace(config):
    """Where a run first falls 90° behind the disk, and what the loop does there and after.

    Returns
    -------
    dict
        ``first_lag_90_s`` (s, None if never), the disk's and the drone's rates there (°/s),
        ``estimate_deg`` and ``command_u`` at the 30 ticks from there (every 5th), ``max_lag_deg``
        and ``max_lag_s``, and per interval (0-2, 2-4, 4-5, 5-10 s) the lag gained (°) and the
        fraction of ticks with the command at its limit.
    """
    from models.engine.fast_vision import build_fast_parts
    from models.loop.runner import run_closed_loop

    config = ClosedLoopConfig.from_dict(config) if isinstance(config, dict) else config
    result = run_closed_loop(config, parts=build_fast_parts(config))
    t = result.t_s
    lag = result.disk_true_deg - result.drone_true_deg
    over = np.flatnonzero(np.abs(lag) > 90.0)
    out = {"max_lag_deg": float(lag.max()), "max_lag_s": float(t[int(np.argmax(lag))]), "first_lag_90_s": None}
    if len(over):
        k = int(over[0])
        out.update(first_lag_90_s=float(t[k]), disk_rate_deg_s=float(np.gradient(result.disk_true_deg, t)[k]),
                   drone_rate_deg_s=float(np.gradient(result.drone_true_deg, t)[k]),
                   estimate_deg=[round(float(v), 1) for v in result.estimate_deg[k:k + 30:5]],
                   command_u=[round(float(v)) for v in result.command_u[k:k + 30:5]])
    intervals = {}
    for start, stop in ((0.0, 2.0), (2.0, 4.0), (4.0, 5.0), (5.0, float(config.duration_s))):
        inside = (t >= start) & (t < stop)
        if inside.sum() > 1:
            intervals[f"{start:g}-{stop:g} s"] = {
                "lag_gained_deg": round(float(lag[inside][-1] - lag[inside][0])),
                "saturated": round(float(np.mean(np.abs(result.command_u[inside]) >= U_LIMIT * (1 - 1e-9))), 3)}
    out["intervals"] = intervals
    return out


def run_row(row, window_s=None):
    """Run one row on the compiled engine; its labels with the measured columns."""
    from models.engine.fast_vision import closed_loop_trial

    labels, config = row
    duration = float(config["duration_s"])
    window = window_s if window_s is not None else (5.0 if duration >= 10.0 else duration / 2)
    summary, traces = closed_loop_trial({"config": config, "window_s": window})
    tracking = summary["tracking"]
    n = int(round(window * 1000))
    u = np.asarray(traces["command_u"])[-n:]
    drone = np.asarray(traces["drone_true_deg"])
    disk = np.asarray(traces["disk_true_deg"])
    t = np.asarray(traces["t_s"])
    lag = ((disk[-1] - disk[0]) - (drone[-1] - drone[0])) / (t[-1] - t[0]) if len(t) > 1 else float("nan")
    stale = summary.get("stale_fraction")
    return dict(labels, rmse_deg=tracking["rmse_deg"], rmse_deg_360=tracking["rmse_deg_360"],
                slips_180=tracking["slips_180"], lost=tracking["lost_track"],
                saturated=float(np.mean(np.abs(u) >= U_LIMIT * (1 - 1e-9))) if len(u) else float("nan"),
                stale=float("nan") if stale is None else float(stale), lag_deg_s=float(lag))


def format_table(results):
    """The results as a Markdown table (one line per row)."""
    head = ("| rig | °/s | study | variant | path | RMSE ° | RMSE 360 ° | slips_180 | lost | saturated | stale "
            "| lag °/s |")
    lines = [head, "|" + "---|" * 12]
    for r in results:
        lines.append(f"| {r['rig']} | {r['speed']:g} | {r['study']} | {r['variant']} | {r['path']} | "
                     f"{r['rmse_deg']:.2f} | {r['rmse_deg_360']:.2f} | {r['slips_180']} | "
                     f"{'yes' if r['lost'] else 'no'} | {100 * r['saturated']:.1f} % | {100 * r['stale']:.1f} % | "
                     f"{r['lag_deg_s']:.0f} |")
    return "\n".join(lines)


def main(argv=None):
    """Command line: run the study and print its table (exit 0), or one error line (exit 2)."""
    from neurodrone_common import ArgumentParser, atomic_write

    parser = ArgumentParser(prog="python -m models.loop.rate_study", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 s trials at 400 °/s on the default rig (for tests)")
    parser.add_argument("--speeds", type=float, nargs="+", default=None, help="disk speeds (°/s)")
    parser.add_argument("--rigs", nargs="+", choices=sorted(RIGS), default=None)
    parser.add_argument("--studies", nargs="+", choices=("rate", "unwrap", "spin-up"), default=None)
    parser.add_argument("--variants", nargs="+", default=None, help="only the rows of these variants")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds of the runs (default 0)")
    parser.add_argument("--paths", nargs="+", choices=("snn", "cpu"), default=None, help="only these paths")
    parser.add_argument("--coaxial-check", action="store_true",
                        help="instead: the coaxial against the general-line camera at r = 0, seeds 0-4 and events")
    parser.add_argument("--trace", action="store_true",
                        help="instead: where the loop first falls 90° behind (first speed and rig), "
                             "wrapped and unwrapped")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--out", default=None, help="also write the table to this file")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers: must be >= 1 (got {args.workers})")
    if args.trace:
        speed = (args.speeds or (1200.0,))[0]
        rig = (args.rigs or ("vibration_high",))[0]
        for unwrap in (False, True):
            config = ClosedLoopConfig(path="snn", duration_s=2.0 if args.quick else 10.0,
                                      disk=DiskSpec(speed_deg_s=speed)).with_(**RIGS[rig], snn_unwrap=unwrap)
            print(f"{rig}, {speed:g} °/s, snn_unwrap={unwrap}: {slip_trace(config)}", flush=True)
        return 0
    if args.coaxial_check:
        speed = (args.speeds or (1200.0,))[0]
        duration = 2.0 if args.quick else 10.0
        rows = coaxial_rows(speed, seeds=(0,) if args.quick else CHECK_SEEDS, duration_s=duration)
        print(kernel_difference(speed, duration_s=duration), flush=True)
    elif args.quick:
        rows = study_rows(speeds=args.speeds or (400.0,), rigs=tuple(args.rigs or ("default",)), duration_s=2.0,
                          spin_ups=(1.0,))
    else:
        rows = [row for seed in (args.seeds or (0,))
                for row in study_rows(speeds=args.speeds or SPEEDS_DEG_S, rigs=tuple(args.rigs or RIGS), seed=seed)]
    if args.studies:
        rows = [row for row in rows if row[0]["study"] in args.studies]
    if args.variants:
        rows = [row for row in rows if row[0]["variant"].split(", seed ")[0] in args.variants]
    if args.paths:
        rows = [row for row in rows if row[0]["path"] in args.paths]
    if args.workers == 1:
        results = []
        for row in rows:
            results.append(run_row(row))
            print(format_table(results[-1:]).split("\n")[-1], flush=True)
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            results = list(pool.map(run_row, rows))
    table = format_table(results)
    print(table)
    if args.out:
        atomic_write(args.out, table + "\n")
    return 0


if __name__ == "__main__":
    exit_command(main())
