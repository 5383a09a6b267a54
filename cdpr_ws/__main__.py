"""Run the CLI as ``python -m cdpr_ws``."""

import sys

from .cli import main

sys.exit(main())
