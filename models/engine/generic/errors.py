"""The error of the generic compiled engine."""

from models.errors import ModelError

__all__ = ["GenericEngineError"]


class GenericEngineError(ModelError, ValueError):
    """A network, or a part of one, that the generic engine does not run.

    The message names the object (group, synapses, operation), the term that blocks it and why,
    e.g. ``compile_network: network network: the checker finds terms a Loihi compartment cannot
    express, which the engine does not run either: neurongroup: 'v -= 1' (a reset that depends on
    the state; ...)``.
    """
