"""Spiking networks (Brian2), the CPU baseline, the controllers, the closed loop and the experiments."""

import neurodrone_common  # noqa: F401  (first: it sets Numba's cache folder, neurodrone_common.kernel_cache)
