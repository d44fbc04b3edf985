"""The error of the generic compiled engine."""

from models.errors import ModelError

__all__ = ["GenericEngineError"]


class GenericEngineError(ModelError, ValueError):
    """A network, or a part of one, that the generic engine does not run.

    The message names the object (group, synapses, operation), the term that blocks it and why,
    e.g. ``compile_network: synapses ctrl_ff_plus_b: 'w = clip(w + delta_post, 0, w_max)' writes
    the synaptic variable w during the run (plasticity); the engine runs static synapses only``.
    """
