"""One compiled engine for every network the Loihi checker reads as compartments.

Brian2 stays the definition of a network; this package runs it on one Numba kernel
(:mod:`~models.engine.generic.kernel`, compiled once for every network) instead of a kernel per
network. :func:`~models.engine.generic.engine.compile_network` admits the network
(:func:`models.engine.common.admit`: the checker's reading, plus the objects the engine
executes), translates Brian2's own statements of each object
(:mod:`~models.engine.generic.translate`) and returns a
:class:`~models.engine.generic.engine.GenericNetwork`, whose ``run`` returns every group's
spikes, equal spike for spike to Brian2's NumPy target on the same input
(``tests/test_generic_engine.py``).

Use::

    from models.engine.generic import compile_network
    engine = compile_network(network, namespace=namespace)     # a brian2.Network, not yet run
    spikes = engine.run(0.1, inputs={"poissongroup": (i, t)})   # {group name: (indices, times_s)}

What it cannot run it refuses with :class:`~models.engine.common.GenericEngineError`
naming the object and the term.
"""

# The public names, documented where they are defined (no __all__: the API reference would list
# them twice and its cross-references would be ambiguous).
from .engine import GenericNetwork, compile_network  # noqa: F401
from models.engine.common import GenericEngineError  # noqa: F401
