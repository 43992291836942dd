"""A reference moved by a constant offset: one formation member's share of a shared
reference.

``sigma_k(t) = sigma(t) + offset_k``: the velocity and acceleration (so the flat input
reference ``v_ref``) are the shared reference's, only the positions move. A fleet flies
one shared reference with per-vehicle offsets this way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.references.base import Reference, ReferenceSample


@dataclass(frozen=True)
class OffsetReference:
    """``base`` with ``offset_m`` (``(3,)``, m) added to every position."""

    base: Reference
    offset_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        offset = np.asarray(self.offset_m, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset_m must be 3 finite numbers, got {self.offset_m!r}")
        object.__setattr__(self, "offset_m", offset)

    @property
    def name(self) -> str:  # type: ignore[override]
        """The base reference's name: its Table III preset is the offset one's too."""
        return self.base.name

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return self.base.duration_s

    def sample(self, t: ArrayLike) -> ReferenceSample:
        """The base reference at ``t`` with its positions moved by the offset."""
        s = self.base.sample(t)
        return ReferenceSample(s.t, s.position + self.offset_m, s.velocity, s.acceleration)


def offset_reference(base: Reference, offset_m: ArrayLike) -> Reference:
    """``base`` itself for a zero offset, else an :class:`OffsetReference`."""
    offset = np.asarray(offset_m, dtype=float)
    if offset.shape == (3,) and np.all(offset == 0.0):
        return base
    return OffsetReference(base, offset)
