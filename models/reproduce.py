"""``python -m models.reproduce``: The paper's figures and tables (the command lives in :mod:`models.experiments.reproduce`)."""

from neurodrone_common.cli import exit_command
from models.experiments.reproduce import main

__all__ = ["main"]

if __name__ == "__main__":
    exit_command(main())
