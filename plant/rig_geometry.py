"""Where the horizon lies in the image of a rig whose axes are not collinear: the pinhole model.

The ideal rig (:mod:`plant.camera.scene`) has the disk's axis, the roll axis and the optical axis on one
line, so the horizon crosses the image centre at the angle ``disk − roll``. A real rig is
assembled by hand: the disk's axis is offset and tilted from the roll axis, the camera's optical
centre is off the roll axis and its optical axis tilted. This module projects the disk's horizon
through an ideal pinhole camera and returns the line the camera sees, ``(θ, r)``: full angle
(deg, :mod:`plant.angles`) and signed offset from the image centre (px, towards the dark side,
:meth:`plant.camera.scene.DiskScene.signed_distance`).

Frames (right-handed, metres)
-----------------------------
World: ``z`` along the roll axis from the camera towards the disk; ``x``, ``y`` are the image's
``u`` (right) and ``v`` (up) directions of the ideal camera at roll 0. The drone's body turns
about ``z`` by the roll angle (counter-clockwise as seen on screen); the camera is fixed to the
body. The disk turns about its own axis, through ``(dx, dy, D)`` in the direction ``a`` (``z``
tilted by the disk's tilt); its horizon is the line through that point, in the disk's plane, at
the disk angle from the plane's ``e1`` (the world ``x`` projected onto the plane), its dark side
on the left (towards ``e2 = a × e1``). The camera's optical centre is at ``e`` in the body frame
(perpendicular to the roll axis); its axes are the body's, turned by its tilt about an axis in
the body's ``xy`` plane. A point ``p`` in camera coordinates is seen at ``(u, v) = f (p_x, p_y) / p_z``
pixels from the image centre.

With every offset and tilt zero this gives ``θ = disk − roll`` and ``r = 0`` exactly (the
coaxial rig: a drone that co-rotates with the disk sees a frozen image). An offset of the camera
alone leaves the image frozen under co-rotation (the camera turns with the drone about the roll
axis and the horizon turns with the disk about the same axis); an offset or a tilt of the disk's
axis moves the horizon in ``r`` (and, tilted, in ``θ``) once per turn.
"""

import math

import numpy as np

__all__ = ["RigGeometry", "horizon_in_image"]


def _rotation(axis, angle_rad):
    """Rotation matrices about unit ``axis`` (3,) by ``angle_rad`` (array, n): shape (n, 3, 3)."""
    angle = np.atleast_1d(np.asarray(angle_rad, dtype=float))
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    m = np.empty(angle.shape + (3, 3))
    m[..., 0, 0] = c + x * x * t
    m[..., 0, 1] = x * y * t - z * s
    m[..., 0, 2] = x * z * t + y * s
    m[..., 1, 0] = y * x * t + z * s
    m[..., 1, 1] = c + y * y * t
    m[..., 1, 2] = y * z * t - x * s
    m[..., 2, 0] = z * x * t - y * s
    m[..., 2, 1] = z * y * t + x * s
    m[..., 2, 2] = c + z * z * t
    return m


class RigGeometry:
    """The rig's axes as built, and the camera's pinhole.

    Parameters
    ----------
    focal_px : float
        Focal length, pixels.
    disk_distance_m : float
        Distance of the disk's centre from the camera along the roll axis, m.
    disk_offset_m : (float, float)
        Offset ``(dx, dy)`` of the disk's axis from the roll axis, m.
    disk_tilt_rad : float
        Angle between the disk's axis and the roll axis, rad.
    disk_tilt_direction_rad : float
        Direction (from ``x``, counter-clockwise) towards which the disk's axis leans, rad.
    camera_offset_m : (float, float)
        The camera's optical centre in the body frame, off the roll axis, m.
    camera_tilt_rad : float
        Angle between the optical axis and the roll axis, rad.
    camera_tilt_direction_rad : float
        Direction in the body frame of the axis about which the camera is tilted, rad.
    """

    def __init__(self, focal_px, disk_distance_m, disk_offset_m=(0.0, 0.0), disk_tilt_rad=0.0,
                 disk_tilt_direction_rad=0.0, camera_offset_m=(0.0, 0.0), camera_tilt_rad=0.0,
                 camera_tilt_direction_rad=0.0):
        self.focal_px = float(focal_px)
        self.disk_distance_m = float(disk_distance_m)
        self.disk_centre = np.array([disk_offset_m[0], disk_offset_m[1], self.disk_distance_m], dtype=float)
        lean = np.array([math.cos(disk_tilt_direction_rad), math.sin(disk_tilt_direction_rad), 0.0])
        self.disk_axis = math.cos(disk_tilt_rad) * np.array([0.0, 0.0, 1.0]) + math.sin(disk_tilt_rad) * lean
        e1 = np.array([1.0, 0.0, 0.0]) - self.disk_axis[0] * self.disk_axis
        self.e1 = e1 / np.linalg.norm(e1)
        self.e2 = np.cross(self.disk_axis, self.e1)
        self.camera_centre_body = np.array([camera_offset_m[0], camera_offset_m[1], 0.0], dtype=float)
        hinge = np.array([math.cos(camera_tilt_direction_rad), math.sin(camera_tilt_direction_rad), 0.0])
        self.camera_axes_body = _rotation(hinge, camera_tilt_rad)[0]  # columns: camera x, y, z in the body

    def horizon(self, disk_deg, roll_deg, extra_tilt_rad=None, extra_tilt_direction_rad=0.0, extra_offset_m=None,
                extra_offset_direction_rad=0.0):
        """The seen horizon line ``(θ deg, r px)`` for disk and roll angles (arrays, deg).

        Parameters
        ----------
        disk_deg, roll_deg : array_like
            Disk and drone angles, deg (broadcast together).
        extra_tilt_rad : array_like, optional
            A further tilt of the camera at each sample (a vibrating mount), rad, about the body
            axis at ``extra_tilt_direction_rad`` (applied after the camera's own tilt).
        extra_offset_m : array_like, optional
            A further displacement of the optical centre at each sample, m, along the body
            direction ``extra_offset_direction_rad`` (perpendicular to the roll axis).

        Returns
        -------
        theta_deg, offset_px : numpy.ndarray
            The line's full angle (deg, continuous: ``disk − roll`` plus the misalignment's
            small change, not wrapped) and its offset from the image centre (px).
        """
        disk = np.radians(np.asarray(disk_deg, dtype=float))
        roll = np.radians(np.asarray(roll_deg, dtype=float))
        disk, roll = np.broadcast_arrays(disk, roll)
        shape = disk.shape
        disk, roll = disk.ravel(), roll.ravel()
        body = _rotation(np.array([0.0, 0.0, 1.0]), roll)                    # body axes in the world
        axes = body @ self.camera_axes_body                                  # camera axes in the world
        if extra_tilt_rad is not None:
            hinge = np.array([math.cos(extra_tilt_direction_rad), math.sin(extra_tilt_direction_rad), 0.0])
            tilt = np.broadcast_to(np.asarray(extra_tilt_rad, dtype=float), shape).ravel()
            axes = axes @ _rotation(hinge, tilt)
        centre = np.broadcast_to(self.camera_centre_body, (len(roll), 3))
        if extra_offset_m is not None:
            shift = np.broadcast_to(np.asarray(extra_offset_m, dtype=float), shape).ravel()
            along = np.array([math.cos(extra_offset_direction_rad), math.sin(extra_offset_direction_rad), 0.0])
            centre = centre + shift[:, None] * along
        origin = np.einsum("nij,nj->ni", body, centre)                       # optical centre, world
        direction = np.cos(disk)[:, None] * self.e1 + np.sin(disk)[:, None] * self.e2
        dark = -np.sin(disk)[:, None] * self.e1 + np.cos(disk)[:, None] * self.e2
        scale = 0.05 * self.disk_distance_m

        def project(points):
            local = np.einsum("nji,nj->ni", axes, points - origin)           # camera coordinates
            return self.focal_px * local[:, :2] / local[:, 2:3]

        q1 = project(np.broadcast_to(self.disk_centre, direction.shape))
        q2 = project(self.disk_centre + scale * direction)
        q3 = project(self.disk_centre + scale * dark)
        along = q2 - q1
        theta = np.arctan2(along[:, 1], along[:, 0])
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
        flip = np.einsum("ni,ni->n", q3 - q1, normal) < 0.0
        theta = np.where(flip, theta + math.pi, theta)
        normal = np.where(flip[:, None], -normal, normal)
        offset = np.einsum("ni,ni->n", q1, normal)
        # continuous angle: the ideal disk − roll plus the (small) wrapped difference
        ideal = disk - roll
        theta = ideal + np.angle(np.exp(1j * (theta - ideal)))
        return np.degrees(theta).reshape(shape), offset.reshape(shape)


def horizon_in_image(geometry, disk_deg, roll_deg):
    """:meth:`RigGeometry.horizon` as a function."""
    return geometry.horizon(disk_deg, roll_deg)
