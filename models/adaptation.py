"""``python -m models.adaptation``: Table I, the controller's adaptation (the command lives in :mod:`models.experiments.adaptation`)."""

from neurodrone_common.cli import exit_command
from models.experiments.adaptation import main

__all__ = ["main"]

if __name__ == "__main__":
    exit_command(main())
