"""Measured visibility of the target: its pixels in the scene over its pixels when alone."""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from station.sim.camera_io import render_label

PARK_POSITION = np.array([5.0, 5.0, -2.0])  # far outside the camera's view


def visible_counts(scene_label: np.ndarray, alone_label: np.ndarray,
                   label_id: int) -> tuple[float, int, int]:
    """(fraction, pixels of ``label_id`` in the scene, its pixels alone): 0 when it shows no
    pixel alone."""
    seen = int(np.count_nonzero(scene_label == label_id))
    alone = int(np.count_nonzero(alone_label == label_id))
    return (seen / alone if alone > 0 else 0.0), seen, alone


def visible_fraction(station, root_context, target: str) -> tuple[float, int, int]:
    """(visible fraction, target pixels in the scene, target pixels rendered alone).

    The "alone" render moves every other object far out of view in a copy of the context
    and renders again from the same camera, so both counts use the same target pose.
    """
    alone_ctx = root_context.Clone()
    plant = station.plant
    plant_ctx = plant.GetMyMutableContextFromRoot(alone_ctx)
    for k, name in enumerate(station.objects):
        if name == target:
            continue
        body = station.object_body(name)
        plant.SetFreeBodyPose(plant_ctx, body, RigidTransform(PARK_POSITION + [k, 0.0, 0.0]))
    return visible_counts(render_label(station, root_context), render_label(station, alone_ctx),
                          station.object_label(target))
