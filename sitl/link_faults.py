"""The radio's faults, shared by both vehicle endpoints (MAVLink and CRTP).

One :class:`LinkFaults` sits between an endpoint's socket and its protocol: every
datagram read passes :meth:`LinkFaults.inbound` and every datagram to be sent passes
:meth:`LinkFaults.outbound`. The knobs:

- ``blackouts``: ``(start_s, duration_s)`` windows of simulation time inside which
  every datagram is lost, both ways (the radio out of range); counted in
  ``blackout_in`` / ``blackout_out``, apart from random losses.
- ``loss``: each datagram in either direction is dropped with this probability
  (``lost_in`` / ``lost_out``). The draws are seeded (``SeedSequence(seed).spawn(3)[2]``,
  so the other two streams stay the plant's), taken only outside a blackout and only
  when ``loss > 0``; over a wall-clock-timed peer the sequence is only as deterministic
  as the peer's traffic.
- ``latency_s``: delivery delayed by this much simulation time, both ways. An inbound
  datagram is given its delivery time; an outbound one is queued and handed back by
  :meth:`LinkFaults.due` once due.

The counters live in the endpoint's own statistics (any object with ``lost_in``,
``lost_out``, ``blackout_in`` and ``blackout_out``), so each endpoint keeps reporting
them where it always did.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

DUE_SLACK_S = 1e-9
"""The simulation asks for due datagrams at whole microseconds
(``ceil(due_s * 1e6) * 1e-6``), which can fall a rounding error short of ``due_s``:
without a nanosecond of slack a delayed datagram is never due and the event loop spins
on it."""


class FaultCounters(Protocol):
    """Where :class:`LinkFaults` counts what it drops (an endpoint's stats)."""

    lost_in: int
    lost_out: int
    blackout_in: int
    blackout_out: int


@dataclass(order=True)
class _Queued:
    due_s: float
    order: int
    payload: bytes = field(compare=False)


class LinkFaults:
    """Loss, latency and blackouts of one link (module docstring).

    Parameters
    ----------
    protocol : str
        Named in the errors (``"MAVLink"``, ``"CRTP"``).
    counters : FaultCounters
        The endpoint's statistics, counted into.
    loss : float
        Probability in [0, 1) that a datagram is dropped, each direction.
    latency_s : float
        Added one-way latency, s of simulation time.
    seed : int
        Seeds the loss draws.
    blackouts : sequence of (float, float)
        ``(start_s, duration_s)`` windows of simulation time with every datagram lost.
    """

    def __init__(
        self,
        protocol: str,
        counters: FaultCounters,
        loss: float = 0.0,
        latency_s: float = 0.0,
        seed: int = 0,
        blackouts: Sequence[tuple[float, float]] = (),
    ) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"{protocol} loss = {loss!r} is outside [0, 1)")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ValueError(f"{protocol} latency_s = {latency_s!r} must be >= 0")
        self.loss, self.latency_s = loss, latency_s
        self.blackouts = tuple((float(a), float(b)) for a, b in blackouts)
        self.counters = counters
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self._out: list[_Queued] = []
        self._order = 0

    def blacked_out(self, now_s: float) -> bool:
        """Whether simulation time ``now_s`` is inside a blackout window."""
        return any(start <= now_s < start + length for start, length in self.blackouts)

    def _lost(self) -> bool:
        return self.loss > 0.0 and bool(self._rng.random() < self.loss)

    def inbound(self, now_s: float) -> float | None:
        """A datagram read at ``now_s``: its delivery time, or None when it is dropped."""
        if self.blacked_out(now_s):
            self.counters.blackout_in += 1
            return None
        if self._lost():
            self.counters.lost_in += 1
            return None
        return now_s + self.latency_s

    def outbound(self, payload: bytes, now_s: float) -> bytes | None:
        """A datagram to send at ``now_s``: returned to be sent now, or None when it is
        dropped or queued for :meth:`due`."""
        if self.blacked_out(now_s):
            self.counters.blackout_out += 1
            return None
        if self._lost():
            self.counters.lost_out += 1
            return None
        if self.latency_s > 0.0:
            self._order += 1
            heapq.heappush(self._out, _Queued(now_s + self.latency_s, self._order, payload))
            return None
        return payload

    def next_due_s(self) -> float | None:
        """Simulation time of the next delayed datagram, or None."""
        return self._out[0].due_s if self._out else None

    def due(self, now_s: float) -> Iterator[bytes]:
        """The delayed datagrams due at ``now_s`` (:data:`DUE_SLACK_S`), in order."""
        while self._out and self._out[0].due_s <= now_s + DUE_SLACK_S:
            yield heapq.heappop(self._out).payload
