"""``python -m hil_plant``: the same as the ``hil-plant`` console script."""
import sys

from hil_plant.cli import main

sys.exit(main())
