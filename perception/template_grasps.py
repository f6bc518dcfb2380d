"""Fitting a grasp network's rectangles to a template's own silhouette.

A template is rendered alone, so its mask and depth say exactly where the object is. The
network proposes where to grasp and at what angle; its widths and jaw sizes are loose (a
soup can's rectangles 20 px short of the can, a box's jaws on its face). ``fit_to_mask``
keeps each proposal's centre line and angle and re-measures the rest from the silhouette,
as the antipodal labeler does from the model:

- the closing line through the centre must cross the object; the jaws close on the
  outermost silhouette pixels of a band ``finger_width`` wide along it;
- that chord plus a clearance on each side must fit the gripper's opening;
- the silhouette's outward normals at both contacts must lie within the friction cone of
  the closing direction (``mu``), so a jaw does not close on a corner or a slanted side;
- the open jaws (``finger_thickness`` beyond the clearance) must land off the object.

A proposal that fails is turned by up to ``TURNS`` (5 deg steps, nearest first: the
network's angle classes are 9.5 deg wide) and tested again. The fitted rectangle is centred
on the chord, ``w`` the chord plus the clearances and ``h`` the finger width, in pixels at
the object's depth under the centre. Proposals that fail at every turn are dropped; the
network's scores and order are kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.labeler import Gripper, diverse_subset

BAND_LINES = 5  # closing lines sampled across the jaw's width
NORMAL_SIGMA = 2.0  # px, the silhouette blur whose gradient gives the contact normals
MU = 0.5  # friction coefficient of the antipodal test (as the labeler's)
SAME_PX, SAME_ANGLE = 3.0, math.radians(5)  # a fitted grasp this close to a kept one is its copy
LIMIT = 40  # fitted grasps kept per view (as many as the unfitted network's)
TURNS = (0, 5, -5, 10, -10, 15, -15, 20, -20, 25, -25, 30, -30)  # deg, nearest first


def _line_runs(mask: np.ndarray, c: np.ndarray, u: np.ndarray, offsets: np.ndarray,
               reach: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, inside): the arc lengths -reach..reach px along ``u`` and, per line through
    ``c + offset * v``, whether each sample lies on ``mask``."""
    v = np.array([-u[1], u[0]])
    s = np.arange(-reach, reach + 1, dtype=float)
    pts = c[None, None, :] + offsets[:, None, None] * v + s[None, :, None] * u
    ix, iy = np.rint(pts[..., 0]).astype(int), np.rint(pts[..., 1]).astype(int)
    h, w = mask.shape
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    inside = np.zeros(ix.shape, bool)
    inside[ok] = mask[iy[ok], ix[ok]]
    return s, inside


def _run_around(inside: np.ndarray, i: int) -> tuple[int, int] | None:
    """The contiguous True run of ``inside`` containing index ``i`` (None when False)."""
    if not inside[i]:
        return None
    lo = i - int(np.argmin(inside[i::-1])) + 1 if not inside[: i + 1].all() else 0
    hi = i + int(np.argmin(inside[i:])) - 1 if not inside[i:].all() else len(inside) - 1
    return lo, hi


def _chord(inside: np.ndarray, centre: int) -> tuple[int, int] | None:
    """Index range the jaws span: the centre line's run through ``centre``, widened by every
    band line's run that overlaps it; None when the centre is off the object."""
    run = _run_around(inside[len(inside) // 2], centre)
    if run is None:
        return None
    lo, hi = run
    for row in inside:
        on = np.flatnonzero(row[lo: hi + 1])
        if len(on):
            r = _run_around(row, lo + int(on[0]))
            lo, hi = min(lo, r[0]), max(hi, r[1])
    return lo, hi


def _normal(grad: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> np.ndarray:
    """Outward unit normal of the blurred silhouette at pixel ``p`` (zero where flat)."""
    h, w = grad[0].shape
    x, y = int(np.clip(round(p[0]), 0, w - 1)), int(np.clip(round(p[1]), 0, h - 1))
    n = -np.array([grad[0][y, x], grad[1][y, x]])
    norm = float(np.linalg.norm(n))
    return n / norm if norm > 1e-9 else np.zeros(2)


def _fit_one(r: Grasp, theta: float, mask: np.ndarray, grad, px: float, g: Gripper,
             cos_cone: float, reach: int) -> Grasp | None:
    """``r``'s centre line at angle ``theta`` fitted to ``mask`` (None when a test fails)."""
    u, c = np.array([math.cos(theta), math.sin(theta)]), r.center
    half = 0.5 * g.finger_width * px
    s, inside = _line_runs(mask, c, u, np.linspace(-half, half, BAND_LINES), reach)
    span = _chord(inside, reach)
    if span is None:
        return None
    s_lo, s_hi = s[span[0]], s[span[1]]
    if (s_hi - s_lo) / px + 2 * g.clearance > g.max_opening:
        return None
    if (np.dot(_normal(grad, c + s_lo * u), -u) < cos_cone
            or np.dot(_normal(grad, c + s_hi * u), u) < cos_cone):
        return None
    gap, jaw = g.clearance * px, g.finger_thickness * px
    outer = ((s >= s_lo - gap - jaw) & (s < s_lo - gap)) | ((s > s_hi + gap)
                                                           & (s <= s_hi + gap + jaw))
    if inside[:, outer].any():
        return None
    mid = c + 0.5 * (s_lo + s_hi) * u
    return Grasp(float(mid[0]), float(mid[1]), float(s_hi - s_lo + 2 * gap), float(2 * half),
                 theta, r.score)


def fit_to_mask(grasps: Sequence[Grasp], mask: np.ndarray, depth: np.ndarray,
                K: np.ndarray, gripper: Gripper | None = None, mu: float = MU,
                limit: int = LIMIT) -> list[Grasp]:
    """``grasps`` (image rectangles on a single-object template, best first) fitted to its
    ``mask`` (module docstring) in their order, the first ``limit`` that are not duplicates
    (within ``SAME_PX`` and ``SAME_ANGLE`` of one kept before)."""
    g = gripper or Gripper()
    mask = np.asarray(mask, bool)
    depth = np.asarray(depth, float)
    blur = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), NORMAL_SIGMA)
    grad = (cv2.Sobel(blur, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(blur, cv2.CV_32F, 0, 1, ksize=3))
    cos_cone = math.cos(math.atan(mu))
    reach = int(math.hypot(*mask.shape))
    fitted = []
    for r in grasps:
        x, y = int(round(r.x)), int(round(r.y))
        if not (0 <= y < mask.shape[0] and 0 <= x < mask.shape[1]) or not mask[y, x]:
            continue
        z = float(depth[y, x])
        if not math.isfinite(z) or z <= 0:
            continue
        px = float(K[0, 0]) / z  # pixels per metre at the object's top
        for turn in TURNS:
            f = _fit_one(r, r.theta + math.radians(turn), mask, grad, px, g, cos_cone, reach)
            if f is not None:
                fitted.append(f)
                break
    return diverse_subset(fitted, limit, angle_tol=SAME_ANGLE, distance=SAME_PX)
