"""Bounded waits on a condition: the suite never paces by sleeping.

A wait that fails says what it waited for and how long, so a red test reads as a
sentence ("not armed within 10.0 s") rather than "condition not met".
"""

from __future__ import annotations

import asyncio
import inspect
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

T = TypeVar("T")

WAIT_S = 10.0
"""Upper bound of every wait on a condition in the suite (s, wall clock)."""

POLL_S = 0.005
"""How often a condition is looked at (s): short, as the waits bound lockstep steps."""


def wait_until(
    predicate: Callable[[], T], timeout_s: float, what: str, *, poll_s: float = POLL_S
) -> T:
    """Poll ``predicate`` until it returns a truthy value, and return that value.

    Parameters
    ----------
    predicate
        The condition (another thread makes it true: a link's, a SITL's).
    timeout_s
        Wall-clock bound, s.
    what
        What is waited for, as the failure's message says it: ``"armed"`` fails with
        ``AssertionError("not armed within 10.0 s")``.
    poll_s
        The polling period, s.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"not {what} within {timeout_s} s")
        time.sleep(poll_s)  # polling a condition, not pacing


async def wait_until_async(
    predicate: Callable[[], T | Awaitable[T]],
    timeout_s: float,
    what: str,
    *,
    poll_s: float = 0.02,
) -> T:
    """:func:`wait_until` on an event loop: ``predicate`` may be a coroutine function,
    and the loop runs between polls."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if inspect.isawaitable(value):
            value = await value
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"not {what} within {timeout_s} s")
        await asyncio.sleep(poll_s)
