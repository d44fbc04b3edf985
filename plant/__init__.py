"""The rig in software: the dual-copter, the disk, the encoders and the DVS event camera.

Angle convention of the whole project: degrees, counter-clockwise from the image's +x axis
(columns to the right) as seen on screen, with image row 0 at the top. A horizon's full angle in
(-180°, 180°] has the dark half of the disk on its left (left of the direction vector, as seen on
screen).
"""

import neurodrone_common  # noqa: F401  (first: it sets Numba's cache folder, neurodrone_common.kernel_cache)
