"""``python -m loihi_constraints report MODULE:FUNCTION``: see :mod:`loihi_constraints.cli`."""

from neurodrone_common.cli import exit_command
from .cli import main

exit_command(main())
