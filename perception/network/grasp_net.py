"""``GraspNet``: the FCGN detector behind an image-in, grasps-out interface.

``predict(rgb, depth)`` prepares the RG-D input (label-free crop, see ``perception.preprocess``),
runs the detector and returns grasps in ORIGINAL image pixels, best first. With
``depth=None`` the network sees the plain RGB image (blue channel kept): weights trained on
RG-D then lose their depth cue, so prefer weights trained with ``--rgb-only`` for that case.
"""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import torch

from core.atomic_io import atomic_output
from core.errors import InputError
from perception.grasp import Grasp
from perception.network.anchors import STRIDE
from perception.network.fcgn import FCGN, FCGNConfig, select_grasps, to_tensor
from perception.preprocess import CropTransform, Region, object_region, prepare, rgd_image

_SELECT_ARGS = ("max_grasps", "min_score", "nms_iou")
_SELECT_DEFAULTS = {"max_grasps": 30, "min_score": 0.05, "nms_iou": 0.3}


def angle_bins(theta: np.ndarray, n_bins: int) -> np.ndarray:
    """0-based orientation bin of angles (wrapped to [-pi/2, pi/2))."""
    t = np.remainder(np.asarray(theta) + math.pi / 2, math.pi)
    return np.clip((t / (math.pi / n_bins)).astype(int), 0, n_bins - 1)


def view_transforms(region: Region, size: int, views: int) -> list[CropTransform]:
    """``views`` crops of ``region``: rotations in 180/views deg steps, every other one
    shifted by half a feature cell (``STRIDE / 2`` input pixels) along both axes."""
    shift = STRIDE / 2 * region.side / size
    out = []
    for k in range(views):
        d = shift if k % 2 else 0.0
        r = Region(region.cx + d, region.cy + d, region.side)
        out.append(CropTransform(r, size, math.pi * k / views))
    return out


class GraspNet:
    """A trained (or fresh) FCGN detector with its configuration."""

    def __init__(self, config: FCGNConfig | None = None, model: FCGN | None = None,
                 meta: dict | None = None) -> None:
        self.model = model or FCGN(config)
        self.config = self.model.cfg
        self.meta = dict(meta or {})
        self.model.eval()

    @classmethod
    def load_weights(cls, path: Path | str) -> GraspNet:
        """Load a checkpoint written by :meth:`save` (or by training)."""
        return cls.load_checkpoint(path)[0]

    @classmethod
    def load_checkpoint(cls, path: Path | str) -> tuple[GraspNet, dict]:
        """(the network, the whole checkpoint dict: step, optimiser state, ...) from one read
        of ``path``; InputError naming the file when it is missing or corrupt."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"weights file {path} does not exist")
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
            if not isinstance(ckpt, dict) or "config" not in ckpt or "model" not in ckpt:
                raise TypeError(f"holds a {type(ckpt).__name__}, not an occgrasp checkpoint "
                                "(a dict with 'config' and 'model', as `occgrasp train` writes)")
            model = FCGN(FCGNConfig.from_dict(ckpt["config"]))
            try:
                model.load_state_dict(ckpt["model"])
            except RuntimeError as err:  # torch lists every key: say it in one line
                lines = [line.strip() for line in str(err).splitlines() if line.strip()]
                detail = lines[1] if len(lines) > 1 else lines[0] if lines else ""
                raise InputError(f"weights file {path}: its config (backbone "
                                 f"{ckpt['config'].get('backbone')!r}) disagrees with its "
                                 f"weights ({max(1, len(lines) - 1)} mismatched entries; "
                                 f"first: {detail[:160]})") from None
        except InputError:
            raise
        except (pickle.UnpicklingError, KeyError, RuntimeError, TypeError, ValueError,
                EOFError, AttributeError, OSError) as err:  # OSError: a truncated zip archive
            raise InputError(f"corrupt or incompatible weights file {path}: {err}") from err
        return cls(model=model, meta=ckpt.get("meta", {})), ckpt

    def save(self, path: Path | str, **extra: object) -> None:
        """Write config + weights (+ ``meta`` and any extra entries, e.g. optimiser state)."""
        ckpt = {"config": self.config.as_dict(), "model": self.model.state_dict(),
                "meta": self.meta, **extra}
        with atomic_output(path) as tmp:
            torch.save(ckpt, tmp)

    def predict_input(self, images: np.ndarray, **kwargs: float) -> list[list[Grasp]]:
        """Detect on prepared (B, S, S, 3) uint8 inputs; grasps in input pixels."""
        self.model.eval()
        dets = self.model.detect(to_tensor(images), **kwargs)
        return [[Grasp(*map(float, row)) for row in d] for d in dets]

    def predict(self, rgb: np.ndarray, depth: np.ndarray | None = None, views: int = 1,
                **kwargs: float) -> list[Grasp]:
        """Grasps (best first) for an HxWx3 uint8 RGB image and HxW depth (metres) or None.

        ``views`` > 1 pools the candidates of that many views of the crop (rotated by
        180/views deg steps, every other one shifted by half a feature cell) before the
        selection: more distinct grasps, spread over the whole object (for templates).
        Keyword arguments go to ``FCGN.candidates`` / ``select_grasps``.
        """
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"expected an HxWx3 uint8 RGB image, got {rgb.dtype} {rgb.shape}")
        if depth is not None and np.asarray(depth).shape != rgb.shape[:2]:
            raise InputError(f"depth shape {np.asarray(depth).shape} != image {rgb.shape[:2]}")
        select = {k: kwargs.pop(k) for k in _SELECT_ARGS if k in kwargs}
        if views <= 1:
            image, tf = prepare(rgb, depth, self.config.input_size)
            grasps = self.predict_input(image[None], **kwargs, **select)[0]
            return [tf.to_image(g) for g in grasps]
        region = object_region(rgb, depth)
        rgd = rgd_image(rgb, depth, region)
        rows = []
        self.model.eval()
        for tf in view_transforms(region, self.config.input_size, views):
            cand, _ = self.model.candidates(to_tensor(tf.warp(rgd)[None]), **kwargs)[0]
            for g in (tf.to_image(Grasp(*map(float, c))) for c in cand):
                rows.append((g.x, g.y, g.w, g.h, g.theta, g.score))
        cand = np.asarray(rows, dtype=float).reshape(-1, 6)
        classes = angle_bins(cand[:, 4], self.config.n_bins)
        opts = {**_SELECT_DEFAULTS, **select}
        picked = select_grasps(cand, classes, int(opts["max_grasps"]), opts["min_score"],
                               opts["nms_iou"])
        return [Grasp(*map(float, row)) for row in picked]

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.model.parameters())
