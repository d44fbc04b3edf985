"""``python -m plant.camera``: record the disk spinning in front of the still drone."""

import sys

from plant.camera.recording import main

sys.exit(main())
