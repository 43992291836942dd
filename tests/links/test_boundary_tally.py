"""The two counters the suite-wide audit (tests/support/audit.py) reads: the station's tally of
:func:`links.vehicle.check_setpoint` verdicts and the SITL's witness of what it received."""

from __future__ import annotations

import math

import pytest

from links.vehicle import SetpointLimits, boundary_counts, check_setpoint
from sitl.boundary import IGNORE_ATTITUDE, IGNORE_RATES, SetpointFault, setpoint_fault

BOX = SetpointLimits(19.62, math.radians(10), math.radians(10))
LEVEL = (1.0, 0.0, 0.0, 0.0)


@pytest.mark.bad_setpoints("offers NaN and out-of-U setpoints to count their refusals")
def test_every_check_is_counted_with_how_it_was_refused():
    before = boundary_counts()
    assert check_setpoint(BOX, 9.81, 0.0, 0.0, 0.0) is None
    assert check_setpoint(BOX, math.nan, 0.0, 0.0, 0.0) is not None
    assert check_setpoint(BOX, 9.81, 0.0, 0.0, math.inf) is not None
    assert check_setpoint(BOX, 30.0, 0.0, 0.0, 0.0) is not None
    assert check_setpoint(BOX, 9.81, 0.0, math.radians(11), 0.0) is not None
    d = boundary_counts().since(before)
    assert (d.checked, d.refused_non_finite, d.refused_outside_u) == (5, 2, 2)


@pytest.mark.parametrize(
    ("mask", "q", "thrust", "fault"),
    [
        (IGNORE_RATES, LEVEL, 0.5, None),
        (IGNORE_RATES, (math.nan, 0.0, 0.0, 0.0), 0.5, SetpointFault.NON_FINITE),
        (IGNORE_RATES, LEVEL, math.inf, SetpointFault.NON_FINITE),
        (IGNORE_RATES, LEVEL, 1.01, SetpointFault.THRUST_OUT_OF_RANGE),
        (IGNORE_RATES, LEVEL, -0.01, SetpointFault.THRUST_OUT_OF_RANGE),
        (IGNORE_RATES, (0.9, 0.0, 0.0, 0.0), 0.5, SetpointFault.NOT_UNIT_QUATERNION),
        # a field the mask says to ignore is not judged
        (IGNORE_RATES | IGNORE_ATTITUDE, (math.nan,) * 4, 0.5, None),
    ],
)
def test_the_sitl_judges_each_received_setpoint(mask, q, thrust, fault):
    assert setpoint_fault(mask, q, thrust, (math.nan,) * 3) is fault
