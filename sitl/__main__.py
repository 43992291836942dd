"""``python -m sitl``: run one simulated vehicle (see :mod:`sitl.cli`).

The exit skips the interpreter's last garbage collection (:func:`gc.freeze`): with
numpy and the MAVLink dialect imported it takes 0.1-0.2 s, and every socket and thread
of the simulation is closed by the time :func:`sitl.cli.main` returns (``atexit``
handlers still run).
"""

import gc
import sys

from sitl.cli import main

code = main()
gc.freeze()
sys.exit(code)
