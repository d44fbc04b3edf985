"""The latencies and update rates of both pipelines, measured in the simulation (the paper's latency figure).

Short runs at 800 °/s on the CPU path and on the spiking path with both read-outs (DMA and the
embedded CPU), plus the motor plant's command-step delay; ``latency.png``.
"""

import numpy as np

from models.experiments.outputs import pyplot, save_figure
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec
from models.loop.trials import closed_loop_spec

__all__ = ["LATENCY_RUN", "LATENCY_STAGES", "run_latency"]

#: Latency runs [chosen]: 3 s at 800 °/s after a 1 s spin-up, the second half measured.
LATENCY_RUN = {"speed_deg_s": 800.0, "duration_s": 3.0, "spin_up_s": 1.0}


def _latency_spec(ctx, path, readout="dma"):
    config = ClosedLoopConfig(path=path, readout=readout,
                              disk=DiskSpec(speed_deg_s=LATENCY_RUN["speed_deg_s"], spin_up_s=LATENCY_RUN["spin_up_s"]),
                              duration_s=LATENCY_RUN["duration_s"], seed=ctx.seed)
    return closed_loop_spec("latency", config, window_s=1.0, label=f"{path} {readout}", engine=ctx.engine)


def run_latency(ctx):
    """The pipeline's latencies and update rates, measured in the simulation."""
    variants = [("cpu", "dma"), ("snn", "dma"), ("snn", "embedded_cpu")]
    specs = [_latency_spec(ctx, p, r) for p, r in variants]
    results = ctx.sweep(specs, "latency (3 trials)")
    out = {}
    for (path, readout), result in zip(variants, results):
        name = path if path == "cpu" else f"snn_{readout}"
        out[name] = dict(result["summary"]["latencies"])
        out[name]["plant_shift_ms"] = result["summary"]["tracking"]["shift_s"] * 1000.0
    try:
        from plant.dualcopter import measure_command_step_delay

        out["plant_command_step_delay_ms"] = measure_command_step_delay() * 1000.0
    except ImportError:
        out["plant_command_step_delay_ms"] = None
    _figure_latency(ctx, out)
    return out

LATENCY_STAGES = (("event_to_vision_ms", "event → vision (USB / AER)"),
                  ("vision_processing_ms", "vision processing"),
                  ("readout_ms", "read-out to the motors' command"),
                  ("command_period_ms", "command period"))


def _figure_latency(ctx, lat):
    plt = pyplot()
    names = [n for n in ("cpu", "snn_dma", "snn_embedded_cpu") if n in lat]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.2), gridspec_kw={"width_ratios": [3, 1]})
    for row, name in enumerate(names):
        left = 0.0
        for key, label in LATENCY_STAGES:
            value = float(lat[name].get(key) or 0.0)
            ax.barh(row, value, left=left, label=label if row == 0 else None,
                    color={"event_to_vision_ms": "tab:blue", "vision_processing_ms": "tab:green",
                           "readout_ms": "tab:red", "command_period_ms": "tab:gray"}[key])
            left += value
        delay = lat[name].get("estimate_delay_ms")
        if delay is not None and np.isfinite(delay):
            ax.plot([delay], [row], "k|", markersize=18, label="estimate's measured lag" if row == 0 else None)
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("ms (event → motor command)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=3)
    ax.set_title("Latency of the pipelines (measured in the simulation)", fontsize=9)
    rates = [lat[n]["vision_update_rate_hz"] for n in names]
    ax2.barh(range(len(names)), rates, color="tab:purple")
    ax2.set_xscale("log")
    ax2.set_yticks(range(len(names)), [""] * len(names))
    ax2.set_xlabel("vision update rate (Hz)")
    save_figure(fig, ctx.out / "latency.png")
