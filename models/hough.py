"""``python -m models.hough``: Horizon angle of an event file (the command lives in :mod:`models.vision.hough_file`)."""

from neurodrone_common.cli import exit_command
from models.vision.hough_file import main

__all__ = ["main"]

if __name__ == "__main__":
    exit_command(main())
