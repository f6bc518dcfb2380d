"""Stable resting rotations of a catalog-style box or cylinder on the table.

Shared by the synthetic dataset (catalog objects) and the procedural objects' plain
families (``station.sim.procedural_objects``).
"""

from __future__ import annotations

import numpy as np

from station.sim.catalog import ObjectInfo


def resting_rotations(info: ObjectInfo) -> list[tuple[np.ndarray, float]]:
    """Stable resting rotations R_WO (at zero yaw) with sampling weights."""
    if info.shape == "cylinder":
        r, length = info.size
        side = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
        options = [(side, 0.6)]
        if length < 4.0 * r:
            options.append((np.eye(3), 0.4))
        return options
    ext = info.extents()
    order = np.argsort(ext)
    options = []
    for rank, weight in ((0, 0.6), (1, 0.3), (2, 0.1)):
        up = order[rank]
        rest = [i for i in order if i != up]
        height, base = ext[up], min(ext[rest[0]], ext[rest[1]])
        if rank > 0 and height > 1.6 * base:  # would topple
            continue
        R = np.zeros((3, 3))
        R[2, up], R[0, rest[1]], R[1, rest[0]] = 1.0, 1.0, 1.0
        if np.linalg.det(R) < 0:
            R[1, rest[0]] = -1.0
        options.append((R, weight))
    return options
