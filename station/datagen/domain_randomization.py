"""Domain randomization of single-object renders, towards real photographs (Cornell-like).

Applied to a rendered frame through its label image (no extra render): the table is
replaced by a procedural surface like real tables (white/grey boards with shading, stains and
a darker floor beyond an edge, wood grain, cloth weave), flat distractor patches lie on it,
the object casts a soft shadow along a random light direction, the object's own texture is
kept, recoloured or replaced by a plain colour (textureless objects), then light colour and
intensity, blur and sensor noise. Depth gets structured-light artefacts: noise growing
with z^2, holes along depth edges and random dropout blobs. Cameras look at the object from
oblique views (up to ``MAX_TILT_DEG`` from vertical) and varied distances.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

MAX_TILT_DEG = 35.0
DISTANCE_M = (0.55, 1.0)


def look_at_camera(target: np.ndarray, rng: np.random.Generator) -> RigidTransform:
    """Camera pose X_WC (Drake: +z forward, +y down) looking at ``target`` from a random
    oblique direction and distance, with a random roll about the optical axis."""
    tilt = math.radians(MAX_TILT_DEG) * math.sqrt(float(rng.uniform()))
    azimuth = float(rng.uniform(-math.pi, math.pi))
    dist = float(rng.uniform(*DISTANCE_M))
    aim = np.asarray(target, dtype=float) + [*rng.uniform(-0.03, 0.03, size=2), 0.0]
    offset = dist * np.array([math.sin(tilt) * math.cos(azimuth),
                              math.sin(tilt) * math.sin(azimuth), math.cos(tilt)])
    z = -offset / np.linalg.norm(offset)
    roll = float(rng.uniform(-math.pi, math.pi))
    ref = np.array([math.cos(roll), math.sin(roll), 0.0])
    x = ref - z * (ref @ z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), aim + offset)


def _smooth_noise(shape: tuple[int, int], scale: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-ish smooth noise with features about ``scale`` pixels wide."""
    h, w = shape
    sh, sw = max(2, int(h / scale) + 2), max(2, int(w / scale) + 2)
    small = rng.standard_normal((sh, sw)).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def _board(shape, rng) -> np.ndarray:
    """White/grey board: low-frequency shading, faint stains, a darker floor past an edge."""
    h, w = shape
    base = rng.uniform(150, 245) * rng.uniform(0.93, 1.0, size=3)
    img = np.ones((h, w, 3), np.float32) * base
    img *= (1 + 0.04 * _smooth_noise(shape, 120, rng))[..., None]
    for _ in range(int(rng.integers(0, 6))):  # stains and marks
        stain = np.zeros(shape, np.float32)
        c = (int(rng.integers(w)), int(rng.integers(h)))
        axes = (int(rng.integers(3, 40)), int(rng.integers(2, 25)))
        cv2.ellipse(stain, c, axes, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
        stain = cv2.GaussianBlur(stain, (0, 0), float(rng.uniform(1, 6)))
        img *= (1 - rng.uniform(0.03, 0.2) * stain)[..., None]
    if rng.uniform() < 0.6:  # the board ends: floor/carpet beyond a straight edge
        n = rng.standard_normal(2)
        n /= np.linalg.norm(n)
        ys, xs = np.mgrid[0:h, 0:w]
        d = (xs - w / 2) * n[0] + (ys - h / 2) * n[1]
        beyond = d > rng.uniform(0.35, 0.6) * math.hypot(w, h) / 2
        floor = rng.uniform(40, 120) * rng.uniform(0.7, 1.0, size=3)
        carpet = floor * (1 + 0.25 * rng.standard_normal((h, w, 1)).astype(np.float32))
        img[beyond] = carpet[beyond]
    return img


def _wood(shape, rng) -> np.ndarray:
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    a = rng.uniform(0, math.pi)
    u = xs * math.cos(a) + ys * math.sin(a) + 8 * _smooth_noise(shape, 150, rng)
    grain = 0.5 + 0.5 * np.sin(u / rng.uniform(3, 10) + 2 * _smooth_noise(shape, 40, rng))
    base = np.array([rng.uniform(120, 200), rng.uniform(80, 140), rng.uniform(40, 90)])
    return base * (0.8 + 0.25 * grain[..., None]).astype(np.float32)


def _cloth(shape, rng) -> np.ndarray:
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    p = rng.uniform(2, 6)
    weave = 0.5 + 0.25 * (np.sin(xs / p) + np.sin(ys / p))
    base = rng.uniform(40, 230, size=3)
    img = base * (0.85 + 0.2 * weave[..., None])
    return (img * (1 + 0.05 * rng.standard_normal((h, w, 1)))).astype(np.float32)


def _pattern(shape, rng) -> np.ndarray:
    """A textured distractor: stripes, checks or coloured noise."""
    h, w = shape
    kind = int(rng.integers(3))
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    p = rng.uniform(3, 15)
    if kind == 0:
        t = (np.sin((xs * rng.uniform(-1, 1) + ys) / p) > 0).astype(np.float32)
    elif kind == 1:
        t = ((xs // p + ys // p) % 2).astype(np.float32)
    else:
        t = 0.5 + 0.5 * np.tanh(_smooth_noise(shape, p, rng))
    c0, c1 = rng.uniform(0, 255, size=3), rng.uniform(0, 255, size=3)
    return (c0 + (c1 - c0) * t[..., None]).astype(np.float32)


SURFACES = ((_board, 0.7), (_wood, 0.15), (_cloth, 0.15))


def _surface(shape, rng) -> np.ndarray:
    fns, weights = zip(*SURFACES, strict=True)
    k = int(rng.choice(len(fns), p=np.asarray(weights) / sum(weights)))
    return fns[k](shape, rng)


def _distractors(img: np.ndarray, obj: np.ndarray, rng: np.random.Generator) -> None:
    """Flat patches (paper, labels, patterns) on the table, away from the object."""
    h, w = obj.shape
    far = cv2.dilate(obj.astype(np.uint8), np.ones((41, 41), np.uint8)) == 0
    for _ in range(int(rng.integers(0, 3))):
        patch = np.zeros((h, w), np.uint8)
        c = (int(rng.integers(w)), int(rng.integers(h)))
        size = (int(rng.integers(15, 90)), int(rng.integers(15, 90)))
        box = cv2.boxPoints((c, size, float(rng.uniform(0, 180)))).astype(np.int32)
        cv2.fillConvexPoly(patch, box, 1)
        m = (patch > 0) & far
        img[m] = _pattern((h, w), rng)[m]


def _object_look(img: np.ndarray, obj: np.ndarray, rng: np.random.Generator) -> None:
    """Keep (50 %), recolour (20 %) or flatten to a plain shaded colour (30 %) the object."""
    u = rng.uniform()
    if u < 0.5 or not obj.any():
        return
    lum = img[obj].mean(axis=1, keepdims=True)
    if u < 0.7:
        img[obj] = img[obj][:, rng.permutation(3)] * rng.uniform(0.6, 1.3, size=3)
    else:
        shade = (lum / max(float(lum.mean()), 1.0)) ** 0.3
        img[obj] = rng.uniform(10, 230, size=3) * shade


def randomize_color(rgb: np.ndarray, label: np.ndarray, object_label: int,
                    rng: np.random.Generator) -> np.ndarray:
    """The randomized RGB image (see the module docstring)."""
    h, w = label.shape
    obj = label == object_label
    img = rgb.astype(np.float32)
    _object_look(img, obj, rng)
    table = _surface((h, w), rng)
    _distractors(table, obj, rng)
    light = rng.uniform(-1, 1, size=2)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    ramp = 1 + rng.uniform(0, 0.25) * ((xs / w - 0.5) * light[0] + (ys / h - 0.5) * light[1])
    dx, dy = light * rng.uniform(3, 25)
    shift = np.float32([[1, 0, dx], [0, 1, dy]])
    shadow = cv2.warpAffine(obj.astype(np.float32), shift, (w, h))
    shadow = cv2.GaussianBlur(shadow, (0, 0), float(rng.uniform(2, 10)))
    table *= (ramp * (1 - rng.uniform(0.2, 0.6) * shadow))[..., None]
    img[~obj] = table[~obj]
    img *= rng.uniform(0.7, 1.25) * rng.uniform(0.9, 1.1, size=3)  # light intensity, colour
    img = 255.0 * (np.clip(img, 0, 255) / 255.0) ** rng.uniform(0.8, 1.25)
    if rng.uniform() < 0.5:
        img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.4, 1.3)))
    img += rng.normal(0.0, rng.uniform(1.0, 6.0), size=img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def randomize_depth(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Structured-light-like depth: z^2 noise, holes along depth edges, dropout blobs
    (0 = no reading)."""
    d = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    ok = d > 0
    edges = cv2.morphologyEx(d, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0.01
    d = d + rng.normal(0, 1, d.shape).astype(np.float32) * rng.uniform(5e-4, 3e-3) * d ** 2
    edges = cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    holes = edges & (rng.uniform(size=d.shape) < rng.uniform(0.2, 0.8))
    blobs = _smooth_noise(d.shape, rng.uniform(8, 30), rng) > rng.uniform(2.2, 3.5)
    d[holes | blobs | ~ok] = 0.0
    return d


def randomize_frame(color: np.ndarray, depth: np.ndarray, label: np.ndarray,
                    object_label: int, rng: np.random.Generator) -> tuple[np.ndarray,
                                                                          np.ndarray]:
    """(RGB, depth in metres with 0 = hole) of one randomized frame."""
    return randomize_color(color, label, object_label, rng), randomize_depth(depth, rng)
