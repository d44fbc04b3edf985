"""The parameters of the spiking Hough network (:mod:`models.vision.hough_snn`), each with its source.

[paper] = Vitale et al. 2021; [chosen] = not given there, picked here for the stated reason.
"""

import math
from dataclasses import dataclass, field, fields

import brian2 as b2
import numpy as np

from models.errors import ModelError

__all__ = ["HoughNetworkError", "HoughParameters", "CLEANUP_RULES", "HOUGH_DECAY_READINGS", "INPUT_SPIKES"]


class HoughNetworkError(ModelError, ValueError):
    """Bad input to the spiking Hough network; the message names the object, the quantity, the
    value and the limit, e.g. ``SpikingHoughNetwork.feed: event x = 250 px is outside the sensor
    (width 240 px)``."""


def _default_dt():
    return 50 * b2.us


#: The clean-up rules of :class:`HoughParameters` (``cleanup_rule``).
CLEANUP_RULES = ("ruler", "evidence")
#: The readings of the Hough layer's "decay time of 3 timesteps" (``hough_decay_reading``).
HOUGH_DECAY_READINGS = ("voltage", "current")
#: The input spike codes of :class:`HoughParameters` (``input_spikes``).
INPUT_SPIKES = ("graded", "binary")


@dataclass(frozen=True)
class HoughParameters:
    """Every parameter of the spiking Hough network, with its source.

    [paper] = Vitale et al. 2021; [chosen] = not given there, picked here for the stated reason.

    Attributes
    ----------
    dt : brian2.Quantity
        Time step, 50 µs [paper]. Must be a whole number of µs.
    downsample_shift : int
        Right shift of the event coordinates into the input layer, 2 (a factor of 4) [paper].
    n_theta : int
        Hough angles over [-90°, 90°), 90 (2° apart) [paper]. θ_k = -90° + 2°·k [chosen: a
        half-open grid covers every orientation once, θ = ±90° being the same lines].
    n_r : int
        r bins, 40 [paper: 10-px bins over (-200, 200)].
    r_bin_px : float
        Width of an r bin in full-resolution pixels, 10 [paper]. r is measured from the sensor's
        centre in full-resolution pixels, from the centre of each 4 × 4 input cell [chosen: the paper
        gives 10-px bins over (-200, 200), which fits the full 240 × 180 image (half-diagonal
        150 px), not the 60 × 45 grid (37.5)].
    hough_weight : float
        Weight of an input → Hough synapse ("Wgt"), 1 [chosen: the unit of v; only the
        threshold's ratio to it is given].
    hough_threshold_weights : float
        Hough threshold in weights, 20 [paper]. The compartment spikes when v > 20·w (strictly, as
        Loihi), i.e. 21 coincident events, or fewer spread over the decay.
    hough_decay_steps : float
        Hough decay "of 3 time steps" [paper], read as τ = 3·dt
        (:func:`loihi_constraints.compartment.decay_steps_to_tau`).
    hough_decay_reading : {"voltage", "current"}
        Which of the Hough compartment's two decays "a decay time of 3 timesteps" [paper] sets.
        ``"voltage"`` (default) [chosen: the reading of the original network]: v decays with
        τ = ``hough_decay_steps``·dt, the current lasts one step (Loihi δu = 4096), so a
        compartment fires on 21 coincident events (v > 20·w), about 27 spread evenly over
        150 µs, or 17 per 150 µs sustained. ``"current"`` [other reading of the same sentence]:
        the synaptic current decays with τ = ``hough_decay_steps``·dt into a voltage that
        integrates (``hough_voltage_decay_steps`` None) or leaks with its own τ; one event then
        adds w/(1 - e^(-1/3)) ≈ 3.53·w to an integrating v in all. The compiled engine
        (:mod:`models.engine.fast_vision`) executes the voltage reading only; the current reading runs
        on Brian2.
    hough_voltage_decay_steps : float or None
        ``"current"`` reading only: τ of the voltage in steps, None for an integrator (Loihi
        δv = 0) [chosen: the second reading of the paper's sentence, "a current that decays over the 3 steps into an
        integrating voltage"; a number gives the leaky variant].
    hough_refractory_steps : int
        Silent steps after a Hough spike, counting its own step, 1 [chosen: the shortest Loihi
        allows; the paper gives none].
    angle_decay_steps : float
        τ of the read-out, clean-up and memory compartments in steps, 0.05 [chosen: e^(-20) ≈ 2e-9
        of v is left after a step, Loihi δv = 4096, no memory: each step's input alone decides, so
        an inhibited neuron does not stay negative].
    angle_threshold : float
        Threshold of the read-out, clean-up and memory compartments, 0.5 [chosen: half a unit
        weight, so that one unit input fires and any net input <= 0 does not].
    readout_weight : float
        Hough → read-out weight, 1 [chosen: any Hough spike of the θ fires its angle neuron].
    cleanup_rule : {"ruler", "evidence"}
        How the clean-up picks one angle per step, ``"ruler"`` [chosen: the paper's network size
        and speed: 3,870 compartments (and 2,700 input cells) and 0.26 M synapses on 5 Loihi
        cores, Brian2 about as fast as real time and the compiled kernel (:mod:`models.engine.fast_vision`)
        about 0.1 s per simulated s, which the closed loop needs; ``"evidence"`` gives a more
        accurate raw 20 kHz output (measured on the simulated camera from 100 to 1500 °/s: within
        1.0-1.1° of the line, lag included, instead of 2.4-5.2°; below the CPU baseline's error
        from 900 °/s on) at 17 times the synapses (4.34 M; 19,262 compartments; 25 cores of one
        chip) and 7 (Brian2) to 15-25 (kernel) times the CPU time]. ``"ruler"``: a strict
        order among the read-out neurons that fired (:func:`models.vision.hough_geometry.cleanup_connections`);
        ``"evidence"``: the angle with the most votes near it
        (:func:`models.vision.hough_geometry.evidence_cleanup_connections`).
    input_spikes : {"graded", "binary"}
        What one input cell's spike adds to its Hough neurons in a step, ``"graded"`` [chosen: the
        paper's input, each event a vote]: ``w · event_count`` (a spike with a payload: Loihi 2's
        graded spikes, or on Loihi 1 several injections per axon per step); ``"binary"``: ``w``
        once whatever the count (Loihi 1's binary spikes). Either way a cell fires at most once per
        step.
    evidence_half_width : int
        Evidence rule: neighbours on each side whose spikes vote for an angle, 4 (±8°) [chosen: the
        measured half width of a line's cluster of active read-outs (simulated horizon,
        1200 °/s): every angle within about ±4° of the line fires in about 58 % of the steps, 36 %
        at ±8°, 23 % at ±10° (half at about ±9°), so the candidate whose ±8° holds the most spikes
        is the cluster's centre].
    evidence_inner_half_width : int
        Evidence rule: neighbours on each side whose spikes vote twice, 2 (±4°); -1 for none
        [chosen: the measured flat top of a line's cluster, the angles that all fire about equally
        often; the candidates whose ±8° holds the whole cluster tie on those votes alone (in 44 %
        of the steps at 1200 °/s, in all at 100 °/s, five candidates on average), and the second
        vote picks the one centred on it].
    evidence_window_steps : int
        Evidence rule: steps whose spikes vote, 6 (the newest Hough step and 5 read-out steps)
        [chosen: the window's lag, (6 - 1)/2 = 2.5 steps, costs at most a tenth of the 2°
        resolution at the fastest speed of the sweep (1500 °/s · 125 µs = 0.19°); a saturated
        angle, firing in 58 % of the steps, misses all 6 with probability 0.5 %].
    cleanup_excitation, cleanup_inhibition : float
        Ruler: read-out → clean-up, +1 from the same angle, -1 from each better-ranked angle
        [chosen: exactly the best-ranked active angle passes the 0.5 threshold, see
        :func:`models.vision.hough_geometry.cleanup_priority_rank` for the order and why]. Evidence: vote
        level → clean-up (winner), +1 from its own level, -1 from each level above and from each
        better-ranked angle's same level [chosen: exactly the angle with the most votes passes the
        0.5 threshold, the best-ranked among equals].
    memory_input_weight, memory_self_weight, memory_overwrite_inhibition : float
        Ruler: clean-up → memory +1 (same angle) and -2 (all others), memory → itself +1 [chosen:
        the stored angle fires every step on its self-excitation alone (1 > 0.5); a new winner
        fires its memory neuron (1 > 0.5) and silences the old one (1 - 2 < 0.5) in the same step,
        so exactly one memory neuron fires per step once there was an input]. Evidence: the *any*
        neuron (fires with every winner) → every memory -``memory_overwrite_inhibition`` and
        memory → itself +``memory_self_weight``, the same weights; the winner's weight is
        ``evidence_memory_input_weight``.
    evidence_memory_input_weight : float
        Evidence rule: clean-up winner → memory of its angle, +3 [chosen: with the *any* neuron's
        -2 a new winner's memory gets 3 - 2 = 1 > 0.5 and fires, the old one 1 - 2 < 0.5 and stops;
        the memory hears its own angle's winners and one *any* neuron instead of all 7560 winners,
        which keeps it within a Loihi core's 4096 input axons
        (:func:`models.vision.hough_geometry.evidence_memory_connections`)].
    moving_average_samples : int
        Samples of the moving average, 200 [paper].
    output_stride_steps : int
        Steps between smoothed outputs, 20 (20 kHz → 1 kHz) [paper].
    input_buffer_steps : int
        Steps ahead that :meth:`SpikingHoughNetwork.feed` can hold, 64 (3.2 ms) [chosen: a 1 ms
        feed plus a transport delay of up to 2 ms].
    feed_period_steps : int
        Steps between feeds in :func:`estimate_angles_snn`, 20 (1 ms) [chosen: the closed loop's
        command period, so the offline run and the loop share one code path].
    """

    dt: object = field(default_factory=_default_dt)
    downsample_shift: int = 2
    n_theta: int = 90
    n_r: int = 40
    r_bin_px: float = 10.0
    hough_weight: float = 1.0
    hough_threshold_weights: float = 20.0
    hough_decay_steps: float = 3.0
    hough_decay_reading: str = "voltage"
    hough_voltage_decay_steps: object = None
    hough_refractory_steps: int = 1
    angle_decay_steps: float = 0.05
    angle_threshold: float = 0.5
    readout_weight: float = 1.0
    cleanup_rule: str = "ruler"
    input_spikes: str = "graded"
    evidence_half_width: int = 4
    evidence_inner_half_width: int = 2
    evidence_window_steps: int = 6
    cleanup_excitation: float = 1.0
    cleanup_inhibition: float = 1.0
    memory_input_weight: float = 1.0
    memory_self_weight: float = 1.0
    memory_overwrite_inhibition: float = 2.0
    evidence_memory_input_weight: float = 3.0
    moving_average_samples: int = 200
    output_stride_steps: int = 20
    input_buffer_steps: int = 64
    feed_period_steps: int = 20

    def __post_init__(self):
        try:
            dt_us = float(self.dt / b2.us)
        except Exception:
            raise HoughNetworkError(f"HoughParameters.dt: must be a Brian2 time (got {self.dt!r})") from None
        if not (dt_us > 0 and abs(dt_us - round(dt_us)) < 1e-9):
            raise HoughNetworkError(f"HoughParameters.dt: must be a whole number of µs > 0 (got {dt_us:g} µs)")
        if self.hough_decay_reading not in HOUGH_DECAY_READINGS:
            raise HoughNetworkError(f"HoughParameters.hough_decay_reading: must be one of "
                                    f"{', '.join(HOUGH_DECAY_READINGS)} (got {self.hough_decay_reading!r})")
        if self.hough_voltage_decay_steps is not None and not (
                isinstance(self.hough_voltage_decay_steps, (int, float)) and math.isfinite(self.hough_voltage_decay_steps)
                and self.hough_voltage_decay_steps > 0):
            raise HoughNetworkError(f"HoughParameters.hough_voltage_decay_steps: must be None or a finite number > 0 "
                                    f"(got {self.hough_voltage_decay_steps!r})")
        if self.hough_decay_reading == "current" and self.hough_refractory_steps != 1:
            raise HoughNetworkError(f"HoughParameters.hough_refractory_steps: must be 1 with the current reading "
                                    f"(got {self.hough_refractory_steps})")
        if self.cleanup_rule not in CLEANUP_RULES:
            raise HoughNetworkError(f"HoughParameters.cleanup_rule: must be one of {', '.join(CLEANUP_RULES)} "
                                    f"(got {self.cleanup_rule!r})")
        if self.input_spikes not in INPUT_SPIKES:
            raise HoughNetworkError(f"HoughParameters.input_spikes: must be one of {', '.join(INPUT_SPIKES)} "
                                    f"(got {self.input_spikes!r})")
        for name in ("downsample_shift", "n_theta", "n_r", "hough_refractory_steps", "moving_average_samples",
                     "output_stride_steps", "input_buffer_steps", "feed_period_steps", "evidence_half_width",
                     "evidence_window_steps"):
            value = getattr(self, name)
            low = 0 if name in ("downsample_shift", "evidence_half_width") else 1
            if not (isinstance(value, (int, np.integer)) and value >= low):
                raise HoughNetworkError(f"HoughParameters.{name}: must be an integer >= {low} (got {value!r})")
        if self.n_theta % 2:
            raise HoughNetworkError(
                f"HoughParameters.n_theta: must be even (θ and the line 90° away) (got {self.n_theta})")
        if not 1 <= self.hough_refractory_steps <= 63:
            raise HoughNetworkError(
                f"HoughParameters.hough_refractory_steps: must be in 1..63 (Loihi) (got {self.hough_refractory_steps})")
        for name in ("r_bin_px", "hough_weight", "hough_threshold_weights", "hough_decay_steps", "angle_decay_steps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise HoughNetworkError(f"HoughParameters.{name}: must be a finite number > 0 (got {value!r})")
        if 2 * self.evidence_half_width + 1 > self.n_theta:
            raise HoughNetworkError(
                f"HoughParameters.evidence_half_width: must be <= {(self.n_theta - 1) // 2} (n_theta {self.n_theta}) "
                f"(got {self.evidence_half_width})")
        if not (isinstance(self.evidence_inner_half_width, (int, np.integer))
                and -1 <= self.evidence_inner_half_width <= self.evidence_half_width):
            raise HoughNetworkError(
                f"HoughParameters.evidence_inner_half_width: must be an integer in -1..evidence_half_width "
                f"({self.evidence_half_width}) (got {self.evidence_inner_half_width!r})")
        if self.feed_period_steps > self.input_buffer_steps:
            raise HoughNetworkError(
                f"HoughParameters.feed_period_steps: must be <= input_buffer_steps ({self.input_buffer_steps}) "
                f"(got {self.feed_period_steps})")

    @property
    def dt_us(self):
        """Time step in µs (int)."""
        return int(round(float(self.dt / b2.us)))

    @property
    def hough_threshold(self):
        """Hough threshold in v units: ``hough_threshold_weights · hough_weight``."""
        return self.hough_threshold_weights * self.hough_weight

    def as_dict(self):
        """The parameters as plain values (dt in µs), for reports."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["dt"] = self.dt_us
        return out
