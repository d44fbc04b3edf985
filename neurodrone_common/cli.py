"""The project's command-line parser: bad input gives one line ``error: ...`` and exit code 2."""

import argparse
import functools
import gc
import sys

__all__ = ["ArgumentParser", "exit_command", "print_error"]


def print_error(message):
    """Print ``message`` as the one line ``error: ...`` on standard error; return exit code 2."""
    print(f"error: {message}", file=sys.stderr)
    return 2


def exit_command(code):
    """End a finished command's process with exit ``code``, without the interpreter's last garbage
    collection of everything it imported.

    At exit CPython collects every object still tracked by its garbage collector: after Brian2's
    import (SymPy, Matplotlib, Numba) that pass alone took 0.45 s of a 1.9 s process here, and
    0.6 s at the end of ``python -m models.reproduce --only tracking`` (measured with and without
    it), time after the last result is written. :func:`gc.freeze` moves those objects out of
    the collector's reach first; the process's memory is returned to the system at exit either
    way. Everything a command writes is written and closed before it returns (the atomic
    writers close their files), the standard streams are flushed here, and the ``atexit``
    handlers (logging, Dask, temporary folders) still run.

    Parameters
    ----------
    code : int or None
        The exit code (``main()``'s return value).
    """
    sys.stdout.flush()
    sys.stderr.flush()
    gc.freeze()
    raise SystemExit(code)


class ArgumentParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line, never a usage block.

    Parameters
    ----------
    *args, **kwargs
        As :class:`argparse.ArgumentParser`.
    error_type : type of Exception, optional
        Where a command's ``main`` reports bad input itself (returning 2 rather than exiting),
        argparse's errors are raised as ``error_type(message)`` for it to catch. By default the
        parser prints ``error: MESSAGE`` and exits with code 2 (:class:`SystemExit`).
    """

    def __init__(self, *args, error_type=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.error_type = error_type

    def add_subparsers(self, **kwargs):
        """As :meth:`argparse.ArgumentParser.add_subparsers`; the sub-commands report errors the same way."""
        kwargs.setdefault("parser_class", functools.partial(type(self), error_type=self.error_type))
        return super().add_subparsers(**kwargs)

    def error(self, message):
        """Report bad input: raise ``error_type(message)``, or print one line and exit with code 2."""
        if self.error_type is not None:
            raise self.error_type(message)
        print_error(message)
        raise SystemExit(2)
