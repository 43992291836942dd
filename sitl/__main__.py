"""``python -m sitl``: run one simulated vehicle (see :mod:`sitl.cli`)."""

import sys

from sitl.cli import main

sys.exit(main())
