"""The vehicle as independent witness of the setpoints it receives.

The station checks every setpoint before it leaves (``links.vehicle.check_setpoint``);
the vehicle checks again what actually arrived, with its own code (``sitl`` imports
nothing of ``links``): a ``SET_ATTITUDE_TARGET`` is *invalid* when a field it uses
(``type_mask`` applied) is not finite, its normalised thrust lies outside ``[0, 1]``, or
its quaternion's norm is off 1 by more than :data:`QUATERNION_NORM_TOLERANCE`. The
vehicle still handles each one as PX4 would (:mod:`sitl.simulation`); this only counts.

The counts are kept per endpoint (``MavlinkEndpoint.stats``) and, for audits, per
process (:func:`witnessed`): module-level state on purpose, since the question ("did
any vehicle in this process ever receive a bad setpoint?") is about the process. With
the environment variable ``GS_BOUNDARY_TALLY_DIR`` set, a process that received any
setpoint writes its counts at exit to ``$GS_BOUNDARY_TALLY_DIR/sitl-<pid>.json``
(``{"role": "sitl", "pid", "argv", "received", "non_finite", "thrust_out_of_range",
"not_unit_quaternion"}``). A process killed by SIGKILL writes nothing.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import sys
import threading
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

TALLY_DIR_ENV = "GS_BOUNDARY_TALLY_DIR"
"""The environment variable naming where a process dumps its counts at exit."""

QUATERNION_NORM_TOLERANCE = 1e-3
"""How far from 1 a received quaternion's norm may be (float32 rounding is ~1e-7)."""

IGNORE_RATES = 0b0000_0111
IGNORE_THRUST = 0b0100_0000
IGNORE_ATTITUDE = 0b1000_0000


class SetpointFault(Enum):
    """Why a received setpoint is invalid."""

    NON_FINITE = "non_finite"
    THRUST_OUT_OF_RANGE = "thrust_out_of_range"
    NOT_UNIT_QUATERNION = "not_unit_quaternion"


def setpoint_fault(
    type_mask: int, q: tuple[float, ...], thrust: float, body_rates: tuple[float, float, float]
) -> SetpointFault | None:
    """None for a valid ``SET_ATTITUDE_TARGET``, else its first fault.

    Fields the ``type_mask`` says to ignore are not judged (MAVLink lets a sender put
    anything there). Order: non-finite first, then the thrust range, then the norm.
    """
    use_q = not type_mask & IGNORE_ATTITUDE
    use_thrust = not type_mask & IGNORE_THRUST
    used = list(q) if use_q else []
    if use_thrust:
        used.append(thrust)
    if not use_q:
        used.extend(r for i, r in enumerate(body_rates) if not type_mask & (1 << i))
    if not all(math.isfinite(v) for v in used):
        return SetpointFault.NON_FINITE
    if use_thrust and not 0.0 <= thrust <= 1.0:
        return SetpointFault.THRUST_OUT_OF_RANGE
    if use_q and abs(math.sqrt(sum(c * c for c in q)) - 1.0) > QUATERNION_NORM_TOLERANCE:
        return SetpointFault.NOT_UNIT_QUATERNION
    return None


@dataclass(frozen=True)
class WitnessCounts:
    """Setpoints received and the invalid ones by fault (a snapshot)."""

    received: int = 0
    non_finite: int = 0
    thrust_out_of_range: int = 0
    not_unit_quaternion: int = 0

    @property
    def invalid(self) -> int:
        """Invalid setpoints, every fault."""
        return self.non_finite + self.thrust_out_of_range + self.not_unit_quaternion

    def since(self, earlier: WitnessCounts) -> WitnessCounts:
        """The counts added after the snapshot ``earlier``."""
        return WitnessCounts(
            self.received - earlier.received,
            self.non_finite - earlier.non_finite,
            self.thrust_out_of_range - earlier.thrust_out_of_range,
            self.not_unit_quaternion - earlier.not_unit_quaternion,
        )


class SetpointWitness:
    """Thread-safe counts of received setpoints (one lock per setpoint)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Zero the counts (also in a forked child, whose lock may have been held)."""
        self._lock = threading.Lock()
        self._received = 0
        self._faults = dict.fromkeys(SetpointFault, 0)

    def record(self, fault: SetpointFault | None) -> None:
        """Count one received setpoint with its fault, if any."""
        with self._lock:
            self._received += 1
            if fault is not None:
                self._faults[fault] += 1

    def counts(self) -> WitnessCounts:
        """The current :class:`WitnessCounts`."""
        with self._lock:
            f = self._faults
            return WitnessCounts(
                self._received,
                f[SetpointFault.NON_FINITE],
                f[SetpointFault.THRUST_OUT_OF_RANGE],
                f[SetpointFault.NOT_UNIT_QUATERNION],
            )


_WITNESS = SetpointWitness()
os.register_at_fork(after_in_child=_WITNESS.reset)


def record(fault: SetpointFault | None) -> None:
    """Count one setpoint received by a vehicle of this process."""
    _WITNESS.record(fault)


def witnessed() -> WitnessCounts:
    """What every vehicle of this process has received so far."""
    return _WITNESS.counts()


def _dump_witness() -> None:
    directory = os.environ.get(TALLY_DIR_ENV)
    counts = _WITNESS.counts()
    if not directory or counts.received == 0:
        return
    path = Path(directory) / f"sitl-{os.getpid()}.json"
    entry = {
        "role": "sitl",
        "pid": os.getpid(),
        "argv": sys.argv,
        "received": counts.received,
        "non_finite": counts.non_finite,
        "thrust_out_of_range": counts.thrust_out_of_range,
        "not_unit_quaternion": counts.not_unit_quaternion,
    }
    partial = path.with_name(path.name + ".partial")
    try:  # written whole, then renamed: a reader never sees half a file
        partial.write_text(json.dumps(entry))
        os.replace(partial, path)
    except OSError as exc:  # at exit there is no caller left to tell but stderr
        print(f"sitl: cannot write the setpoint witness to {path}: {exc}", file=sys.stderr)


atexit.register(_dump_witness)
