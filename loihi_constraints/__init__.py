"""Will a Brian2 network fit a Loihi, and what will its integer arithmetic do to it?

``check(network, board="kapoho_bay_2")`` reads a plain :class:`brian2.Network` (its NeuronGroups
read as Loihi compartments after a change of variables, :mod:`loihi_constraints.brian_reader`;
or built from :func:`loihi_constraints.compartment.lif_group` / :func:`~loihi_constraints.compartment.lif_synapses`)
without running it, places its groups on cores and chips, quantises its parameters, checks every limit of
:mod:`loihi_constraints.chip` and returns the mapping and every finding as data. The integer
execution (:mod:`loihi_constraints.integer`) runs the same network in Loihi's integer arithmetic
beside the floating-point one. Command line: ``python -m loihi_constraints report MODULE:FUNCTION``.
"""

import neurodrone_common  # noqa: F401  (first: it sets Numba's cache folder, neurodrone_common.kernel_cache)

from .checker import CheckResult, check
from .errors import LoihiConstraintError, LoihiUsageError

__all__ = ["check", "CheckResult", "LoihiConstraintError", "LoihiUsageError"]
