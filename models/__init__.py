"""Spiking networks (Brian2), the CPU baseline, the controllers, the closed loop and the experiments."""

from neurodrone_common import kernel_cache as _kernel_cache

_kernel_cache.configure()  # Numba's cache: one folder per version of the sources
