r"""Rotation matrix to quaternion, for mocap systems that send matrices (QTM's 6D).

:mod:`links.frames` converts between frames; this only changes the representation of
one rotation, in whatever frame it is given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray


def quaternion_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    r"""The unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a ``(3, 3)`` rotation matrix.

    Shepperd's method: the largest of :math:`4w^2, 4x^2, 4y^2, 4z^2` (read off the
    trace and the diagonal) is the pivot, so no division is by a small number.
    Raises ``ValueError`` when ``R`` is not a finite 3x3 matrix.
    """
    m = np.asarray(R, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"rotation matrix {m.tolist()!r} is not a finite 3x3 matrix")
    return np.array(quaternion_from_columns(m.T.ravel().tolist()))


def quaternion_from_columns(r: Sequence[float]) -> tuple[float, float, float, float]:
    r""":func:`quaternion_from_matrix` of a finite matrix given as its 9 entries in
    *column-major* order (QTM's ``R[i][j] = r[3 j + i]``), as a tuple of floats.

    Plain float arithmetic: a mocap receiver converts every frame, and numpy's per-call
    overhead on a 3x3 matrix is many times the arithmetic.
    """
    m00, m10, m20, m01, m11, m21, m02, m12, m22 = r
    trace = m00 + m11 + m22
    pivot = max(trace, m00, m11, m22)  # the first of equal pivots, as argmax takes it
    if pivot == trace:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif pivot == m00:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif pivot == m11:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] < 0.0 else 1.0
    return (sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, sign * q[3] / norm)


def rotation_fault(r: Sequence[float], tolerance: float) -> str | None:
    """Why the 9 column-major entries ``r`` are no rotation matrix, or None: not finite,
    a ``|R^T R - I|`` entry above ``tolerance`` or ``|det R - 1| > tolerance``."""
    if len(r) != 9 or not all(map(math.isfinite, r)):
        return f"matrix {list(r)!r} is not 9 finite entries"
    a0, a1, a2, b0, b1, b2, c0, c1, c2 = r  # the columns a, b, c of R
    gram = (
        a0 * a0 + a1 * a1 + a2 * a2 - 1.0,
        b0 * b0 + b1 * b1 + b2 * b2 - 1.0,
        c0 * c0 + c1 * c1 + c2 * c2 - 1.0,
        a0 * b0 + a1 * b1 + a2 * b2,
        a0 * c0 + a1 * c1 + a2 * c2,
        b0 * c0 + b1 * c1 + b2 * c2,
    )
    det = a0 * (b1 * c2 - b2 * c1) - b0 * (a1 * c2 - a2 * c1) + c0 * (a1 * b2 - a2 * b1)
    if max(map(abs, gram)) > tolerance or abs(det - 1.0) > tolerance:
        return f"matrix {list(r)!r} (column-major) is not a rotation"
    return None
