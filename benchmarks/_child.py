"""The one way the benchmarks start a child process: the repository first on its ``PYTHONPATH``,
and for the benchmarks that measure themselves in a fresh process, ``python -m MODULE --child
ARGS`` whose last JSON line of standard output is its result."""

import json
import os
import subprocess
import sys
from pathlib import Path

__all__ = ["REPO", "child_env", "run_child"]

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
