"""The numbers of the paper (Vitale et al., ICRA 2021) that the experiments put beside their own.

One copy, read by every command that prints them (:mod:`models.experiments.adaptation`,
:mod:`models.experiments.reproduce`).
"""

__all__ = [
    "TABLE_I_SET_POINTS_DEG",
    "TABLE_I_CONTROLLERS",
    "TABLE_I_CONDITIONS",
    "PAPER_TABLE_I",
    "set_point_label",
    "PAPER_TRACKING",
    "PAPER_LATENCY",
]

#: Table I's set points, deg, in the order of its columns (and of the reference trajectory) [paper].
TABLE_I_SET_POINTS_DEG = (20.0, -20.0, 30.0, -30.0, 40.0, -40.0)
#: Table I's controllers: the adaptive spiking PD and the non-adaptive CPU PD [paper].
TABLE_I_CONTROLLERS = ("snn_adaptive", "cpu_pd")
#: Table I's loads: nothing added, and 125 g on one arm [paper].
TABLE_I_CONDITIONS = ("no_weight", "with_weight")


def set_point_label(angle_deg):
    """Key of a set point in the tables: ``"+20"``, ``"-20"``."""
    return f"{angle_deg:+.0f}"


#: Table I, "Accuracy of PD Controllers": RMSE (deg) per set point [paper].
PAPER_TABLE_I = {
    "snn_adaptive": {
        "no_weight": {"+20": 6.9, "-20": 12.3, "+30": 8.2, "-30": 13.2, "+40": 11.4, "-40": 13.9},
        "with_weight": {"+20": 6.9, "-20": 9.9, "+30": 8.6, "-30": 10.8, "+40": 8.5, "-40": 16.0},
    },
    "cpu_pd": {
        "no_weight": {"+20": 6.9, "-20": 7.7, "+30": 8.5, "-30": 9.2, "+40": 9.4, "-40": 11.5},
        "with_weight": {"+20": 22.3, "-20": 21.9, "+30": 19.6, "-30": 20.3, "+40": 20.6, "-40": 19.7},
    },
}

#: What Fig. 5 says (it gives no numbers) [paper].
PAPER_TRACKING = ("Fig. 5 gives no numbers: the Loihi path tracks up to 1200 °/s with a lower error "
                  "than the CPU path at high speed and a higher one at low speed")

#: Latencies and rates of the pipelines [paper].
PAPER_LATENCY = {"snn_event_to_angle_ms": 0.25, "snn_rate_hz": 20000.0, "cpu_rate_hz": 1000.0,
                 "usb_ms": "< 5", "dma_readout_ms": 0.05, "embedded_cpu_readout_ms": 1.5,
                 "plant_delay_ms": "100-150", "command_period_ms": 1.0}
