"""Table I of the paper: the protocol, its trials and their scores, shared by both commands.

``python -m models.adaptation`` and ``python -m models.reproduce --only table1`` both build their
Table I here: the trials of :func:`protocol_trials`, each run by :func:`trial` (in this process, or
as a resumable sweep of :mod:`models.loop.trials`), put together by :func:`table`.

The protocol [chosen, from the paper's text]: one continuous run per controller and load. The
drone starts at rest at 0°, holds 0° for a lead-in that is not scored (:data:`LEAD_IN_S`) and is
then brought to +20°, −20°, +30°, −30°, +40°, −40° (Table I's columns, in their order), 10 s each,
the adaptive controller's learnt feed-forward term carried from one set point to the next; the
RMSE of a cell is that of the true roll against its set point over its 10 s segment. Why this
reading:

* the experiments section: "a reference trajectory was imposed on the drone to bring it to
  different target angles", one trajectory through several angles;
* the results: the adaptive controller's behaviour "depends on the direction of the perturbation
  relative to the set point, showing the limitation of a simple single-value adaptive term";
  one learnt value limits the controller only when it has to serve several set points in turn;
* the figure of these experiments shows "two trial runs", each at "different target roll angles";
* "The RMSEs were obtained by averaging over runs of 10 seconds each": the 10 s at each set point;
* Table I's CPU row without the weight rises at every column (6.9, 7.7, 8.5, 9.2, 9.4, 11.5), as
  the steps of one trajectory grow (20°, 40°, 50°, …); runs from 0° give about equal cells for +x
  and −x without the weight (ours with ``"separate"``: 4.0, 4.0, 6.0, 6.0, 7.9, 7.9; continuous:
  4.0, 7.9, 9.9, 11.9, 13.9, 16.1).

The other reading, each set point its own 10 s run from rest at 0° with fresh weights (Table I's
"Step" columns), is the protocol ``"separate"`` (``python -m models.adaptation --protocol
separate``): the same trial function, one trial per set point with no lead-in.

Encoder feedback, no vision: both controllers see the same measurements, those of
:class:`models.loop.closed_loop.EncoderFeedbackPath` (the drone's encoder read at 20 kHz, the error
``set point − reading`` and minus the least-squares slope of the readings over 10 ms); the CPU PD
through :func:`models.loop.pd_loop.run_pd_loop`, the spiking PD through
:func:`run_snn_trial`; gains K_P 3000, K_D 900 [chosen: the paper's CPU loop gains; the encoder
experiment's are not stated].
"""

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from models.errors import ModelError
from models.experiments.paper_numbers import (TABLE_I_CONDITIONS as CONDITIONS, TABLE_I_CONTROLLERS as CONTROLLERS,
                                              TABLE_I_SET_POINTS_DEG, set_point_label)

__all__ = [
    "SET_POINTS_DEG",
    "SEGMENT_S",
    "QUICK_SEGMENT_S",
    "LEAD_IN_S",
    "QUICK_LEAD_IN_S",
    "STEADY_WINDOW_S",
    "PROTOCOLS",
    "ENGINES",
    "GAINS",
    "AdaptationError",
    "Trace",
    "schedule",
    "run_cpu_trial",
    "build_controller",
    "run_snn_trial",
    "segment_rmse",
    "steady_state_error",
    "protocol_trials",
    "trial_specs",
    "trial",
    "table",
]

#: The set points, deg, in the order they are visited [paper, Table I].
SET_POINTS_DEG = TABLE_I_SET_POINTS_DEG
#: Time at each set point, s [paper: "runs of 10 seconds"].
SEGMENT_S = 10.0
#: Time at each set point with ``--quick``, s [chosen: long enough to see a transient settle and
#: the adaptation start; 36 s of simulated time per trial instead of 60].
QUICK_SEGMENT_S = 6.0
#: Time the drone holds 0° before the first set point, not scored, s [chosen: 10 s, one segment;
#: the paper does not say how a run starts. A rig is levelled before a run, and the adaptive
#: controller keeps its learnt feed-forward term between set points; without a lead-in the
#: first segment (+20° with the weight) would also contain the adaptation's first few seconds.
#: ``--lead-in 0`` runs the literal schedule.]
LEAD_IN_S = 10.0
#: Lead-in with ``--quick``, s [chosen].
QUICK_LEAD_IN_S = 5.0
#: Last part of each segment over which the steady-state error is averaged, s [chosen].
STEADY_WINDOW_S = 3.0
#: The protocols (module docstring): one run through all set points (default), or one run per set point.
PROTOCOLS = ("continuous", "separate")
#: Engines of the spiking controller (``--engine``): the compiled kernel of
#: :mod:`models.engine.fast_controller` (default; the same spikes and weights, tested) or Brian2's runtime.
ENGINES = ("fast", "brian2")
#: (K_P, K_D) of both controllers, per rad and per rad/s [chosen: the paper's CPU loop gains].
GAINS = (3000.0, 900.0)
#: Folder of the trials in a sweep (:mod:`models.loop.trials`).
EXPERIMENT = "table1"


class AdaptationError(ModelError, ValueError):
    """A bad setting of the experiment; the message names it, its value and the limit."""


@dataclass
class Trace:
    """One trial, one sample per command period (1 kHz).

    Attributes
    ----------
    t_s, roll_deg, set_point_deg, u : numpy.ndarray
        Decision times (s), true roll (deg), set point (deg), command (units of u).
    b_t_s, b_count : numpy.ndarray or None
        B's count at every network step (spiking controller only).
    w_t_s, w_plus, w_minus : numpy.ndarray or None
        FF+ → B and FF− → B weights over time (spiking controller only).
    r_plus_t_s, r_minus_t_s : numpy.ndarray or None
        Spike times of R+ and R−, s.
    wall_s : float
        Wall-clock time of the trial, s.
    """

    t_s: np.ndarray
    roll_deg: np.ndarray
    set_point_deg: np.ndarray
    u: np.ndarray
    b_t_s: object = None
    b_count: object = None
    w_t_s: object = None
    w_plus: object = None
    w_minus: object = None
    r_plus_t_s: object = None
    r_minus_t_s: object = None
    wall_s: float = 0.0

    #: The fields that hold arrays, in the order of the traces file.
    ARRAYS = ("t_s", "roll_deg", "set_point_deg", "u", "b_t_s", "b_count", "w_t_s", "w_plus", "w_minus",
              "r_plus_t_s", "r_minus_t_s")

    def arrays(self):
        """The arrays that are set, by name."""
        return {name: np.asarray(getattr(self, name)) for name in self.ARRAYS if getattr(self, name) is not None}

    @classmethod
    def from_arrays(cls, arrays, wall_s=0.0):
        """The trace of :meth:`arrays`' output."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: np.asarray(v) for k, v in arrays.items() if k in names}, wall_s=wall_s)


def schedule(set_points_deg, segment_s, lead_in_s=0.0):
    """The set-point schedule: 0° for ``lead_in_s``, then each set point for ``segment_s``.

    Returns
    -------
    (models.control.controller_cpu.SetPoints, float)
        The schedule and its length, s.
    """
    from models.control.controller_cpu import SetPoints

    set_points_deg = [float(a) for a in set_points_deg]
    if not set_points_deg:
        raise AdaptationError("adaptation.set_points_deg: must name at least one set point (got none)")
    if not (math.isfinite(segment_s) and segment_s >= 0.01):
        raise AdaptationError(f"adaptation.segment_s: must be >= 0.01 s (got {segment_s!r})")
    if not (math.isfinite(lead_in_s) and lead_in_s >= 0):
        raise AdaptationError(f"adaptation.lead_in_s: must be >= 0 s (got {lead_in_s!r})")
    # switch times on whole microseconds, the clock of the loop (0.2 + 0.4 is 0.6000000000000001 in
    # floats: the step would come one period late)
    times = [round(float(lead_in_s) + k * float(segment_s), 6) for k in range(len(set_points_deg))]
    angles = list(set_points_deg)
    if lead_in_s > 0:
        times, angles = [0.0] + times, [0.0] + angles
    return SetPoints(times, angles), float(lead_in_s) + len(set_points_deg) * float(segment_s)


def run_cpu_trial(extra_mass_kg, set_points_deg=SET_POINTS_DEG, segment_s=SEGMENT_S, seed=0, lead_in_s=0.0):
    """The CPU PD (:data:`GAINS`) through :func:`models.loop.pd_loop.run_pd_loop`.

    The schedule is 0° for ``lead_in_s``, then each of ``set_points_deg`` for ``segment_s``.

    Returns
    -------
    Trace
    """
    from models.control.controller_cpu import CpuPD
    from models.loop.pd_loop import run_pd_loop

    plan, duration = schedule(set_points_deg, segment_s, lead_in_s)
    start = time.perf_counter()
    result = run_pd_loop(plan, duration, controller=CpuPD(*GAINS), extra_mass_kg=extra_mass_kg, seed=seed)
    return Trace(t_s=result.t_s, roll_deg=result.roll_deg, set_point_deg=result.target_deg, u=result.u,
                 wall_s=time.perf_counter() - start)


def build_controller(params=None, adaptive=True, engine="fast", record=True):
    """The spiking PD of :mod:`models.control.controller_snn` on ``engine`` (one of :data:`ENGINES`)."""
    if engine not in ENGINES:
        raise AdaptationError(f"build_controller.engine: must be one of {', '.join(ENGINES)} (got {engine!r})")
    if engine == "fast":
        from models.engine.fast_controller import FastPDController

        return FastPDController(params, adaptive=adaptive, record=record)
    from models.control.controller_snn import build_controller_network

    return build_controller_network(params, adaptive=adaptive, record=record)


def run_snn_trial(extra_mass_kg, set_points_deg=SET_POINTS_DEG, segment_s=SEGMENT_S, seed=0, lead_in_s=0.0,
                  params=None, adaptive=True, engine="fast", controller=None):
    """The adaptive spiking PD in one run, coupled to the plant once per command period.

    At each command tick the host reads the command neuron that fired (decoded by Eq. 1), holds
    it on the drone for one period, gives the encoder's readings of the period to the
    :class:`models.loop.closed_loop.EncoderFeedbackPath` (as :func:`models.loop.pd_loop.run_pd_loop`
    does for the CPU PD) and sets its error and rate as the inputs of the next period.
    ``engine`` (:data:`ENGINES`) runs the network on the compiled kernel or on Brian2 (call
    :func:`models.brian_setup.configure_brian` first); ``controller``, when given, is a built
    controller of either engine (or an object with the same methods) to use instead.

    Returns
    -------
    Trace
    """
    from models.loop.closed_loop import EncoderFeedbackPath
    from plant.dualcopter import DualCopter
    from plant.encoders import Encoder

    plan, duration = schedule(set_points_deg, segment_s, lead_in_s)
    if controller is None:
        controller = build_controller(params, adaptive=adaptive, engine=engine)
    drone = DualCopter(extra_mass_kg=extra_mass_kg)
    path = EncoderFeedbackPath(drone, Encoder(seed=seed, params=drone.params), plan)
    period = drone.params.command_period_s
    n_periods = int(round(duration / period))
    out = {k: np.zeros(n_periods) for k in ("t", "roll", "sp", "u")}
    deg = math.pi / 180.0
    tick = [0]

    def set_input():
        error, rate = path.read(round(drone.time_s * 1e6))
        controller.set_input(error * deg, 0.0 if rate is None else rate * deg)  # (no rate from one reading)

    def host():
        k = tick[0]
        if k >= n_periods:
            return
        u = controller.command(default=0.0)
        t_now = drone.time_s
        out["t"][k], out["roll"][k], out["u"][k] = t_now, drone.roll_deg, u
        out["sp"][k] = plan.angle_deg(t_now)
        t_sub, roll_sub = drone.step(u, period)
        path.observe_plant(t_sub[1:], roll_sub[1:])
        set_input()
        tick[0] = k + 1

    set_input()
    controller.add_host_operation(host)
    start = time.perf_counter()
    controller.run(duration)
    b_t, b_count = controller.b_count()
    w_t, w_plus, w_minus = controller.weights()
    r_plus, r_minus = controller.reward_spike_times()
    return Trace(t_s=out["t"], roll_deg=out["roll"], set_point_deg=out["sp"], u=out["u"], b_t_s=b_t,
                 b_count=b_count, w_t_s=w_t, w_plus=w_plus, w_minus=w_minus, r_plus_t_s=r_plus,
                 r_minus_t_s=r_minus, wall_s=time.perf_counter() - start)


def segment_rmse(trace, set_points_deg, segment_s, lead_in_s=0.0):
    """RMSE (deg) of the true roll against the set point over each segment: {"+20": ..., ...}."""
    result = {}
    for k, angle in enumerate(set_points_deg):
        start = lead_in_s + k * segment_s
        mask = (trace.t_s >= start - 1e-9) & (trace.t_s < start + segment_s - 1e-9)
        result[set_point_label(angle)] = float(np.sqrt(np.mean((trace.roll_deg[mask] - angle) ** 2)))
    return result


def steady_state_error(trace, set_points_deg, segment_s, lead_in_s=0.0, window_s=STEADY_WINDOW_S):
    """Mean of roll − set point over the last ``window_s`` of each segment, deg."""
    result = {}
    window_s = min(window_s, segment_s / 2)
    for k, angle in enumerate(set_points_deg):
        end = lead_in_s + (k + 1) * segment_s
        mask = (trace.t_s >= end - window_s - 1e-9) & (trace.t_s < end - 1e-9)
        result[set_point_label(angle)] = float(np.mean(trace.roll_deg[mask] - angle))
    return result


# --- the protocol as trials ---------------------------------------------------------------------
def protocol_trials(protocol="continuous", quick=False, seed=0, engine="fast", set_points_deg=SET_POINTS_DEG,
                    segment_s=None, lead_in_s=None):
    """The trials of Table I: one parameter dict per run of :func:`trial`.

    Parameters
    ----------
    protocol : {"continuous", "separate"}
        :data:`PROTOCOLS` (module docstring).
    quick : bool
        Segments of :data:`QUICK_SEGMENT_S` (lead-in :data:`QUICK_LEAD_IN_S`) instead of
        :data:`SEGMENT_S` (:data:`LEAD_IN_S`).
    seed : int
        Seed of the drone's encoder.
    engine : {"fast", "brian2"}
        Engine of the spiking controller (:data:`ENGINES`).
    set_points_deg : sequence of float
        Set points (default the paper's six).
    segment_s, lead_in_s : float, optional
        Time per set point and at 0° before the first (override ``quick``); the ``"separate"``
        protocol has no lead-in unless one is given.

    Returns
    -------
    list of dict
        ``controller``, ``condition``, ``extra_mass_kg``, ``set_points_deg``, ``segment_s``,
        ``lead_in_s``, ``seed`` (and ``engine`` for the spiking controller): JSON parameters.
    """
    from plant.rig import PAPER_EXTRA_MASS_KG

    if protocol not in PROTOCOLS:
        raise AdaptationError(f"table1.protocol: must be one of {', '.join(PROTOCOLS)} (got {protocol!r})")
    if engine not in ENGINES:
        raise AdaptationError(f"run_experiment.engine: must be one of {', '.join(ENGINES)} (got {engine!r})")
    segment_s = (QUICK_SEGMENT_S if quick else SEGMENT_S) if segment_s is None else float(segment_s)
    if lead_in_s is None:
        lead_in_s = 0.0 if protocol == "separate" else (QUICK_LEAD_IN_S if quick else LEAD_IN_S)
    set_points_deg = [float(a) for a in set_points_deg]
    schedule(set_points_deg, segment_s, float(lead_in_s))  # refuses a bad schedule before anything runs
    runs = [set_points_deg] if protocol == "continuous" else [[a] for a in set_points_deg]
    masses = {"no_weight": 0.0, "with_weight": PAPER_EXTRA_MASS_KG}
    trials = []
    for controller in CONTROLLERS:
        for condition in CONDITIONS:
            for points in runs:
                params = {"controller": controller, "condition": condition, "extra_mass_kg": masses[condition],
                          "set_points_deg": points, "segment_s": segment_s, "lead_in_s": float(lead_in_s),
                          "seed": int(seed)}
                if controller == "snn_adaptive":
                    params["engine"] = engine
                trials.append(params)
    return trials


def trial_label(params):
    """Short description of a trial (for progress lines and the sweep's bar)."""
    points = ", ".join(f"{a:+g}°" for a in params["set_points_deg"])
    return f"{params['controller']} {params['condition']} {points}"


def trial_specs(trials):
    """The :class:`models.loop.trials.TrialSpec` of each of :func:`protocol_trials`' trials (runner :func:`trial`)."""
    from models.loop.trials import TrialSpec

    return [TrialSpec(experiment=EXPERIMENT, runner="models.experiments.table1:trial", params=dict(p),
                      sim_seconds=p["lead_in_s"] + len(p["set_points_deg"]) * p["segment_s"], label=trial_label(p))
            for p in trials]


def run_trace(params):
    """The :class:`Trace` of one trial of :func:`protocol_trials`."""
    args = (float(params["extra_mass_kg"]), tuple(params["set_points_deg"]), float(params["segment_s"]),
            int(params["seed"]), float(params["lead_in_s"]))
    if params["controller"] == "cpu_pd":
        return run_cpu_trial(*args)
    if params["controller"] == "snn_adaptive":
        from models.brian_setup import configure_brian

        configure_brian()  # in a sweep's worker too (either engine builds Brian2's description)
        return run_snn_trial(*args, engine=params.get("engine", "fast"))
    raise AdaptationError(f"table1.trial.controller: must be one of {', '.join(CONTROLLERS)} "
                          f"(got {params['controller']!r})")


def score(trace, params):
    """The summary of one trial: RMSE and steady-state error per set point (deg), wall time (s)."""
    points, segment, lead_in = params["set_points_deg"], params["segment_s"], params["lead_in_s"]
    return {"rmse_deg": segment_rmse(trace, points, segment, lead_in),
            "steady_state_error_deg": steady_state_error(trace, points, segment, lead_in),
            "wall_s": float(trace.wall_s), "sim_s": float(len(trace.t_s) / 1000.0)}


def trial(params):
    """Runner of one Table I trial (:mod:`models.loop.trials`): ``(summary, arrays)`` of :func:`score`
    and :meth:`Trace.arrays`."""
    trace = run_trace(params)
    return score(trace, params), trace.arrays()


def table(trials, summaries):
    """Table I from the trials' summaries, in the layout of ``python -m models.adaptation``'s ``results.json``.

    Parameters
    ----------
    trials : list of dict
        :func:`protocol_trials`.
    summaries : list of dict
        :func:`trial`'s summaries, one per trial, in the same order.

    Returns
    -------
    dict
        ``rmse_deg`` and ``steady_state_error_deg`` (``{controller: {condition: {"+20": ...}}}``),
        ``rmse_ratio_with_to_without`` (per set point) and ``mean_rmse_ratio_with_to_without``.
    """
    if len(trials) != len(summaries):
        raise AdaptationError(f"table1.table: {len(summaries)} summaries for {len(trials)} trials")
    rmse = {c: {k: {} for k in CONDITIONS} for c in CONTROLLERS}
    offset = {c: {k: {} for k in CONDITIONS} for c in CONTROLLERS}
    wall = {}
    for params, summary in zip(trials, summaries):
        c, k = params["controller"], params["condition"]
        rmse[c][k].update(summary["rmse_deg"])
        offset[c][k].update(summary["steady_state_error_deg"])
        wall[f"{c}/{k}"] = wall.get(f"{c}/{k}", 0.0) + float(summary.get("wall_s", 0.0))
    ratio = {c: {lab: rmse[c]["with_weight"][lab] / rmse[c]["no_weight"][lab] for lab in rmse[c]["no_weight"]}
             for c in CONTROLLERS}
    mean_ratio = {c: float(np.mean(list(ratio[c].values()))) for c in CONTROLLERS}
    return {"rmse_deg": rmse, "steady_state_error_deg": offset, "rmse_ratio_with_to_without": ratio,
            "mean_rmse_ratio_with_to_without": mean_ratio, "wall_s": wall}


def differences_from_paper(protocol="continuous"):
    """Why our cells differ from the paper's, as sentences."""
    if protocol == "continuous":
        transient = ("each RMSE over a 10 s segment is dominated by its transient, whose size grows with the "
                     "step from the previous set point (20° for +20, then 40°, 50°, 60°, 70°, 80°), so our "
                     "RMSE rises along the row, while the paper's rows are flatter.")
    else:
        transient = ("each RMSE over a 10 s run from rest at 0° is dominated by the step's transient, whose "
                     "size grows with the set point.")
    return [
        "The plant's constants are not published: ours (plant/rig.py) are calibrated to the paper's "
        "~20° offset and 100-150 ms delay, not to Table I, so transients differ; " + transient,
        "The gravity torque of the weight is m g L cos(roll): smaller at ±40° than at ±20°, hence the "
        "CPU's steady-state offset differs between set points.",
        "The spiking controller's 361-value output (20.6 units of u per bin) and input codes (0.5° and "
        "1.33°/s per neuron) quantise the command, causing the small oscillations around the set "
        "point the paper also reports.",
        "The adaptation's parameters (monitoring period, threshold, step size) are ours (see "
        "ControllerParameters); during set-point transients the adaptation also integrates, which "
        "costs some RMSE in the spiking rows without the weight.",
    ]
