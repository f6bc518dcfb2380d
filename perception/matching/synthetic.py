"""Seeded synthetic data for matcher tests and benchmarks: textures, known homographies,
warped scenes with pasted occluders."""

from __future__ import annotations

import math

import cv2
import numpy as np


def textured_image(shape: tuple[int, int] = (240, 320), seed: int = 0) -> np.ndarray:
    """A grey uint8 image full of random ellipses, lines and blurred noise (SIFT-rich)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    noise = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 3.0)
    img = ((noise - noise.min()) / (np.ptp(noise) + 1e-9) * 120 + 60).astype(np.uint8)
    for _ in range(h * w // 900):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(3, 18)), int(rng.integers(3, 18)))
        cv2.ellipse(img, c, axes, float(rng.uniform(0, 180)), 0, 360,
                    int(rng.integers(0, 256)), -1)
    for _ in range(h * w // 4000):
        p = rng.integers(0, [w, h], size=(2, 2))
        cv2.line(img, tuple(map(int, p[0])), tuple(map(int, p[1])),
                 int(rng.integers(0, 256)), int(rng.integers(1, 4)))
    return img


def similarity_homography(center_src, center_dst, angle_deg: float, scale: float,
                          perspective: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """M = T(center_dst) P R(angle) S(scale) T(-center_src) with a mild perspective row
    ``perspective`` (per pixel from the source centre); angle from +x towards +y."""
    a = math.radians(angle_deg)
    R = np.array([[scale * math.cos(a), -scale * math.sin(a), 0],
                  [scale * math.sin(a), scale * math.cos(a), 0], [0, 0, 1]])
    Ts = np.array([[1, 0, -center_src[0]], [0, 1, -center_src[1]], [0, 0, 1]], float)
    P = np.array([[1, 0, 0], [0, 1, 0], [perspective[0], perspective[1], 1]], float)
    Td = np.array([[1, 0, center_dst[0]], [0, 1, center_dst[1]], [0, 0, 1]], float)
    M = Td @ R @ P @ Ts
    return M / M[2, 2]


def warp_into_scene(template: np.ndarray, M: np.ndarray, scene_shape=(480, 640),
                    background_seed: int | None = 1) -> tuple[np.ndarray, np.ndarray]:
    """Warp ``template`` by ``M`` onto a scene (a different random texture when
    ``background_seed`` is given, else flat grey). Returns (scene, object mask)."""
    h, w = scene_shape
    if background_seed is None:
        scene = np.full((h, w), 128, np.uint8)
    else:
        bg = textured_image((h, w), background_seed)
        scene = cv2.GaussianBlur(bg, (0, 0), 2.0)  # blurred: far fewer competing features
    warped = cv2.warpPerspective(template, M, (w, h), flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.full(template.shape[:2], 255, np.uint8), M, (w, h),
                               flags=cv2.INTER_NEAREST) > 0
    scene[mask] = warped[mask]
    return scene, mask


def paste_occluder(scene: np.ndarray, box: tuple[int, int, int, int],
                   seed: int = 7) -> np.ndarray:
    """A copy of ``scene`` with a different texture pasted over ``box`` = (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = box
    out = scene.copy()
    out[y0:y1, x0:x1] = textured_image((y1 - y0, x1 - x0), seed)
    return out
