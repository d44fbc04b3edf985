"""Helpers every package of the project shares: one atomic file writer, one command-line parser,
NumPy's pairwise summation compiled (:mod:`neurodrone_common.pairwise_sum`, imported where used: it
compiles with Numba), and the folder of Numba's cache, one per version of the sources
(:mod:`neurodrone_common.kernel_cache`, set when any package of the project is first imported).

This package imports nothing of the project (no ``plant``, ``models`` or ``loihi_constraints``),
so that each of those may use it, the checker included, which must not import the rig or the
networks it checks.
"""

from neurodrone_common import kernel_cache as _kernel_cache

_kernel_cache.configure()  # Numba's cache: one folder per version of the sources

from neurodrone_common.atomic import AtomicFile, atomic_write
from neurodrone_common.cli import ArgumentParser, exit_command

__all__ = ["atomic_write", "AtomicFile", "ArgumentParser", "exit_command"]
