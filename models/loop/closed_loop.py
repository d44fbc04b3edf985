"""The closed loop: the camera sees the disk, the vision estimates the angle, a PD turns the drone.

One long Brian2 ``run()`` drives everything. A :class:`brian2.NetworkOperation` every 1 ms
(``when="start"``, i.e. before the spiking network's own step at the same time) does, at
simulated time t_k:

1. read the vision's estimate of the seen horizon (disk - drone) that is available at t_k;
2. run the controller on it and queue the command; it reaches the motors after the path's
   read-out latency;
3. take the plant one millisecond on, to t_k + 1 ms, switching the command at the queued times;
4. ask the camera for that millisecond's events (the seen horizon along the plant's sub-steps);
5. hand them to the vision: over USB to the host (CPU path: they arrive after
   :data:`USB_LATENCY_S` and are processed at the next 1 ms update, whose result is ready
   :data:`CPU_PROCESSING_S` later), or over AER to the chip (spiking path: each event enters the
   network at the next 50 µs step, during the coming millisecond of the same ``run()``).

The three paths (Methods, "Interfaces, system overview", "SNN Input/Output"):

``"cpu"``
    events over USB → event Hough transform + Kalman filter on the host, every 1 ms → CPU PD with
    K_P 3000, K_D 900 on θ ∈ (-180°, 180°]; the rate is the Kalman filter's.
``"snn"``
    events over AER → spiking Hough network at 50 µs steps → 200-sample moving average (1 kHz) →
    read-out over DMA (≈ 0.05 ms) or the embedded CPU's channel (≈ 1.5 ms) → CPU PD with K_P 2000,
    K_D 600 on θ ∈ (-90°, 90°); the rate is a finite difference of the smoothed estimate.
``"encoder"``
    no vision: the error is the reference (``disk``) minus the drone's encoder, as in the
    paper's adaptive-control experiments (Table I).

The flight controller takes the newest command at each 1 ms tick (:class:`plant.dualcopter.DualCopter`):
a command computed at t_k on the host-only paths is taken at t_k; one read out of the chip
0.05 ms later (DMA) waits for the tick at t_k + 1 ms, and one read out 1.5 ms later (embedded
CPU) for t_k + 2 ms. Then the rig's dead time and motor lag follow.

Either PD can be replaced by the spiking PD of :mod:`models.control.controller_snn` (``controller="snn_pd"``).
The cpu and encoder paths have no spiking network unless the spiking PD is used; their Network
then holds only the network operation, so that there is one loop code path.

The parts are built by :func:`build_parts` from the project's modules; :func:`run_closed_loop`
also takes any objects with the same small interfaces (:class:`LoopParts`), which is how the
tests run the loop with stand-ins.

:mod:`models.loop.config` holds the configuration and the constants, :mod:`models.loop.paths` the
vision paths and the controllers' adapters, :mod:`models.loop.parts` the builder of the parts and
:mod:`models.loop.runner` the runner; this module gathers their public names (documented where
they are defined: it has no ``__all__`` of its own, so that they are not documented twice).
"""

from models.loop.config import (CONTROLLERS, CPU_EVENT_TO_ESTIMATE_S, CPU_HOST_LATENCY_S, CPU_PROCESSING_S,
                                ENCODER_RATE_WINDOW_S, HAND_TURNS, LOOP_PERIOD_US, PAPER_GAINS, PATHS,
                                READOUT_LATENCY_S, SNN_RATE_SPAN_MS, SNN_RATES, USB_LATENCY_S, ClosedLoopConfig,
                                ClosedLoopConfigError, DiskSpec, SetPoint, hand_turn_moves)
from models.loop.parts import LoopParts, build_parts
from models.loop.paths import (CpuVisionPath, EncoderFeedbackPath, PdControllerAdapter, SpikingPdAdapter,
                               SpikingVisionPath)
from models.loop.runner import ClosedLoopResult, run_closed_loop
