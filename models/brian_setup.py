"""One place that configures Brian2 for the whole project.

Call :func:`configure_brian` before building a network. It chooses the code-generation target and
puts the Cython cache in a project folder (the default, ``~/.cython``, is shared by every project
on the machine; a project folder survives between runs and is easy to clear).
"""

import gc
import os
from contextlib import contextmanager
from pathlib import Path

import brian2

__all__ = ["configure_brian", "use_project_cache", "CACHE_DIR", "collector_frozen"]

#: Cython cache of the project. Override with the environment variable ``NEURODRONE_CACHE``.
CACHE_DIR = Path(os.environ.get("NEURODRONE_CACHE", Path(__file__).resolve().parents[1] / ".cache"))


def configure_brian(target=None):
    """Set Brian2's preferences for this project.

    Parameters
    ----------
    target : {"cython", "numpy"}, optional
        Code-generation target of the runtime device. Default: the environment variable
        ``NEURODRONE_TARGET`` or ``"cython"`` (about six times faster than ``"numpy"`` once
        compiled; the first run compiles for up to a minute, later runs read the cache).

    Returns
    -------
    str
        The target in use.
    """
    target = target or os.environ.get("NEURODRONE_TARGET", "cython")
    if target not in ("cython", "numpy"):
        raise ValueError(f"configure_brian.target: must be 'cython' or 'numpy' (got {target!r})")
    brian2.prefs.codegen.target = target
    use_project_cache()
    return target


def use_project_cache():
    """Set every preference of :func:`configure_brian` but the code-generation target.

    What a network's constructor calls when Brian2 was not configured yet: it must not change a
    target its caller chose (the Loihi checker builds the networks on NumPy, where nothing is
    compiled; resetting it to Cython there compiled every code object, minutes on a cold cache).
    """
    cython_dir = CACHE_DIR / "cython"
    cython_dir.mkdir(parents=True, exist_ok=True)
    brian2.prefs.codegen.runtime.cython.cache_dir = str(cython_dir)
    # Synapse creation is code-generated too; keep it on the same target.
    brian2.prefs.codegen.string_expression_target = "numpy"
    brian2.prefs.logging.file_log = False
    brian2.prefs.logging.std_redirection = False
    # Input groups fire on a count and need no reset: reset=None builds no resetter code object
    # (one less per step), for which Brian2 warns "sets a threshold but neither a reset ...".
    brian2.BrianLogger.suppress_name("only_threshold")


@contextmanager
def collector_frozen():
    """Keep the objects alive now out of the cyclic garbage collector's passes within the block.

    ``brian2.Network.run`` starts with a full ``gc.collect()`` (to warn about objects left out of
    the network). Its cost grows with everything alive in the process: 0.1 s with the vision
    network alone, 0.25 s beside a second of camera events, once per ``run()`` (10-25 % of a 1 s
    run). Inside this block the collector looks only at objects created in it
    (:func:`gc.freeze`); reference counting still frees everything as usual, and the collector
    sees the older objects again when the block ends. Nesting is allowed.
    """
    outermost = gc.get_freeze_count() == 0
    gc.freeze()
    try:
        yield
    finally:
        if outermost:
            gc.unfreeze()
