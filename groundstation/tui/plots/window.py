"""Helpers of the plots: the window of samples shown and dashed limit lines."""

from __future__ import annotations

from textual_plotext.plot import Plot

from groundstation.operator.protocol import Sample

WINDOW_S = 20.0
"""Seconds of samples shown."""
MAX_POINTS = 300
"""Points drawn per series (the window is thinned to this)."""
DASHES = 24
"""Dashes across a limit line."""


def window(samples: list[Sample]) -> list[Sample]:
    """The last :data:`WINDOW_S` of ``samples``, thinned to at most :data:`MAX_POINTS`."""
    if not samples:
        return []
    t_end = samples[-1][0]
    recent = [s for s in samples if s[0] >= t_end - WINDOW_S]
    step = max(1, len(recent) // MAX_POINTS)
    return recent[::step]


def series(samples: list[Sample], column: int, index: int) -> tuple[list[float], list[float]]:
    """``(t, values)`` of component ``index`` of sample column ``column``, where present."""
    ts, values = [], []
    for sample in samples:
        vector = sample[column]
        if vector is not None and vector[index] is not None:
            ts.append(sample[0])
            values.append(vector[index])
    return ts, values


def dashed(plt: Plot, t0: float, t1: float, y: float, color: str, label: str | None) -> None:
    """A dashed horizontal line at ``y`` from ``t0`` to ``t1``."""
    if t1 <= t0:
        return
    width = (t1 - t0) / (2 * DASHES)
    for k in range(DASHES):
        a = t0 + 2 * k * width
        plt.plot([a, a + width], [y, y], color=color, label=label if k == 0 else None)
