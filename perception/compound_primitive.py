"""Compound shapes for the antipodal labeler: a rigid union of boxes and cylinders.

A ``CompoundPrimitive`` answers the labeler's questions (``contains``, ``corners``,
``sample_interior``, ``jaw_contacts``) like a ``perception.labeler.Primitive``.

How the jaws meet a compound. Each jaw is a plate of the finger's width closing along ``d``
from outside; the labeler sends its centre line and both edges. Every part, being convex,
fills one interval of ``s`` across that plate: from the first line that enters it to the
last that leaves it (``Primitive.jaw_contacts``). Along ``d`` the parts' intervals form
stretches of solid separated by gaps. A gap narrower than ``min_gap`` (a finger plus its
clearance) cannot take a finger, so a jaw closing there stops on the outer side: such gaps
are bridged. A wider gap (the hole of a ring, a wide mug handle) takes a finger: the jaws
grasp the stretch that holds the sampled grasp centre (``s = 0``), or the stretch nearest
to it, and contact its outermost entry and exit, with the normals of the parts hit there.
So jaws never close across an opening a finger could enter; the labeler's finger-volume
test then checks that the finger really fits there, over its whole height.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from perception.labeler import Primitive


def primitive_volume(prim: Primitive) -> float:
    """Volume (m^3) of a box or cylinder."""
    if prim.shape == "box":
        return float(np.prod(prim.size))
    return math.pi * prim.size[0] ** 2 * prim.size[1]


class CompoundPrimitive:
    """A union of primitives, part ``k`` at pose ``X_OP`` (4x4) in the object frame."""

    def __init__(self, parts: Sequence[tuple[Primitive, np.ndarray]]) -> None:
        if not parts:
            raise ValueError("a compound needs at least one part")
        self.parts = [(prim, np.asarray(X, dtype=float)) for prim, X in parts]

    def _to_part(self, p: np.ndarray, X: np.ndarray) -> np.ndarray:
        return (p - X[:3, 3]) @ X[:3, :3]

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test for (N, 3) points in the object frame (inside any part)."""
        p = np.asarray(p, dtype=float)
        inside = np.zeros(len(p), bool)
        for prim, X in self.parts:
            inside |= prim.contains(self._to_part(p, X))
        return inside

    def corners(self) -> np.ndarray:
        """Points whose convex hull bounds the compound (object frame)."""
        return np.vstack([prim.corners() @ X[:3, :3].T + X[:3, 3] for prim, X in self.parts])

    def sample_interior(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points inside the compound (object frame): parts drawn by volume, uniform
        within a part (where parts overlap the density is higher)."""
        vol = np.array([primitive_volume(prim) for prim, _ in self.parts])
        counts = rng.multinomial(n, vol / vol.sum())
        return np.vstack([prim.sample_interior(int(c), rng) @ X[:3, :3].T + X[:3, 3]
                          for (prim, X), c in zip(self.parts, counts, strict=True)])

    def jaw_contacts(self, lines: np.ndarray, d: np.ndarray, min_gap: float = 0.0):
        """Jaws closing along ``d`` (N, 3) over the parallel ``lines`` (L, N, 3), object
        frame, ``s = 0`` at the grasp centre: (touched, s_in, s_out, n_in, n_out) per sample,
        the contacts of the stretch grasped (see the module docstring)."""
        per_part = []
        for prim, X in self.parts:
            R = X[:3, :3]
            touched, si, so, ni, no = prim.jaw_contacts(
                (lines - X[:3, 3]) @ R, d @ R)
            per_part.append((touched, si, so, ni @ R.T, no @ R.T))
        touched, si, so, ni, no = (np.stack(v, axis=1) for v in zip(*per_part, strict=True))
        j_in, j_out = _nearest_stretch(touched, si, so, min_gap)
        rows = np.arange(len(d))
        return (touched.any(axis=1), si[rows, j_in], so[rows, j_out], ni[rows, j_in],
                no[rows, j_out])


def _nearest_stretch(touched: np.ndarray, s_in: np.ndarray, s_out: np.ndarray,
                     min_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Per row of (N, K) intervals: (entry, exit) interval indices of the stretch (intervals
    joined across gaps up to ``min_gap``) that contains s = 0, else the nearest one."""
    lo, hi = np.where(touched, s_in, np.inf), np.where(touched, s_out, -np.inf)
    order = np.argsort(lo, axis=1, kind="stable")
    reach = np.maximum.accumulate(np.take_along_axis(hi, order, axis=1), axis=1)
    new = np.ones(lo.shape, bool)
    new[:, 1:] = np.take_along_axis(lo, order, axis=1)[:, 1:] > reach[:, :-1] + min_gap
    stretch = np.empty(lo.shape, int)
    np.put_along_axis(stretch, order, np.cumsum(new, axis=1) - 1, axis=1)
    member = (stretch[:, :, None] == np.arange(lo.shape[1])) & touched[:, :, None]
    first = np.where(member, lo[:, :, None], np.inf).min(axis=1)  # (N, stretches)
    last = np.where(member, hi[:, :, None], -np.inf).max(axis=1)
    best = np.argmin(np.maximum(np.maximum(first, -last), 0.0), axis=1)  # distance to s = 0
    mine = (stretch == best[:, None]) & touched
    return (np.argmin(np.where(mine, lo, np.inf), axis=1),
            np.argmax(np.where(mine, hi, -np.inf), axis=1))
