"""``GraspNet``: the FCGN detector behind an image-in, grasps-out interface.

``predict(rgb, depth)`` prepares the RG-D input (label-free crop, see ``perception.preprocess``),
runs the detector and returns grasps in ORIGINAL image pixels, best first. With
``depth=None`` the network sees the plain RGB image (blue channel kept): weights trained on
RG-D then lose their depth cue, so prefer weights trained with ``--rgb-only`` for that case.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import torch

from perception.errors import InputError
from perception.grasp import Grasp
from perception.network.fcgn import FCGN, FCGNConfig, to_tensor
from perception.preprocess import prepare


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
        path = Path(path)
        if not path.is_file():
            raise InputError(f"weights file {path} does not exist")
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
            model = FCGN(FCGNConfig.from_dict(ckpt["config"]))
            model.load_state_dict(ckpt["model"])
        except (pickle.UnpicklingError, KeyError, RuntimeError, TypeError, ValueError,
                EOFError, AttributeError) as err:
            raise InputError(f"corrupt or incompatible weights file {path}: {err}") from err
        return cls(model=model, meta=ckpt.get("meta", {}))

    def save(self, path: Path | str, **extra: object) -> None:
        """Write config + weights (+ ``meta`` and any extra entries, e.g. optimiser state)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        ckpt = {"config": self.config.as_dict(), "model": self.model.state_dict(),
                "meta": self.meta, **extra}
        tmp = path.with_name(path.name + ".tmp")
        torch.save(ckpt, tmp)
        tmp.replace(path)

    def predict_input(self, images: np.ndarray, **kwargs: float) -> list[list[Grasp]]:
        """Detect on prepared (B, S, S, 3) uint8 inputs; grasps in input pixels."""
        self.model.eval()
        dets = self.model.detect(to_tensor(images), **kwargs)
        return [[Grasp(*map(float, row)) for row in d] for d in dets]

    def predict(self, rgb: np.ndarray, depth: np.ndarray | None = None,
                **kwargs: float) -> list[Grasp]:
        """Grasps (best first) for an HxWx3 uint8 RGB image and HxW depth (metres) or None."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise InputError(f"expected an HxWx3 uint8 RGB image, got {rgb.dtype} {rgb.shape}")
        if depth is not None and np.asarray(depth).shape != rgb.shape[:2]:
            raise InputError(f"depth shape {np.asarray(depth).shape} != image {rgb.shape[:2]}")
        image, tf = prepare(rgb, depth, self.config.input_size)
        grasps = self.predict_input(image[None], **kwargs)[0]
        return [tf.to_image(g) for g in grasps]

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.model.parameters())
