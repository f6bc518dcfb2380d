"""Analytic antipodal grasp labeler for box/cylinder objects seen by a pinhole camera.

Top-down parallel-jaw grasps: the gripper descends along world -z, its closing axis ``d`` is
horizontal. For a sampled centre (on the object's footprint) and closing angle, the jaws
close along lines at the pad height (centre line and both pad edges); the outermost
entry/exit points along ``d`` are the contacts. The rectangle is **positive** when
  * both contact normals lie inside the friction cone (half-angle atan(mu)) of the jaw force,
  * the opening (contact span + 2 * clearance) fits the gripper (<= ``max_opening``),
  * both finger volumes (pads swept down from above the object to the pad height, started
    ``clearance`` outside the contacts) are free of the object, and the finger tips stay above
    the table (z = 0).
Sampled rectangles that hit the object but fail a test are **negatives**.
Rectangles are projected at the object's top height: ``w`` = opening incl. clearance,
``h`` = finger width, both in pixels. Pure numpy; camera frame +z forward, +x right, +y down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.grasp import Grasp, angle_difference
from perception.gripper_model import default_gripper

_MODEL = default_gripper()


@dataclass(frozen=True)
class Gripper:
    """Parallel-jaw gripper geometry (metres); defaults from the gripper model file."""

    max_opening: float = _MODEL.max_opening
    finger_width: float = _MODEL.finger_width  # pad extent across the closing axis (rect. h)
    finger_depth: float = _MODEL.pad_length  # pad extent along the approach (vertical)
    finger_thickness: float = _MODEL.finger_thickness  # pad + finger, along the closing axis
    clearance: float = 0.008         # per side, between open pad and contact
    table_clearance: float = 0.008  # as perception.grasp3d.TABLE_MARGIN


@dataclass(frozen=True)
class Primitive:
    """A box (full extents x y z) or cylinder (radius, length; axis = z) in its own frame."""

    shape: str
    size: tuple[float, ...]

    def __post_init__(self) -> None:
        n = {"box": 3, "cylinder": 2}.get(self.shape)
        if n is None or len(self.size) != n or min(self.size) <= 0:
            raise ValueError(f"bad primitive {self.shape} {self.size}")

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test for (N, 3) points in the object frame."""
        if self.shape == "box":
            return np.all(np.abs(p) <= np.asarray(self.size) / 2, axis=1)
        r, half = self.size[0], self.size[1] / 2
        return (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r) & (np.abs(p[:, 2]) <= half)

    def intersect(self, p: np.ndarray, d: np.ndarray):
        """Line p + s d (object frame): (s_in, s_out, n_in, n_out) or None if it misses."""
        if self.shape == "box":
            return _slab(p, d, np.asarray(self.size) / 2)
        r, half = self.size[0], self.size[1] / 2
        a = d[0] ** 2 + d[1] ** 2
        spans = []
        if a > 1e-12:
            b, c = p[0] * d[0] + p[1] * d[1], p[0] ** 2 + p[1] ** 2 - r * r
            disc = b * b - a * c
            if disc < 0:
                return None
            s0, s1 = (-b - math.sqrt(disc)) / a, (-b + math.sqrt(disc)) / a
            n0, n1 = p + s0 * d, p + s1 * d
            spans.append((s0, s1, np.array([n0[0], n0[1], 0.0]) / r,
                          np.array([n1[0], n1[1], 0.0]) / r))
        elif p[0] ** 2 + p[1] ** 2 > r * r:
            return None
        if abs(d[2]) > 1e-12:
            t0, t1 = sorted(((-half - p[2]) / d[2], (half - p[2]) / d[2]))
            up = np.array([0.0, 0.0, 1.0])
            spans.append((t0, t1, -np.sign(d[2]) * up, np.sign(d[2]) * up))
        elif abs(p[2]) > half:
            return None
        if not spans:
            return None
        s_in = max(spans, key=lambda t: t[0])
        s_out = min(spans, key=lambda t: t[1])
        if s_in[0] >= s_out[1]:
            return None
        return s_in[0], s_out[1], s_in[2], s_out[3]

    def corners(self) -> np.ndarray:
        """Points whose convex hull bounds the primitive (object frame)."""
        if self.shape == "box":
            h = np.asarray(self.size) / 2
            return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                             for sz in (-1, 1)]) * h
        r, half = self.size[0], self.size[1] / 2
        a = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
        return np.vstack([np.column_stack([ring, np.full(24, z)]) for z in (-half, half)])

    def sample_interior(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform points inside the primitive (object frame)."""
        if self.shape == "box":
            return (rng.random((n, 3)) - 0.5) * np.asarray(self.size)
        r, half = self.size[0], self.size[1] / 2
        rad, ang = r * np.sqrt(rng.random(n)), rng.random(n) * 2 * math.pi
        return np.column_stack([rad * np.cos(ang), rad * np.sin(ang),
                                (rng.random(n) * 2 - 1) * half])


def _slab(p: np.ndarray, d: np.ndarray, half: np.ndarray):
    s_in, s_out, n_in, n_out = -np.inf, np.inf, None, None
    for k in range(3):
        if abs(d[k]) < 1e-12:
            if abs(p[k]) > half[k]:
                return None
            continue
        t0, t1 = (-half[k] - p[k]) / d[k], (half[k] - p[k]) / d[k]
        sign = -1.0 if d[k] > 0 else 1.0  # outward normal of the face entered first
        if t0 > t1:
            t0, t1 = t1, t0
        e = np.zeros(3)
        e[k] = 1.0
        if t0 > s_in:
            s_in, n_in = t0, sign * e
        if t1 < s_out:
            s_out, n_out = t1, -sign * e
    if n_in is None or n_out is None or s_in >= s_out:
        return None
    return s_in, s_out, n_in, n_out


def project(points_w: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels (camera +z forward, +x right, +y down)."""
    X_CW = np.linalg.inv(X_WC)
    pc = points_w @ X_CW[:3, :3].T + X_CW[:3, 3]
    uv = pc @ np.asarray(K, dtype=float).T
    return uv[:, :2] / uv[:, 2:3]


@dataclass
class _Candidate:
    centre: np.ndarray     # world, pad height
    direction: np.ndarray  # world, horizontal unit
    s_in: float
    s_out: float
    positive: bool


class AntipodalLabeler:
    """Samples top-down grasps on one object and labels them analytically."""

    def __init__(self, gripper: Gripper | None = None, mu: float = 0.5) -> None:
        self.gripper = gripper or Gripper()
        self.cos_cone = math.cos(math.atan(mu))

    def _close(self, prim: Primitive, X_WO: np.ndarray, centre: np.ndarray,
               d: np.ndarray) -> _Candidate | None:
        """Close the jaws along ``d`` through ``centre`` (world) and label the result."""
        g = self.gripper
        R, t = X_WO[:3, :3], X_WO[:3, 3]
        perp = np.array([-d[1], d[0], 0.0])
        # The pads touch the object where their vertical extent overlaps it: for objects
        # thinner than the pads' lowest allowed centre that is below the pad centre.
        contact = centre.copy()
        contact[2] = float(np.clip(centre[2], _bottom_z(prim, X_WO) + 0.002,
                                   _top_z(prim, X_WO) - 0.002))
        if abs(contact[2] - centre[2]) > g.finger_depth / 2 - 0.004:
            return None
        hits = []
        for off in (-g.finger_width / 2, 0.0, g.finger_width / 2):
            p_o = R.T @ (contact + off * perp - t)
            hit = prim.intersect(p_o, R.T @ d)
            if hit is not None:
                hits.append(hit)
        if not hits:
            return None
        s_in, n_in = min(((h[0], h[2]) for h in hits), key=lambda x: x[0])
        s_out, n_out = max(((h[1], h[3]) for h in hits), key=lambda x: x[0])
        d_o = R.T @ d
        friction = (np.dot(-n_in, d_o) >= self.cos_cone) and (np.dot(n_out, d_o) >= self.cos_cone)
        opening = s_out - s_in + 2 * g.clearance
        tip_z = centre[2] - g.finger_depth / 2
        ok = friction and opening <= g.max_opening and tip_z >= g.table_clearance
        if ok:
            ok = self._fingers_free(prim, X_WO, centre, d, perp, s_in, s_out)
        return _Candidate(centre, d, s_in, s_out, bool(ok))

    def _fingers_free(self, prim: Primitive, X_WO: np.ndarray, centre: np.ndarray,
                      d: np.ndarray, perp: np.ndarray, s_in: float, s_out: float) -> bool:
        g = self.gripper
        top = _top_z(prim, X_WO) + 0.01
        zs = np.linspace(centre[2] - g.finger_depth / 2, max(top, centre[2]), 6) - centre[2]
        pts = []
        for s_face, outward in ((s_in - g.clearance, -1.0), (s_out + g.clearance, 1.0)):
            for ds in (0.0, outward * g.finger_thickness):
                for off in np.linspace(-g.finger_width / 2, g.finger_width / 2, 3):
                    for dz in zs:
                        pts.append(centre + (s_face + ds) * d + off * perp + [0, 0, dz])
        p_o = (np.asarray(pts) - X_WO[:3, 3]) @ X_WO[:3, :3]
        return not prim.contains(p_o).any()

    def label(self, prim: Primitive, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
              image_size: tuple[int, int] = (640, 480), n_samples: int = 400,
              n_positive: int = 8, n_negative: int = 4, seed: int = 0
              ) -> tuple[list[Grasp], list[Grasp]]:
        """(positives, negatives) as image rectangles, a diverse subset of ``n_samples``."""
        pos, neg = self.sample(prim, X_WO, K, X_WC, image_size, n_samples, seed)
        return diverse_subset(pos, n_positive), diverse_subset(neg, n_negative)

    def sample(self, prim: Primitive, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
               image_size: tuple[int, int] = (640, 480), n_samples: int = 400,
               seed: int = 0) -> tuple[list[Grasp], list[Grasp]]:
        """Every labelled sample as (positives, negatives) image rectangles, in sampling
        order and not thinned (``label`` thins them)."""
        rng = np.random.default_rng(seed)
        g = self.gripper
        X_WO = np.asarray(X_WO, dtype=float)
        top, bottom = _top_z(prim, X_WO), _bottom_z(prim, X_WO)
        lowest = g.finger_depth / 2 + g.table_clearance + 1e-6
        heights = sorted({float(np.clip(z, lowest, max(lowest, top - 0.005)))
                          for z in ((top + bottom) / 2, top - g.finger_depth / 2, lowest)})
        pts = prim.sample_interior(n_samples, rng) @ X_WO[:3, :3].T + X_WO[:3, 3]
        angles = rng.random(n_samples) * math.pi
        pos, neg = [], []
        for p, a in zip(pts, angles, strict=True):
            d = np.array([math.cos(a), math.sin(a), 0.0])
            cand = None
            for z in heights:  # pad heights tried; the grasp is good if one of them is
                c = self._close(prim, X_WO, np.array([p[0], p[1], z]), d)
                if c is not None and (cand is None or c.positive):
                    cand = c
                if cand is not None and cand.positive:
                    break
            if cand is None:
                continue
            rect = self._to_image(cand, top, K, X_WC)
            if not (0 <= rect.x < image_size[0] and 0 <= rect.y < image_size[1]):
                continue
            (pos if cand.positive else neg).append(rect)
        return pos, neg

    def _to_image(self, c: _Candidate, z: float, K: np.ndarray, X_WC: np.ndarray) -> Grasp:
        g = self.gripper
        base = np.array([c.centre[0], c.centre[1], z])
        mid = (c.s_in + c.s_out) / 2
        half = (c.s_out - c.s_in) / 2 + g.clearance
        perp = np.array([-c.direction[1], c.direction[0], 0.0])
        m = base + mid * c.direction
        uv = project(np.array([m - half * c.direction, m + half * c.direction,
                               m - g.finger_width / 2 * perp, m + g.finger_width / 2 * perp]),
                     K, X_WC)
        u = uv[1] - uv[0]
        centre = (uv[0] + uv[1]) / 2
        return Grasp(float(centre[0]), float(centre[1]), float(np.linalg.norm(u)),
                     float(np.linalg.norm(uv[3] - uv[2])), math.atan2(u[1], u[0]))


def _top_z(prim: Primitive, X_WO: np.ndarray) -> float:
    return float((prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].max())


def _bottom_z(prim: Primitive, X_WO: np.ndarray) -> float:
    return float((prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].min())


def diverse_subset(rects: list[Grasp], n: int,
                   angle_tol: float = math.radians(15)) -> list[Grasp]:
    """Up to ``n`` rectangles, greedily skipping near-duplicates (close centre and angle)."""
    chosen: list[Grasp] = []
    for r in rects:
        close = any(math.hypot(r.x - c.x, r.y - c.y) < 0.5 * max(r.h, 1.0)
                    and angle_difference(r.theta, c.theta) < angle_tol for c in chosen)
        if not close:
            chosen.append(r)
        if len(chosen) >= n:
            break
    return chosen


def primitive_from_catalog(entry: dict) -> Primitive:
    """Primitive from a ``models/objects/catalog.yaml`` entry (``shape``, ``size``)."""
    return Primitive(str(entry["shape"]), tuple(float(v) for v in entry["size"]))


def default_camera(height: float = 0.80, fov_y_deg: float = 40.0,
                   size: tuple[int, int] = (640, 480),
                   centre: tuple[float, float] = (0.60, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(K, X_WC) of a straight-down pinhole camera (toy scenes and tests without Drake).

    The principal point follows Drake's ``CameraInfo`` from a field of view: the centre of
    the pixel grid, ((w - 1) / 2, (h - 1) / 2). The station's own camera comes from its
    scenario's ``CameraConfig`` (``station.camera_io.camera_model``)."""
    f = size[1] / 2 / math.tan(math.radians(fov_y_deg) / 2)
    K = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1.0]]).T
    X_WC[:3, 3] = [centre[0], centre[1], height]
    return K, X_WC


def toy_scene(prim: Primitive, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
              size: tuple[int, int] = (640, 480), seed: int = 0
              ) -> tuple[np.ndarray, np.ndarray]:
    """A crude (rgb, depth) render without Drake, for tests: the object's projected convex
    hull painted over a noisy table, depth = camera height above the object's top / table."""
    import cv2  # local: the labeler itself stays numpy-only

    rng = np.random.default_rng(seed)
    w, h = size
    rgb = np.clip(rng.normal(150, 12, (h, w, 3)) + rng.integers(-40, 40, 3), 0, 255)
    rgb = rgb.astype(np.uint8)
    cam_z = float(X_WC[2, 3])
    depth = np.full((h, w), cam_z, dtype=np.float32)
    hull = cv2.convexHull(project(prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3], K, X_WC)
                          .astype(np.float32)).astype(np.int32)
    colour = tuple(int(c) for c in rng.integers(0, 255, 3))
    cv2.fillConvexPoly(rgb, hull, colour)
    cv2.fillConvexPoly(depth, hull, cam_z - _top_z(prim, X_WO))
    return rgb, depth


def write_toy_dataset(root, n: int, seed: int = 0, first_id: int = 100,
                      prefix: str = "obj") -> None:
    """Write ``n`` labelled box/cylinder toy scenes (no Drake; 8 object ids) in Cornell layout."""
    from pathlib import Path

    from perception.cornell import CornellSample, write_mapping, write_sample

    root = Path(root)
    rng = np.random.default_rng(seed)
    K, X_WC = default_camera()
    labeler = AntipodalLabeler()
    for i in range(n):
        if i % 2 == 0:
            prim = Primitive("box", (rng.uniform(0.08, 0.18), rng.uniform(0.03, 0.08),
                                     rng.uniform(0.03, 0.1)))
        else:
            prim = Primitive("cylinder", (rng.uniform(0.02, 0.045), rng.uniform(0.06, 0.15)))
        yaw = rng.uniform(0, 2 * math.pi)
        X = np.eye(4)
        X[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                     [0, 0, 1]]
        X[:3, 3] = [0.6 + rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), prim.size[-1] / 2]
        rgb, depth = toy_scene(prim, X, K, X_WC, seed=seed * 1000 + i)
        pos, neg = labeler.label(prim, X, K, X_WC, seed=seed * 1000 + i)
        write_sample(root, CornellSample(first_id + i, rgb, depth, pos, neg))
    write_mapping(root / "z.txt", {first_id + i: f"{prefix}{i % 8}" for i in range(n)})
