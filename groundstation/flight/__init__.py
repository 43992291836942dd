"""One flight: opened by :mod:`~groundstation.flight.session`, flown by
:mod:`~groundstation.flight.runtime` under :mod:`~groundstation.flight.supervisor`, whose
rules are tables (:mod:`~groundstation.flight.supervisor_rules`, rendered into its
docstring by :mod:`~groundstation.flight.supervisor_doc`) over the vocabulary and
thresholds of :mod:`~groundstation.flight.safety` (the ``[safety]`` section).

The loop's pacing (:mod:`~groundstation.flight.timing`), the supervisor's one-off
actions off the control thread (:mod:`~groundstation.flight.actions`), the segments'
controllers (:mod:`~groundstation.flight.segments`), the flight scripts of ``gs run``
(:mod:`~groundstation.flight.scripts`) and what the loop hands out
(:mod:`~groundstation.flight.snapshot`).
"""
