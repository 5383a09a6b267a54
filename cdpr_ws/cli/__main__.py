"""Run the CLI as ``python -m cdpr_ws.cli``."""

import sys

from . import main

sys.exit(main())
