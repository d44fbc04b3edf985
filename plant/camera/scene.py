"""The scene the event camera sees: a half-black, half-white disk filling the view.

The disk's horizon (the border between its halves) crosses the image centre; the camera is fixed
to the drone and the disk's axis, the roll axis and the optical axis are collinear, so the only
thing that changes in the image is the horizon's angle (disk angle − drone roll angle).

Geometry (the convention of :mod:`plant.angles`)
-------------------------------------------------
Pixel ``(x, y)`` (column, row; row 0 at the top) has its centre at the screen coordinates
``u = x − cx`` (to the right) and ``v = cy − y`` (up), with the image centre
``cx = (width − 1)/2``, ``cy = (height − 1)/2``. A horizon of full angle θ runs along the direction
``(cos θ, sin θ)`` (counter-clockwise from +x as seen on screen) and its dark half lies on its left.
The signed distance of a point from the horizon, positive on the dark side, is

    s = −u sin θ + v cos θ = ρ sin(φ − θ),

where ``(ρ, φ)`` are the pixel centre's polar coordinates (``u = ρ cos φ``, ``v = ρ sin φ``).

Anti-aliasing
-------------
A pixel is a unit square; the fraction of it covered by the dark half is modelled as a linear ramp
one pixel wide across the edge, ``dark_fraction = clip(s + 1/2, 0, 1)``. This is the exact area
coverage for an edge parallel to the pixel's sides and differs from the exact coverage by at most
1/8 of the pixel area at 45°; it makes the intensity change continuously as the edge sweeps a pixel
and, unlike the exact coverage, it can be inverted in closed form (the camera computes exact
threshold-crossing times from it, see :mod:`plant.camera`).

Intensity
---------
Relative irradiance (arbitrary unit, uniform illumination, no lens vignetting):
``I = R_bright + (R_dark − R_bright) · dark_fraction``; the camera works on ``log I``.
"""

from dataclasses import dataclass

import numpy as np

from plant.errors import ParameterError

__all__ = ["DiskScene", "DARK_REFLECTANCE", "BRIGHT_REFLECTANCE", "EDGE_RAMP_WIDTH_PX"]

#: Reflectance of the disk's black half [chosen]: matte black print reflects about 5 %; the lens's
#: veiling glare (light scattered from the white half) adds a few per cent of the mean scene
#: luminance to every pixel, so the black half reaches the pixels as about 10 % of the light.
DARK_REFLECTANCE = 0.10
#: Reflectance of the disk's white half [chosen]: matte white paper or card, about 80 %.
#: The pair gives a log contrast ln(0.8/0.1) = 2.08, about ten 0.2-thresholds per edge passage.
BRIGHT_REFLECTANCE = 0.80
#: Width of the linear anti-aliasing ramp across the edge, pixels (the area of one pixel).
EDGE_RAMP_WIDTH_PX = 1.0


@dataclass(frozen=True)
class DiskScene:
    """The half-black, half-white disk as the camera sees it.

    Parameters
    ----------
    width, height : int
        Sensor size, pixels.
    dark_reflectance, bright_reflectance : float
        Reflectances (relative irradiance at the pixel) of the dark and the bright half;
        ``0 < dark_reflectance < bright_reflectance``.
    """

    width: int = 240
    height: int = 180
    dark_reflectance: float = DARK_REFLECTANCE
    bright_reflectance: float = BRIGHT_REFLECTANCE

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1 or value > 32768:
                raise ParameterError(f"DiskScene.{name}: must be an integer in [1, 32768] pixels (got {value!r})")
        if not (np.isfinite(self.dark_reflectance) and self.dark_reflectance > 0):
            raise ParameterError(f"DiskScene.dark_reflectance: must be > 0 (got {self.dark_reflectance!r})")
        if not (np.isfinite(self.bright_reflectance) and self.bright_reflectance > self.dark_reflectance):
            raise ParameterError(
                "DiskScene.bright_reflectance: must be > dark_reflectance "
                f"{self.dark_reflectance!r} (got {self.bright_reflectance!r})"
            )

    @property
    def centre_xy(self):
        """Image centre ``(cx, cy)`` in pixel coordinates (column, row)."""
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    def pixel_grid(self):
        """Column and row index of every pixel, each of shape ``(height, width)``."""
        return np.meshgrid(np.arange(self.width), np.arange(self.height))

    def polar_coordinates(self, x, y):
        """Polar coordinates of pixel centres about the image centre.

        Parameters
        ----------
        x, y : array_like
            Pixel column and row.

        Returns
        -------
        rho_px : numpy.ndarray
            Distance from the image centre, pixels.
        phi_rad : numpy.ndarray
            Direction, radians, counter-clockwise from +x as seen on screen, in (−π, π].
        """
        cx, cy = self.centre_xy
        u = np.asarray(x, dtype=float) - cx
        v = cy - np.asarray(y, dtype=float)
        return np.hypot(u, v), np.arctan2(v, u)

    def signed_distance(self, angle_deg, x, y, offset_px=0.0):
        """Signed distance of pixel centres from the horizon, pixels, positive on the dark side.

        Parameters
        ----------
        angle_deg : float or array_like
            Horizon full angle(s), degrees; broadcast against ``x`` and ``y``.
        x, y : array_like
            Pixel column and row.
        offset_px : float or array_like, optional
            The horizon's signed distance from the image centre, pixels, along the normal
            ``(−sin θ, cos θ)`` towards the dark side (0: through the centre, the coaxial rig):
            the distance is then ``−u sin θ + v cos θ − offset``.
        """
        cx, cy = self.centre_xy
        theta = np.deg2rad(np.asarray(angle_deg, dtype=float))
        u = np.asarray(x, dtype=float) - cx
        v = cy - np.asarray(y, dtype=float)
        distance = -u * np.sin(theta) + v * np.cos(theta)
        if np.any(np.asarray(offset_px) != 0.0):
            distance = distance - np.asarray(offset_px, dtype=float)
        return distance

    @staticmethod
    def dark_fraction_of_distance(signed_distance_px):
        """Fraction of a pixel covered by the dark half, given its centre's signed distance."""
        return np.clip(np.asarray(signed_distance_px, dtype=float) / EDGE_RAMP_WIDTH_PX + 0.5, 0.0, 1.0)

    def intensity_of_dark_fraction(self, dark_fraction):
        """Relative irradiance of a pixel of which ``dark_fraction`` sees the dark half."""
        return self.bright_reflectance + (self.dark_reflectance - self.bright_reflectance) * np.asarray(dark_fraction)

    def intensity(self, angle_deg, x=None, y=None, offset_px=0.0):
        """Relative irradiance of pixels (or of the whole frame) for a seen horizon angle.

        Parameters
        ----------
        angle_deg : float or array_like
            Seen horizon full angle(s), degrees.
        x, y : array_like, optional
            Pixel columns and rows; default: the whole frame, shape ``(height, width)``.
        offset_px : float or array_like, optional
            The horizon's offset from the image centre, pixels (:meth:`signed_distance`).

        Returns
        -------
        numpy.ndarray
            Intensity, between ``dark_reflectance`` and ``bright_reflectance``.
        """
        if x is None or y is None:
            x, y = self.pixel_grid()
        distance = self.signed_distance(angle_deg, x, y, offset_px)
        return self.intensity_of_dark_fraction(self.dark_fraction_of_distance(distance))

    def log_intensity(self, angle_deg, x=None, y=None, offset_px=0.0):
        """Natural logarithm of :meth:`intensity` (what the DVS pixel responds to)."""
        return np.log(self.intensity(angle_deg, x, y, offset_px))

    def render(self, angle_deg):
        """The frame for one horizon angle: intensity of every pixel, shape ``(height, width)``."""
        return self.intensity(float(angle_deg))
