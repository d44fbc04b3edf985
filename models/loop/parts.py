"""The objects one closed-loop run couples (:class:`LoopParts`) and their builder from the
project's modules (:func:`build_parts`): the dual-copter, the disk, the encoders, the camera, the
vision path and the controller of a :class:`models.loop.config.ClosedLoopConfig`.
"""

from dataclasses import dataclass, field

import numpy as np

from models.loop.paths import (CpuVisionPath, EncoderFeedbackPath, PdControllerAdapter, SpikingPdAdapter,
                               SpikingVisionPath)

__all__ = ["LoopParts", "build_parts"]


@dataclass
class LoopParts:
    """The objects one run couples.

    Attributes
    ----------
    drone : object
        ``step(u, duration_s) -> (t_s, roll_deg)`` and ``roll_deg`` (°); the project's
        :class:`plant.dualcopter.DualCopter` is stepped with its ``step_into`` (same numbers).
    disk : object
        ``angle_deg(t_s)`` (°, continuous).
    drone_encoder, disk_encoder : object
        ``read(angle_deg) -> measured angle (°)``.
    camera : object or None
        ``events_until(t_us, angle_deg) -> events`` (None on the encoder path).
    vision : object
        A vision path (:class:`CpuVisionPath`, :class:`SpikingVisionPath`,
        :class:`EncoderFeedbackPath` or a stand-in with the same methods).
    controller : object
        ``command(error_deg, rate_deg_s) -> u``.
    networks : list of brian2.Network
        Spiking networks whose objects the loop's Network runs (empty for none).
    """

    drone: object
    disk: object
    drone_encoder: object
    disk_encoder: object
    camera: object
    vision: object
    controller: object
    networks: list = field(default_factory=list)


def _seeds(seed, n):
    """``n`` independent integer seeds derived from ``seed``."""
    return [int(s) for s in np.random.SeedSequence(int(seed)).generate_state(n)]


def build_parts(config, record_spikes=False):
    """Build the rig, the vision path and the controller of ``config`` from the project's modules.

    Parameters
    ----------
    config : ClosedLoopConfig
    record_spikes : bool
        On the ``"snn"`` path, keep every memory-layer spike of the run (:class:`SpikingVisionPath`);
        default False (bounded memory, the same results).

    Returns
    -------
    LoopParts
    """
    from plant.dualcopter import DualCopter
    from plant.encoders import Encoder

    seed_camera, seed_drone_enc, seed_disk_enc, seed_net, seed_thrust = _seeds(config.seed, 5)
    drone = DualCopter(extra_mass_kg=float(config.extra_mass_kg), roll0_deg=float(config.roll0_deg),
                       rate0_deg_s=float(config.rate0_deg_s), disturbances=config.disturbances,
                       noise_seed=seed_thrust)
    disk = config.disk.build()
    if config.disk.kind != "set_point":  # (a set point is the encoder path's reference, not a disk)
        disk = config.disturbances.rippling(disk)
    drone_encoder = Encoder(seed=seed_drone_enc)
    disk_encoder = Encoder(seed=seed_disk_enc)
    networks = []
    camera = None
    if config.path in ("cpu", "snn"):
        from plant.camera import EventCamera

        camera_params = config.disturbances.camera_parameters(config.camera_parameters())
        if config.disturbances.misalignment_on or config.disturbances.vibration_on:
            from plant.disturbances import CameraOnMisalignedRig

            camera = CameraOnMisalignedRig(EventCamera(camera_params, seed=seed_camera, horizon_through_centre=False),
                                           disk, config.disturbances.rig_geometry(), vibration=config.disturbances)
        else:
            camera = EventCamera(camera_params, seed=seed_camera)
        width = int(getattr(camera_params, "width", 240))
        height = int(getattr(camera_params, "height", 180))
    if config.path == "cpu":
        from models.vision.hough_cpu import cpu_estimator

        vision = CpuVisionPath(cpu_estimator(width, height), usb_latency_us=round(config.cpu_event_latency_s * 1e6),
                               processing_us=round(config.cpu_processing_s * 1e6))
    elif config.path == "snn":
        from models.vision.hough_snn import SpikingHoughNetwork

        snn = SpikingHoughNetwork(width=width, height=height, params=config.hough_parameters())
        networks.append(snn.network)
        vision = SpikingVisionPath(snn, record_spikes=record_spikes, rate_reading=config.snn_rate,
                                   unwrap=config.snn_unwrap, gyro=drone)
    else:
        vision = EncoderFeedbackPath(drone, drone_encoder, disk)
    kp, kd = config.gains
    if config.controller == "pd":
        from models.control.controller_cpu import CpuPD

        controller = PdControllerAdapter(CpuPD(kp=kp, kd=kd))
    else:
        from models.control import controller_snn

        snn_pd = controller_snn.build_controller_network(
            controller_snn.ControllerParameters(kp=kp, kd=kd), adaptive=True, record=False)
        networks.append(snn_pd.network)
        controller = SpikingPdAdapter(snn_pd)
    return LoopParts(drone=drone, disk=disk, drone_encoder=drone_encoder, disk_encoder=disk_encoder,
                     camera=camera, vision=vision, controller=controller, networks=networks)
