"""Homography helpers shared by the matchers, grasp transfer and the benchmark."""

from __future__ import annotations

import math

import numpy as np


def apply_h(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (N,2) points through the 3x3 homography ``M``."""
    p = np.asarray(pts, dtype=float).reshape(-1, 2)
    q = np.c_[p, np.ones(len(p))] @ np.asarray(M, dtype=float).T
    return q[:, :2] / q[:, 2:3]


def local_jacobians(M: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N,2,2) Jacobians of the homography ``M`` at the (N,2) template points ``pts``."""
    H = np.asarray(M, dtype=float)
    p = np.asarray(pts, dtype=float).reshape(-1, 2)
    q = np.c_[p, np.ones(len(p))] @ H.T  # (u, v, den) per point
    den = q[:, 2]
    return ((H[None, :2, :2] * den[:, None, None] - q[:, :2, None] * H[None, 2:3, :2])
            / (den ** 2)[:, None, None])


def local_jacobian(M: np.ndarray, pt) -> np.ndarray:
    """2x2 Jacobian of the homography ``M`` at the template point ``pt``."""
    return local_jacobians(M, np.asarray(pt, dtype=float).reshape(1, 2))[0]


def rotation_at(M: np.ndarray, pt) -> float:
    """The rotation angle beta (radians, image x towards y) of ``M`` at ``pt``.

    Taken from the polar decomposition J = R S of the local Jacobian, so a similarity gives
    its exact rotation and an affine map its closest rotation.
    """
    U, _, Vt = np.linalg.svd(local_jacobian(M, pt))
    R = U @ Vt
    return math.atan2(R[1, 0], R[0, 0])


def corner_error(M_est: np.ndarray | None, M_true: np.ndarray,
                 shape: tuple[int, int]) -> float:
    """Mean distance (px) between the image corners mapped by ``M_est`` and by ``M_true``.

    ``shape`` is the (height, width) of the template image; ``inf`` when ``M_est`` is None.
    """
    if M_est is None:
        return math.inf
    h, w = shape[:2]
    c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=float)
    return float(np.linalg.norm(apply_h(M_est, c) - apply_h(M_true, c), axis=1).mean())


def horizon_crossing(M: np.ndarray, box: tuple[float, float, float, float]) -> str | None:
    """``"horizon_inside"`` when the perspective denominator of ``M`` changes sign over
    ``box`` (x0, y0, x1, y1): part of the box maps beyond the horizon, folded over; else
    None."""
    x0, y0, x1, y1 = box
    den = np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x1, y1, 1.0], [x0, y1, 1.0]]) \
        @ np.asarray(M, float)[2]
    return "horizon_inside" if np.any(den * den[0] <= 0) else None


def implausibility(M: np.ndarray, box: tuple[float, float, float, float],
                   max_anisotropy: float = 3.0, max_skew_deg: float = 35.0,
                   scale_range: tuple[float, float] = (0.1, 10.0),
                   max_perspective: float = 0.35) -> str | None:
    """Why ``M`` is not a plausible rigid-object view over the template ``box`` (or None).

    ``box`` = (x0, y0, x1, y1) in template pixels. Checks: finite and non-singular; the
    Jacobian at the box corners and centre keeps orientation (det > 0, i.e. no mirror flip),
    has singular-value ratio <= ``max_anisotropy``, skew (deviation of the mapped axes from
    perpendicular) <= ``max_skew_deg`` and mean scale within ``scale_range``; the perspective
    denominator varies by at most ``max_perspective`` over the box (relative).
    """
    H = np.asarray(M, dtype=float)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        return "singular"
    x0, y0, x1, y1 = box
    probes = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1],
                       [(x0 + x1) / 2, (y0 + y1) / 2]], dtype=float)
    crossing = horizon_crossing(H, box)
    if crossing is not None:
        return crossing
    den = np.c_[probes, np.ones(5)] @ H[2]
    if np.ptp(den) / abs(den[-1]) > max_perspective:
        return "perspective"
    for p in probes:
        J = local_jacobian(H, p)
        if np.linalg.det(J) <= 0:
            return "flip"
        s = np.linalg.svd(J, compute_uv=False)
        if s[1] <= 0 or s[0] / s[1] > max_anisotropy:
            return "anisotropy"
        if not scale_range[0] <= math.sqrt(s[0] * s[1]) <= scale_range[1]:
            return "scale"
        a, b = J[:, 0], J[:, 1]
        cosang = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
        if math.degrees(math.asin(min(1.0, cosang))) > max_skew_deg:
            return "skew"
    return None
