"""A rotation matrix as the unit quaternion a transform message carries.

Plain floats and the standard library only: the recording's writer process builds /tf
with it (:func:`hgtool.log.transforms.tf_message`), and imports nothing of the arm's model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def quaternion_of_rows(r: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """A rotation, given as rows of plain floats (or a pose: its first three rows and
    columns are the rotation), as a unit quaternion (x, y, z, w); /tf makes six a tick."""
    trace = r[0][0] + r[1][1] + r[2][2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return ((r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, s / 4)
    i = max(range(3), key=lambda n: r[n][n])  # the first of equals, as argmax
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + r[i][i] - r[j][j] - r[k][k])
    quat = [0.0, 0.0, 0.0, (r[k][j] - r[j][k]) / s]
    quat[i] = s / 4
    quat[j] = (r[j][i] + r[i][j]) / s
    quat[k] = (r[k][i] + r[i][k]) / s
    return (quat[0], quat[1], quat[2], quat[3])
