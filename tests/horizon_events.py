"""Test stand-in for the event camera: an ideal half-black disk turning about the image centre.

Each pixel fires one event whenever the horizon line sweeps over it: the pixel is dark while it
lies on the left of the horizon's direction ``d = (cos φ, −sin φ)`` (on screen, row 0 at the top),
so the half-line along ``+d`` turns its pixels brighter (ON) when ``φ`` grows and darker (OFF)
when it shrinks, and the opposite half-line does the reverse. This follows from the convention
alone, not from the estimators, so the tests can check the estimators against it.
"""

import numpy as np

from plant.angles import wrap_full
from plant.events import make_events

__all__ = ["rotating_horizon_events", "constant_speed"]


def constant_speed(speed_deg_s, angle0_deg=0.0):
    """Angle function φ(t_s) = angle0 + speed·t (deg, unwrapped)."""
    return lambda t_s: angle0_deg + speed_deg_s * np.asarray(t_s, float)


def rotating_horizon_events(angle_fn, duration_s, width=240, height=180, step_us=20, noise_rate_hz=0.0, seed=0):
    """Events of an ideal turning horizon, one per pixel and crossing.

    Parameters
    ----------
    angle_fn : callable
        Unwrapped full angle of the horizon (deg) as a function of time (s); vectorised.
    duration_s : float
        Length of the recording (s).
    width, height : int
        Sensor size (pixels); the disk's centre is the image centre.
    step_us : int
        Sampling of ``angle_fn`` (µs); the angle moves by less than 180° per step.
    noise_rate_hz : float
        Uniform background events over the whole sensor (events per second), random polarity.
    seed : int
        Seed of the noise and of the sub-step jitter.

    Returns
    -------
    events : numpy.ndarray
        Events sorted by time.
    angle_t_us : numpy.ndarray
        Sample times (µs).
    angle_deg : numpy.ndarray
        True full angle at those times (deg, wrapped to (−180, 180]).
    """
    rng = np.random.default_rng(seed)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    yy, xx = np.mgrid[0:height, 0:width]
    xx, yy = xx.ravel(), yy.ravel()
    keep = np.hypot(xx - cx, yy - cy) > 1.5
    xx, yy = xx[keep], yy[keep]
    beta = np.rad2deg(np.arctan2(-(yy - cy), xx - cx)) % 360.0
    order = np.argsort(beta)
    beta, xx, yy = beta[order], xx[order], yy[order]

    t_us = np.arange(0, int(duration_s * 1e6) + step_us, step_us, dtype=np.int64)
    phi = np.asarray(angle_fn(t_us * 1e-6), float)
    xs, ys, ts, ps = [], [], [], []
    for i in range(len(t_us) - 1):
        a0, a1 = phi[i], phi[i + 1]
        delta = a1 - a0
        if delta == 0:
            continue
        for offset, forward in ((0.0, True), (180.0, False)):
            lo, hi = sorted((a0 + offset, a1 + offset))
            idx = _indices_between(beta, lo % 360.0, hi - lo)
            if len(idx) == 0:
                continue
            travelled = (beta[idx] - (a0 + offset)) % 360.0 if delta > 0 else ((a0 + offset) - beta[idx]) % 360.0
            frac = np.clip(travelled / abs(delta), 0.0, 1.0)
            ts.append(t_us[i] + np.rint(frac * step_us).astype(np.int64))
            xs.append(xx[idx])
            ys.append(yy[idx])
            brighter = (delta > 0) == forward
            ps.append(np.full(len(idx), 1 if brighter else 0))
    if noise_rate_hz > 0:
        n = rng.poisson(noise_rate_hz * duration_s)
        xs.append(rng.integers(0, width, n))
        ys.append(rng.integers(0, height, n))
        ts.append(rng.integers(0, int(duration_s * 1e6), n))
        ps.append(rng.integers(0, 2, n))
    if ts:
        x, y, t, p = (np.concatenate(c) for c in (xs, ys, ts, ps))
    else:
        x = y = t = p = np.zeros(0, int)
    order = np.argsort(t, kind="stable")
    events = make_events(x[order], y[order], t[order], p[order])
    return events, t_us, wrap_full(phi)


def _indices_between(sorted_angles, start, span):
    """Indices of angles in [start, start + span) modulo 360 (span < 360)."""
    end = start + span
    if end <= 360.0:
        lo, hi = np.searchsorted(sorted_angles, [start, end])
        return np.arange(lo, hi)
    lo = np.searchsorted(sorted_angles, start)
    hi = np.searchsorted(sorted_angles, end - 360.0)
    return np.concatenate([np.arange(lo, len(sorted_angles)), np.arange(0, hi)])


def static_line_events(angle_deg, rate_hz, t_from_us, t_to_us, seed, width=240, height=180):
    """Events at random points of a static line through the centre, at uniform random times in
    ``[t_from_us, t_to_us)`` (µs), ``rate_hz`` events per second, random polarities."""
    rng = np.random.default_rng(seed)
    n = int(rate_hz * (t_to_us - t_from_us) * 1e-6)
    a = np.deg2rad(angle_deg)
    s = rng.uniform(-160.0, 160.0, 3 * n)
    x = np.rint((width - 1) / 2.0 + s * np.cos(a))
    y = np.rint((height - 1) / 2.0 - s * np.sin(a))
    inside = (x >= 0) & (x < width) & (y >= 0) & (y < height)
    x, y = x[inside][:n], y[inside][:n]
    t = np.sort(rng.integers(t_from_us, t_to_us, len(x)))
    return make_events(x, y, t, rng.integers(0, 2, len(x)))
