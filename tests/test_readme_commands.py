"""Every command of README.md's table answers ``--help``: the module exists, its parser builds,
and its usage line names the command as the README does. Quick runs of each are tested beside
their modules (tests/test_reproduce_cli.py, test_hough_cli.py, test_camera.py,
test_vision_accuracy.py, test_adaptation.py, test_loihi_plain_brian2.py, test_rate_study.py)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_modules():
    """The ``python -m MODULE`` of each row of the README's command table, in order, once each."""
    modules = []
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        match = re.match(r"\| `python -m ([\w.]+)", line)
        if match and match.group(1) not in modules:
            modules.append(match.group(1))
    return modules


def test_the_readme_lists_the_promised_commands():
    assert readme_modules() == ["models.reproduce", "models.loop.rate_study", "plant.camera", "models.hough", "models.vision_accuracy",
                                "models.adaptation", "loihi_constraints", "benchmarks"]


@pytest.mark.parametrize("module", readme_modules())
def test_each_readme_command_answers_help(module):
    done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith(f"usage: python -m {module} ") and "Traceback" not in done.stderr
