"""``python -m autopilot``: the same as the ``autopilot`` console script."""
import sys

from autopilot.cli import main

sys.exit(main())
