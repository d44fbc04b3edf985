"""``python -m plant.camera``: record the disk spinning in front of the still drone."""

from neurodrone_common.cli import exit_command
from plant.camera.recording import main

exit_command(main())
