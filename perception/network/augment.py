"""Training augmentation of prepared RG-D inputs: rotation, crop offset/scale, colour jitter.

Every training image is stored as an *extended* square around its label-free crop (see
``perception.training.prepare_item``); a batch view is a random similarity of it: rotation
0..360 deg, a crop-centre offset (up to ``max_offset`` of the crop side, so the crop is
never centred on the labels) and a scale jitter, then photometric jitter of the colour
channels (R, G) and noise on the depth channel (B).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.grasp import Grasp
from perception.preprocess import CropTransform, Region

EXTEND = 1.9  # extended square side / input side: room for rotation + offset + zoom-out


@dataclass(frozen=True)
class AugmentConfig:
    """Strength of each augmentation (0 disables it)."""

    rotation: bool = True
    max_offset: float = 0.12   # crop-centre shift, fraction of the crop side
    scale: float = 0.15        # crop side jitter, +- fraction
    colour: float = 0.25       # brightness/contrast/gain jitter of R and G
    depth_noise: float = 6.0   # std of added noise on the depth channel (0..255 units)


NO_AUGMENT = AugmentConfig(rotation=False, max_offset=0.0, scale=0.0, colour=0.0,
                           depth_noise=0.0)


def random_view(ext: int, size: int, rng: np.random.Generator,
                cfg: AugmentConfig) -> CropTransform:
    """A random crop transform of an extended square of side ``ext``."""
    angle = float(rng.uniform(0, 2 * math.pi)) if cfg.rotation else 0.0
    side = size * float(rng.uniform(1.0 - cfg.scale, 1.0 + cfg.scale))
    # keep the rotated crop inside the extended square: half-diagonal + offset <= ext / 2
    room = max(0.0, ext / 2 - side * math.sqrt(2) / 2)
    off = min(cfg.max_offset * side, room)
    dx, dy = rng.uniform(-off, off, size=2) if off > 0 else (0.0, 0.0)
    return CropTransform(Region(ext / 2 + float(dx), ext / 2 + float(dy), side), size, angle)


def photometric(image: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Colour jitter on R, G (brightness, contrast, per-channel gain) and depth-channel noise."""
    if cfg.colour <= 0 and cfg.depth_noise <= 0:
        return image
    img = image.astype(np.float32)
    if cfg.colour > 0:
        c = cfg.colour
        rg = img[..., :2]
        mean = rg.mean()
        rg = (rg - mean) * rng.uniform(1 - c, 1 + c) + mean * rng.uniform(1 - c, 1 + c)
        rg *= rng.uniform(1 - c / 3, 1 + c / 3, size=2)
        img[..., :2] = rg + rng.normal(0, rng.uniform(0, 4), size=rg.shape)
    if cfg.depth_noise > 0:
        img[..., 2] += rng.normal(0, rng.uniform(0, cfg.depth_noise), size=img.shape[:2])
    return np.clip(img, 0, 255).astype(np.uint8)


def augmented(image: np.ndarray, grasps: list[Grasp], size: int, rng: np.random.Generator,
              cfg: AugmentConfig) -> tuple[np.ndarray, list[Grasp]]:
    """One random view of an extended square and the grasps whose centre stays inside."""
    tf = random_view(image.shape[0], size, rng, cfg)
    out = photometric(tf.warp(image), rng, cfg)
    kept = [g for g in map(tf.to_input, grasps) if 0 <= g.x < size and 0 <= g.y < size]
    return out, kept
