"""Where Numba keeps the project's compiled kernels: one folder per version of the sources.

Numba's on-disk cache (``@njit(cache=True)``) checks only the source file of the function it
compiled. A kernel that calls a jitted function of another module, or reads a constant of
another module (Numba freezes global values when it compiles), is loaded from the cache as it
was after that other module is edited: the old code runs, silently. (Editing
``models/vision/hough_cpu_votes.py`` left ``models.vision.hough_cpu_compiled``'s cached update
kernel running the old votes.) Numba offers no dependency tracking for its cache, so the
project gives it a folder per version of the sources instead: :func:`configure` points
``NUMBA_CACHE_DIR`` at ``<root>/<digest>``, the digest a hash of every Python file of the
project's packages (:data:`PACKAGES`). Any edit starts a new folder, where the first run
compiles again; an unchanged tree finds its kernels where it left them. The same digest is the
code version stored in every trial's result (:func:`models.loop.trials.code_version`).

``<root>`` is ``NUMBA_CACHE_DIR`` when the environment sets it (a private cache, as
:mod:`benchmarks.cold_start` uses), else the project's cache (``NEURODRONE_CACHE``, default
``.cache`` beside the packages) plus ``numba``. Folders of other versions are removed once they
are :data:`STALE_AFTER_S` old and more than :data:`KEEP_VERSIONS` are there.

The variable is set in the environment before Numba is imported (:mod:`neurodrone_common` calls
:func:`configure` when it is first imported, and each package of the project imports it first),
so that Numba reads it itself, and child processes (the compile-ahead helper, spawned Dask
workers, subprocesses of the tests) inherit it; a child recognises the folder by its name and
keeps it.
"""

import hashlib
import os
import re
import shutil
import sys
import time
from pathlib import Path

__all__ = ["PACKAGES", "KEEP_VERSIONS", "STALE_AFTER_S", "KernelCacheError", "project_root", "cache_root",
           "sources_digest", "project_digest", "kernel_cache_dir", "configure"]

#: The project's packages whose sources make a version of the kernels.
PACKAGES = ("models", "plant", "neurodrone_common", "loihi_constraints")

#: Folders of earlier source versions kept at least [chosen]: 3, so that switching between a few
#: branches does not recompile every time.
KEEP_VERSIONS = 3

#: Age (s) after which a folder beyond :data:`KEEP_VERSIONS` is removed [chosen]: one day, so that
#: no process still running on an older version loses its cache under it.
STALE_AFTER_S = 86400.0

#: Length of the digest in the folder's name (hex digits).
DIGEST_DIGITS = 16

#: A version folder's name: :data:`DIGEST_DIGITS` lowercase hex digits (nothing else is pruned).
_VERSION_NAME = re.compile(f"[0-9a-f]{{{DIGEST_DIGITS}}}")

#: Name of the environment variable Numba reads.
NUMBA_VARIABLE = "NUMBA_CACHE_DIR"


class KernelCacheError(RuntimeError):
    """The kernel cache's folder cannot be chosen (a package's sources cannot be read)."""


def project_root():
    """The folder that holds the project's packages."""
    return Path(__file__).resolve().parents[1]


def cache_root():
    """The project's cache folder: ``NEURODRONE_CACHE``, else ``.cache`` beside the packages."""
    return Path(os.environ.get("NEURODRONE_CACHE", project_root() / ".cache"))


def sources_digest(root=None, packages=PACKAGES):
    """Hex SHA-256 of every ``.py`` file under ``root/<package>`` (paths and contents, sorted by path).

    Parameters
    ----------
    root : path-like, optional
        The folder holding the packages; default :func:`project_root`.
    packages : sequence of str
        Package folders under ``root``.

    Raises
    ------
    KernelCacheError
        Where a package folder is missing or a file cannot be read.
    """
    root = Path(root) if root is not None else project_root()
    digest = hashlib.sha256()
    for package in packages:
        folder = root / package
        if not folder.is_dir():
            raise KernelCacheError(f"sources_digest: package folder {folder} is missing")
        for path in sorted(folder.rglob("*.py")):
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise KernelCacheError(f"sources_digest: cannot read {path} ({exc.strerror})") from None
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(len(data).to_bytes(8, "little"))
            digest.update(data)
    return digest.hexdigest()


def project_digest():
    """The first :data:`DIGEST_DIGITS` hex digits of :func:`sources_digest` of the project, computed
    once per process (the sources as they were then)."""
    global _PROJECT_DIGEST
    if _PROJECT_DIGEST is None:
        _PROJECT_DIGEST = sources_digest()[:DIGEST_DIGITS]
    return _PROJECT_DIGEST


def kernel_cache_dir(environ=None, root=None, packages=PACKAGES):
    """The folder for this version's kernels: ``<base>/<digest>`` (see the module's docstring).

    A ``NUMBA_CACHE_DIR`` whose name is already this version's digest is kept as it is (a child
    process of one that called :func:`configure`).
    """
    environ = os.environ if environ is None else environ
    digest = project_digest() if root is None and packages == PACKAGES else sources_digest(root, packages)[:DIGEST_DIGITS]
    given = environ.get(NUMBA_VARIABLE)
    if given:
        given = Path(given)
        return given if given.name == digest else given / digest
    return cache_root() / "numba" / digest


def _prune(base, keep, now=None):
    """Remove version folders under ``base`` beyond the ``keep`` newest that are older than
    :data:`STALE_AFTER_S` (errors ignored: another process may be removing them too)."""
    now = time.time() if now is None else now
    try:
        folders = [p for p in base.iterdir() if p.is_dir() and _VERSION_NAME.fullmatch(p.name)]
    except OSError:
        return
    folders.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for folder in folders[keep:]:
        try:
            if now - folder.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            continue


def configure():
    """Point Numba's cache at this version's folder (once per process; see the module's docstring).

    Where the folder cannot be created (a read-only install), nothing is set and Numba keeps its
    own default.

    Returns
    -------
    pathlib.Path or None
        The folder; None where nothing was set.
    """
    global _CONFIGURED
    if _CONFIGURED:
        return _CONFIGURED[0]
    folder = kernel_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)  # its age is its last use
    except OSError:  # cannot write there: Numba's own default
        _CONFIGURED = (None,)
        return None
    os.environ[NUMBA_VARIABLE] = str(folder)
    numba_config = sys.modules.get("numba.core.config")
    if numba_config is not None:  # Numba imported before the project: tell it directly as well
        numba_config.CACHE_DIR = str(folder)
    _prune(folder.parent, KEEP_VERSIONS)
    _CONFIGURED = (folder,)
    return folder


#: :func:`project_digest` once computed.
_PROJECT_DIGEST = None

#: ``(folder,)`` once :func:`configure` has run in this process.
_CONFIGURED = ()
