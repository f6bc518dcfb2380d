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
Any shape with ``contains``, ``corners``, ``sample_interior`` and ``jaw_contacts`` labels like a
``Primitive``: ``perception.compound_primitive.CompoundPrimitive`` (unions of primitives).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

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
    """A box (full extents x y z), cylinder (radius, length; axis = z) or sphere (radius)
    in its own frame."""

    shape: str
    size: tuple[float, ...]

    def __post_init__(self) -> None:
        n = {"box": 3, "cylinder": 2, "sphere": 1}.get(self.shape)
        if n is None or len(self.size) != n or min(self.size) <= 0:
            raise ValueError(f"bad primitive {self.shape} {self.size}")

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test for (N, 3) points in the object frame."""
        if self.shape == "box":
            inside = np.abs(p) <= np.asarray(self.size) / 2
            return inside[:, 0] & inside[:, 1] & inside[:, 2]
        if self.shape == "sphere":
            return np.einsum("ij,ij->i", p, p) <= self.size[0] ** 2
        r, half = self.size[0], self.size[1] / 2
        return (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r) & (np.abs(p[:, 2]) <= half)

    def intersect(self, p: np.ndarray, d: np.ndarray):
        """Line p + s d (object frame): (s_in, s_out, n_in, n_out) or None if it misses."""
        hit, s_in, s_out, n_in, n_out = _intersect_lines(
            self, np.asarray(p, dtype=float)[None], np.asarray(d, dtype=float)[None])
        return (s_in[0], s_out[0], n_in[0], n_out[0]) if hit[0] else None

    def jaw_contacts(self, lines: np.ndarray, d: np.ndarray, min_gap: float = 0.0):
        """Jaws closing along ``d`` (N, 3) over the parallel ``lines`` (L, N, 3) (the pad's
        centre line and edges): (touched, s_in, s_out, n_in, n_out) per sample, the outermost
        entry and exit over the lines. A convex shape leaves no gap: ``min_gap`` is unused."""
        n_lines, n = lines.shape[:2]
        hit, si, so, ni, no = (v.reshape(n_lines, n, *v.shape[1:]) for v in _intersect_lines(
            self, lines.reshape(-1, 3), np.tile(d, (n_lines, 1))))
        j_in = np.argmin(np.where(hit, si, np.inf), axis=0)  # outermost contacts
        j_out = np.argmax(np.where(hit, so, -np.inf), axis=0)
        cols = np.arange(n)
        return hit.any(axis=0), si[j_in, cols], so[j_out, cols], ni[j_in, cols], no[j_out, cols]

    def corners(self) -> np.ndarray:
        """Points whose convex hull bounds the primitive (object frame)."""
        if self.shape in ("box", "sphere"):  # a sphere: its bounding cube
            h = np.asarray(self.size) / 2 if self.shape == "box" else np.full(3, self.size[0])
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
        if self.shape == "sphere":
            u = rng.normal(size=(n, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            return u * (self.size[0] * np.cbrt(rng.random(n)))[:, None]
        r, half = self.size[0], self.size[1] / 2
        rad, ang = r * np.sqrt(rng.random(n)), rng.random(n) * 2 * math.pi
        return np.column_stack([rad * np.cos(ang), rad * np.sin(ang),
                                (rng.random(n) * 2 - 1) * half])


class Shape(Protocol):
    """What the labeler labels: a ``Primitive``, or anything with its four geometric queries
    (``perception.compound_primitive.CompoundPrimitive``; the labeler imports neither)."""

    def contains(self, p: np.ndarray) -> np.ndarray: ...

    def corners(self) -> np.ndarray: ...

    def sample_interior(self, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def jaw_contacts(self, lines: np.ndarray, d: np.ndarray, min_gap: float = 0.0): ...


_E = np.eye(3)


def _intersect_lines(prim: Primitive, p: np.ndarray, d: np.ndarray):
    """``Primitive.intersect`` of (N, 3) lines p + s d at once: (hit, s_in, s_out, n_in,
    n_out), each with N rows; rows where ``hit`` is False are meaningless."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if prim.shape == "box":
            return _slab_lines(p, d, np.asarray(prim.size) / 2)
        if prim.shape == "sphere":
            return _sphere_lines(p, d, prim.size[0])
        return _cylinder_lines(p, d, prim.size[0], prim.size[1] / 2)


def _slab_lines(p: np.ndarray, d: np.ndarray, half: np.ndarray):
    n = len(p)
    hit, any_axis = np.ones(n, bool), np.zeros(n, bool)
    s_in, s_out = np.full(n, -np.inf), np.full(n, np.inf)
    n_in, n_out = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(3):
        tiny = np.abs(d[:, k]) < 1e-12  # parallel to the slab: inside it or a miss
        hit &= ~tiny | (np.abs(p[:, k]) <= half[k])
        any_axis |= ~tiny
        t0, t1 = (-half[k] - p[:, k]) / d[:, k], (half[k] - p[:, k]) / d[:, k]
        e = np.where(d[:, k] > 0, -1.0, 1.0)[:, None] * _E[k]  # outward normal, entry face
        up = ~tiny & (np.minimum(t0, t1) > s_in)
        s_in, n_in = np.where(up, np.minimum(t0, t1), s_in), np.where(up[:, None], e, n_in)
        up = ~tiny & (np.maximum(t0, t1) < s_out)
        s_out, n_out = np.where(up, np.maximum(t0, t1), s_out), np.where(up[:, None], -e, n_out)
    return hit & any_axis & (s_in < s_out), s_in, s_out, n_in, n_out


def _sphere_lines(p: np.ndarray, d: np.ndarray, r: float):
    a, b, c = _dot(d, d), _dot(p, d), _dot(p, p) - r * r
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    s0, s1 = (-b - root) / a, (-b + root) / a
    return ((a > 1e-12) & (disc > 0), s0, s1, (p + s0[:, None] * d) / r,
            (p + s1[:, None] * d) / r)


def _cylinder_lines(p: np.ndarray, d: np.ndarray, r: float, half: float):
    x, y, z = p.T
    dx, dy, dz = d.T
    a = _sq(dx) + _sq(dy)
    radial, axial = a > 1e-12, np.abs(dz) > 1e-12
    b, c = x * dx + y * dy, _sq(x) + _sq(y) - r * r
    disc = b * b - a * c
    hit = np.where(radial, disc >= 0, _sq(x) + _sq(y) <= r * r)
    hit &= (radial | axial) & (axial | (np.abs(z) <= half))
    root = np.sqrt(np.maximum(disc, 0.0))
    s0, s1 = (-b - root) / a, (-b + root) / a
    zero = np.zeros(len(p))
    n0 = np.column_stack([(x + s0 * dx) / r, (y + s0 * dy) / r, zero])
    n1 = np.column_stack([(x + s1 * dx) / r, (y + s1 * dy) / r, zero])
    ta, tb = (-half - z) / dz, (half - z) / dz
    t0, t1 = np.minimum(ta, tb), np.maximum(ta, tb)
    cap = np.sign(dz)[:, None] * _E[2]
    # the later entry and the earlier exit win; on ties the side wall (listed first) does
    wall_in = radial & (~axial | (s0 >= t0))
    wall_out = radial & (~axial | (s1 <= t1))
    s_in, s_out = np.where(wall_in, s0, t0), np.where(wall_out, s1, t1)
    n_in = np.where(wall_in[:, None], n0, -cap)
    n_out = np.where(wall_out[:, None], n1, cap)
    return hit & (s_in < s_out), s_in, s_out, n_in, n_out


def _sq(v: np.ndarray) -> np.ndarray:
    """``v ** 2`` through pow(), as for numpy scalars (an array's ``** 2`` is v * v, which
    can differ in the last bit)."""
    return np.power(v, np.full_like(v, 2.0))


def _rot_t(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows of R.T @ v for (N, 3) v, summed in the same order as that product."""
    return v[:, 0:1] * R[0] + v[:, 1:2] * R[1] + v[:, 2:3] * R[2]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def project(points_w: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels (camera +z forward, +x right, +y down)."""
    X_CW = np.linalg.inv(X_WC)
    pc = points_w @ X_CW[:3, :3].T + X_CW[:3, 3]
    uv = pc @ np.asarray(K, dtype=float).T
    return uv[:, :2] / uv[:, 2:3]


class AntipodalLabeler:
    """Samples top-down grasps on one object and labels them analytically."""

    def __init__(self, gripper: Gripper | None = None, mu: float = 0.5) -> None:
        self.gripper = gripper or Gripper()
        self.cos_cone = math.cos(math.atan(mu))

    def label(self, prim: Shape, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
              image_size: tuple[int, int] = (640, 480), n_samples: int = 400,
              n_positive: int = 8, n_negative: int = 4, seed: int = 0
              ) -> tuple[list[Grasp], list[Grasp]]:
        """(positives, negatives) as image rectangles, a diverse subset of ``n_samples``."""
        pos, neg = self.sample(prim, X_WO, K, X_WC, image_size, n_samples, seed)
        return diverse_subset(pos, n_positive), diverse_subset(neg, n_negative)

    def sample(self, prim: Shape, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
               image_size: tuple[int, int] = (640, 480), n_samples: int = 400,
               seed: int = 0) -> tuple[list[Grasp], list[Grasp]]:
        """Every labelled sample as (positives, negatives) image rectangles, in sampling
        order and not thinned (``label`` thins them).

        Each sample (centre, closing angle) is closed at every pad height; it keeps the first
        height (lowest first) whose grasp is positive, else the first that touches the object."""
        rng = np.random.default_rng(seed)
        g = self.gripper
        X_WO = np.asarray(X_WO, dtype=float)
        R, t = X_WO[:3, :3], X_WO[:3, 3]
        top, bottom = _top_z(prim, X_WO), _bottom_z(prim, X_WO)
        lowest = g.finger_depth / 2 + g.table_clearance + 1e-6
        heights = sorted({float(np.clip(z, lowest, max(lowest, top - 0.005)))
                          for z in ((top + bottom) / 2, top - g.finger_depth / 2, lowest)})
        pts = prim.sample_interior(n_samples, rng) @ R.T + t
        angles = rng.random(n_samples) * math.pi
        n = len(angles)
        d = np.array([(math.cos(a), math.sin(a), 0.0) for a in angles]).reshape(n, 3)
        perp = np.column_stack([-d[:, 1], d[:, 0], np.zeros(n)])
        d_o = _rot_t(R, d)
        valid, positive = np.zeros((2, len(heights), n), bool)
        s_in, s_out = np.zeros((2, len(heights), n))
        for i, z in enumerate(heights):
            # The pads touch the object where their vertical extent overlaps it: for objects
            # thinner than the pads' lowest allowed centre that is below the pad centre.
            cz = float(np.clip(z, bottom + 0.002, top - 0.002))
            if abs(cz - z) > g.finger_depth / 2 - 0.004:
                continue
            contact = np.column_stack([pts[:, 0], pts[:, 1], np.full(n, cz)])
            lines = np.stack([_rot_t(R, contact + off * perp - t)  # centre, both pad edges
                              for off in (-g.finger_width / 2, 0.0, g.finger_width / 2)])
            valid[i], s_in[i], s_out[i], ni, no = prim.jaw_contacts(
                lines, d_o, g.clearance + g.finger_thickness)  # a finger fits a wider gap
            ok = (valid[i] & (_dot(-ni, d_o) >= self.cos_cone)
                  & (_dot(no, d_o) >= self.cos_cone)
                  & (s_out[i] - s_in[i] + 2 * g.clearance <= g.max_opening))
            if z - g.finger_depth / 2 < g.table_clearance:
                ok[:] = False
            ok &= ~positive[:i].any(axis=0)  # a lower height already won: no need to test
            ok[ok] = self._fingers_free(prim, X_WO, pts[ok, :2], z, d[ok], perp[ok],
                                        s_in[i][ok], s_out[i][ok])
            positive[i] = ok
        keep = np.flatnonzero(valid.any(axis=0))
        h = np.where(positive.any(axis=0), positive.argmax(axis=0), valid.argmax(axis=0))[keep]
        good = positive[h, keep]
        uv = self._to_image(np.column_stack([pts[keep, :2], np.full(len(keep), top)]),
                            d[keep], perp[keep], s_in[h, keep], s_out[h, keep], K, X_WC)
        u, mid = uv[:, 1] - uv[:, 0], (uv[:, 0] + uv[:, 1]) / 2
        v = uv[:, 3] - uv[:, 2]
        w = np.sqrt(u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1])
        hh = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
        pos, neg = [], []
        for x, y, wi, hi, ux, uy, p in zip(*mid.T.tolist(), w.tolist(), hh.tolist(),
                                           *u.T.tolist(), good.tolist(), strict=True):
            if 0 <= x < image_size[0] and 0 <= y < image_size[1]:
                (pos if p else neg).append(Grasp(x, y, wi, hi, math.atan2(uy, ux)))
        return pos, neg

    def _fingers_free(self, prim: Shape, X_WO: np.ndarray, xy: np.ndarray, cz: float,
                      d: np.ndarray, perp: np.ndarray, s_in: np.ndarray,
                      s_out: np.ndarray) -> np.ndarray:
        """Per grasp (centre ``xy`` at pad height ``cz``): both finger volumes, sampled
        from the tips to above the object, are free of it."""
        g = self.gripper
        centre = np.column_stack([xy, np.full(len(xy), cz)])
        top = _top_z(prim, X_WO) + 0.01
        zs = np.linspace(cz - g.finger_depth / 2, max(top, cz), 6) - cz
        dz = np.zeros((6, 3))
        dz[:, 2] = zs
        offs = np.linspace(-g.finger_width / 2, g.finger_width / 2, 3)
        s = np.column_stack([s_in - g.clearance, s_in - g.clearance - g.finger_thickness,
                             s_out + g.clearance, s_out + g.clearance + g.finger_thickness])
        p = centre[:, None] + s[:, :, None] * d[:, None]                    # (M, 4, 3)
        p = p[:, :, None] + offs[:, None] * perp[:, None, None]             # (M, 4, 3, 3)
        p = p[:, :, :, None] + dz                                           # (M, 4, 3, 6, 3)
        p_o = (p.reshape(-1, 3) - X_WO[:3, 3]) @ X_WO[:3, :3]
        return ~prim.contains(p_o).reshape(len(centre), 72).any(axis=1)

    def _to_image(self, base: np.ndarray, d: np.ndarray, perp: np.ndarray, s_in: np.ndarray,
                  s_out: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> np.ndarray:
        """(M, 4, 2) pixels: both jaw ends (incl. clearance), both pad edges, at ``base``."""
        g = self.gripper
        mid, half = ((s_in + s_out) / 2)[:, None], ((s_out - s_in) / 2 + g.clearance)[:, None]
        m = base + mid * d
        quad = np.stack([m - half * d, m + half * d, m - g.finger_width / 2 * perp,
                         m + g.finger_width / 2 * perp], axis=1)
        return project(quad.reshape(-1, 3), K, X_WC).reshape(-1, 4, 2)


def _top_z(prim: Shape, X_WO: np.ndarray) -> float:
    return float((prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].max())


def _bottom_z(prim: Shape, X_WO: np.ndarray) -> float:
    return float((prim.corners() @ X_WO[:3, :3].T + X_WO[:3, 3])[:, 2].min())


def diverse_subset(rects: list[Grasp], n: int, angle_tol: float = math.radians(15),
                   distance: float | None = None) -> list[Grasp]:
    """Up to ``n`` rectangles, greedily skipping near-duplicates (close centre and angle):
    centres nearer than ``distance`` px (default: half the rectangle's ``h``)."""
    chosen: list[Grasp] = []
    for r in rects:
        near = 0.5 * max(r.h, 1.0) if distance is None else distance
        close = any(math.hypot(r.x - c.x, r.y - c.y) < near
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
    scenario's ``CameraConfig`` (``station.sim.camera_io.camera_model``)."""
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
