"""``python -m models.vision_accuracy``: Vision accuracy on recorded events (the command lives in :mod:`models.experiments.vision_accuracy`)."""

from neurodrone_common.cli import exit_command
from models.experiments.vision_accuracy import main

__all__ = ["main"]

if __name__ == "__main__":
    exit_command(main())
