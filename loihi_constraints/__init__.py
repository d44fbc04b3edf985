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

from .errors import LoihiConstraintError, LoihiUsageError

__all__ = ["check", "CheckResult", "LoihiConstraintError", "LoihiUsageError"]


def __getattr__(name):
    """``check`` and ``CheckResult`` from :mod:`loihi_constraints.checker`, imported at their first use.

    The compiled engines import :mod:`loihi_constraints.compartment` (the compartment they run)
    at every closed-loop trial's start, and this package with it; the checker's own imports
    (the mapper's graph library, the Brian2 reader: 0.1-0.25 s) are left to the processes that
    check a network.
    """
    if name in ("check", "CheckResult"):
        from . import checker

        return getattr(checker, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
