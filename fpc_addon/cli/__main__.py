"""``python -m fpc.fpc_addon.cli COMMAND ...``: the ``fpc`` command line (used by background jobs)."""

import sys

from .main import main

sys.exit(main())
