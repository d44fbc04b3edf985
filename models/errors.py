"""The base of the spiking-network and experiment errors of :mod:`models`.

Each module of :mod:`models` raises its own error type (``HoughNetworkError``,
``ClosedLoopConfigError``, ...), a subclass of :class:`ModelError` and of :class:`ValueError`, so
that a caller can catch every error of the models at once (``except ModelError``) or one module's
alone. Like the rig's (:mod:`plant.errors`) and the checker's (:mod:`loihi_constraints.errors`),
every message names the object, the quantity, the value and the limit.
"""

__all__ = ["ModelError"]


class ModelError(Exception):
    """Base class of the errors raised by :mod:`models`."""
