"""Reading the station camera's images out of a Context as numpy arrays, and wiring the
camera into a grasp source."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

DETECTOR_PORTS = ("color_image", "depth_image", "X_WC")  # what a GraspDetector reads


def connect_camera(builder, station_system, system) -> None:
    """Connect the station camera's ``camera.<port>`` outputs (``station_system``: the
    station diagram added to ``builder``) to ``system``'s inputs of the same names
    (``DETECTOR_PORTS``)."""
    for port in DETECTOR_PORTS:
        builder.Connect(station_system.GetOutputPort(f"camera.{port}"),
                        system.GetInputPort(port))


@dataclass
class CameraFrame:
    """One synchronized RGB-D + label capture with the camera model."""

    color: np.ndarray  # HxWx3 uint8 RGB
    depth: np.ndarray  # HxW float32 metres (inf where nothing)
    label: np.ndarray  # HxW int32 render labels
    K: np.ndarray  # 3x3 intrinsics
    X_WC: np.ndarray  # 4x4 camera pose in world


def capture(station, root_context) -> CameraFrame:
    """Render the station camera in ``root_context`` (one render per image type)."""
    diagram = station.diagram
    color = diagram.GetOutputPort("camera.color_image").Eval(root_context)
    depth = diagram.GetOutputPort("camera.depth_image").Eval(root_context)
    label = diagram.GetOutputPort("camera.label_image").Eval(root_context)
    X_WC: RigidTransform = diagram.GetOutputPort("camera.X_WC").Eval(root_context)
    return CameraFrame(color=np.array(color.data[:, :, :3], dtype=np.uint8),
                       depth=np.array(depth.data[:, :, 0], dtype=np.float32),
                       label=np.array(label.data[:, :, 0], dtype=np.int32),
                       K=station.intrinsics(), X_WC=X_WC.GetAsMatrix4())


def render_label(station, root_context) -> np.ndarray:
    """Only the label image (cheap check of what is visible)."""
    label = station.diagram.GetOutputPort("camera.label_image").Eval(root_context)
    return np.array(label.data[:, :, 0], dtype=np.int32)


def save_frame(frame: CameraFrame, out_dir, prefix: str = "camera") -> dict[str, str]:
    """Write color / depth / label PNGs (+ float depth TIFF, metres) and return their paths."""
    from pathlib import Path

    import cv2
    import tifffile

    from core.atomic_io import atomic_output, write_image

    out = Path(out_dir)
    paths = {k: str(out / f"{prefix}_{k}.png") for k in ("color", "depth", "label")}
    write_image(paths["color"], cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
    depth = np.where(np.isfinite(frame.depth), frame.depth, np.nan)
    lo, hi = np.nanpercentile(depth, 1), np.nanpercentile(depth, 99)
    scaled = np.nan_to_num((depth - lo) / max(hi - lo, 1e-6), nan=1.0)
    depth_img = cv2.applyColorMap((255 * (1 - np.clip(scaled, 0, 1))).astype(np.uint8),
                                  cv2.COLORMAP_VIRIDIS)
    write_image(paths["depth"], depth_img)
    paths["depth_tiff"] = str(out / f"{prefix}_depth.tiff")
    with atomic_output(paths["depth_tiff"]) as tmp:
        tifffile.imwrite(tmp, frame.depth.astype(np.float32))
    rng = np.random.default_rng(0)
    palette = rng.integers(40, 255, size=(65536, 3), dtype=np.uint8)
    palette[0] = 0
    write_image(paths["label"], palette[np.clip(frame.label, 0, 65535)])
    return paths
