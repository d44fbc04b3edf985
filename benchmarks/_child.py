"""The one way the benchmarks start a child process: the repository first on its ``PYTHONPATH``,
and for the benchmarks that measure themselves in a fresh process, ``python -m MODULE --child
ARGS`` whose last JSON line of standard output is its result; and the one way a process's peak
memory is measured (:func:`peak_rss_mib`, :func:`run_module_measured`).

Why not ``ru_maxrss``: on Linux a program started by ``exec`` keeps the peak of the process it
replaced, and a child of ``subprocess`` is a copy of its parent until then, so its ``ru_maxrss``
(``RUSAGE_SELF`` in the child, ``os.wait4`` in the parent) is at least the parent's own peak.
Measured here: a parent holding 827 MiB starts a bare Python whose ``ru_maxrss`` says 827 MiB and
whose ``VmHWM`` says 13 MiB. In ``python -m benchmarks`` every child reported the 1431 MiB its
parent had reached.
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["REPO", "child_env", "peak_rss_mib", "run_child", "run_module_measured"]

#: The repository's root (the folder of ``benchmarks/``, ``models/`` and the other packages).
REPO = Path(__file__).resolve().parents[1]


def child_env(**variables):
    """This process's environment with :data:`REPO` first on ``PYTHONPATH`` and ``variables`` set."""
    env = dict(os.environ, **variables)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else "")
    return env


def run_child(module, *args, timeout=1800):
    """Run ``python -m MODULE --child ARGS`` in :data:`REPO` and return the last line of its standard
    output that is a JSON object.

    Raises
    ------
    RuntimeError
        Where the child fails or prints no JSON object: the last line of what it printed.
    """
    completed = subprocess.run([sys.executable, "-m", module, "--child", *map(str, args)], cwd=REPO, env=child_env(),
                               capture_output=True, text=True, timeout=timeout)
    lines = [line for line in completed.stdout.splitlines() if line.startswith("{")]
    if completed.returncode != 0 or not lines:
        tail = (completed.stderr or completed.stdout).strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"{module} child {' '.join(map(str, args))} failed: {tail[0]}")
    return json.loads(lines[-1])


def peak_rss_mib():
    """This process's peak resident memory since its program started (MiB).

    Linux: the ``VmHWM`` of ``/proc/self/status`` (the peak of this program's own memory, not
    inherited through ``exec``: see the module's docstring); elsewhere ``ru_maxrss`` (bytes on
    macOS, KiB on the other systems), which may include the parent's peak."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2.0 ** 20 if sys.platform == "darwin" else peak / 1024.0


#: The child of :func:`run_module_measured`: runs the module as ``python -m`` does and writes its
#: own peak memory to the file named by its first argument when it exits (normally or not).
_MEASURED_CHILD = """
import atexit, runpy, sys
from benchmarks._child import peak_rss_mib
record = sys.argv.pop(1)
atexit.register(lambda: open(record, "w").write(repr(peak_rss_mib())))
runpy.run_module(sys.argv.pop(1), run_name="__main__", alter_sys=True)  # sys.argv[0]: the module's file
"""


def run_module_measured(module, *args, timeout=3600):
    """Run ``python -m MODULE ARGS`` in :data:`REPO`, its output discarded; returns (wall time (s),
    its peak memory (MiB, :func:`peak_rss_mib` measured in the child as it exits)).

    Raises
    ------
    RuntimeError
        Where the command fails: its exit code and the last line of its error output.
    """
    with tempfile.TemporaryDirectory() as folder:
        record = os.path.join(folder, "peak_rss_mib")
        command = [sys.executable, "-c", _MEASURED_CHILD, record, module, *map(str, args)]
        start = time.perf_counter()
        completed = subprocess.run(command, cwd=REPO, env=child_env(), stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True, timeout=timeout)
        wall = time.perf_counter() - start
        if completed.returncode != 0:
            tail = completed.stderr.strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"python -m {module} failed (exit {completed.returncode}): {tail[0]}")
        with open(record) as file:
            return wall, float(file.read())
