"""The parallel gripper's geometry, read once from its model file (the one source of truth).

Every module that needs the gripper's opening, finger thickness or fingertip depth (the grasp
lifter, the labeler, the oracle, the planner, the sensed planning scene) reads it from the SDF
that the simulation loads (``models/gripper/wsg50.sdf``), parsed here with the standard library
so that the perception core stays free of pydrake.

Conventions of the model (``tools/modelgen/gripper.py``): body x is the closing axis, body +y
the approach; each finger's pad face lies at the finger frame's x = 0 and the prismatic joints
put the pad faces at +-q; ``grasp_frame`` sits midway between the pads.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from core.errors import InputError

DEFAULT_GRIPPER_SDF = Path(__file__).resolve().parents[1] / "models" / "gripper" / "wsg50.sdf"
OPEN_MARGIN = 0.003  # m: the commanded "open" stays this far inside the stroke


@dataclass(frozen=True)
class GripperGeometry:
    """Dimensions of the parallel gripper (metres, in the grasp frame's axes)."""

    max_opening: float  # pad-to-pad at the joint limits
    finger_thickness: float  # pad + finger bar, along the closing axis
    fingertip_below: float  # how far the fingertips reach beyond the grasp frame (approach)
    pad_length: float  # pad extent along the approach
    finger_width: float  # finger extent across the closing axis
    finger_length: float  # finger extent along the approach, from the palm to the tip
    palm_depth: float  # palm face (finger roots) behind the grasp frame, along the approach
    palm_size: tuple[float, float, float]  # palm box (closing, approach, across)
    force_limit: float  # N, the finger joints' effort limit

    @property
    def open_width(self) -> float:
        """The opening commanded when "open" (a little inside the stroke)."""
        return self.max_opening - OPEN_MARGIN


def _floats(text: str | None) -> list[float]:
    return [float(v) for v in (text or "").split()]


def _pose_xyz(element: ET.Element) -> list[float]:
    pose = element.find("pose")
    return (_floats(pose.text) + [0.0] * 6)[:3] if pose is not None else [0.0, 0.0, 0.0]


def _box(link: ET.Element, name: str) -> tuple[list[float], list[float]]:
    """(centre xyz, size xyz) of the collision box ``name`` of ``link``."""
    for col in link.findall("collision"):
        if col.get("name") == name:
            size = col.find("geometry/box/size")
            if size is None:
                break
            return _pose_xyz(col), _floats(size.text)
    raise InputError(f"gripper model: link {link.get('name')!r} has no collision box {name!r}")


@functools.lru_cache(maxsize=4)
def load_gripper_geometry(path: str | Path = DEFAULT_GRIPPER_SDF) -> GripperGeometry:
    """Parse the gripper SDF at ``path`` into a ``GripperGeometry`` (cached per path)."""
    path = Path(path)
    try:
        model = ET.parse(path).getroot().find("model")
    except (OSError, ET.ParseError) as err:
        raise InputError(f"cannot read the gripper model {path}: {err}") from err
    if model is None:
        raise InputError(f"gripper model {path} has no <model>")
    links = {link.get("name"): link for link in model.findall("link")}
    joints = {j.get("name"): j for j in model.findall("joint")}
    try:
        finger, body = links["right_finger"], links["body"]
        limit = joints["right_finger_sliding_joint"].find("axis/limit")
        frame = next(f for f in model.findall("frame") if f.get("name") == "grasp_frame")
    except (KeyError, StopIteration) as err:
        raise InputError(f"gripper model {path} lacks {err}") from err
    stroke = max(abs(v) for v in (_floats(limit.findtext("lower")) +
                                  _floats(limit.findtext("upper"))))
    effort = _floats(limit.findtext("effort")) or [80.0]
    bar_at, bar = _box(finger, "finger_collision")
    pad_at, pad = _box(finger, "pad_collision")
    palm_at, palm = _box(body, "body_collision")
    grasp_y = _pose_xyz(frame)[1]
    tip_y = max(bar_at[1] + bar[1] / 2, pad_at[1] + pad[1] / 2)
    root_y = bar_at[1] - bar[1] / 2
    return GripperGeometry(
        max_opening=2.0 * stroke,
        finger_thickness=abs(bar_at[0]) + bar[0] / 2,
        fingertip_below=tip_y - grasp_y,
        pad_length=pad[1],
        finger_width=max(bar[2], pad[2]),
        finger_length=tip_y - root_y,
        palm_depth=grasp_y - (palm_at[1] + palm[1] / 2),
        palm_size=(palm[0], palm[1], palm[2]),
        force_limit=effort[0],
    )


def default_gripper() -> GripperGeometry:
    """The bundled gripper's geometry."""
    return load_gripper_geometry(DEFAULT_GRIPPER_SDF)
