"""KUKA LBR iiwa 14 arm (model `iiwa`) with Drake's iiwa14 joint structure.

Kinematics: base to J2 0.36 m, J2 to J4 0.42 m, J4 to J6 0.40 m, J6 to flange 0.126 m.
Link frames and their zero-configuration poses (model frame) follow Drake's `iiwa14` SDF, so
every joint turns about its child link's z axis and the axes alternate z / +y / z / -y / z / +y / z.
Limits are the datasheet values; masses and inertias are Drake's iiwa14 values.
"""

from __future__ import annotations

import math

import numpy as np

from . import sdf

PI = math.pi
# (name, position in model frame at q = 0, rpy in model frame)
LINK_POSES = [
    ("iiwa_link_0", (0, 0, 0), (0, 0, 0)),
    ("iiwa_link_1", (0, 0, 0.1575), (0, 0, 0)),
    ("iiwa_link_2", (0, 0, 0.36), (PI / 2, 0, PI)),
    ("iiwa_link_3", (0, 0, 0.5645), (0, 0, 0)),
    ("iiwa_link_4", (0, 0, 0.78), (PI / 2, 0, 0)),
    ("iiwa_link_5", (0, 0, 0.9645), (0, 0, PI)),
    ("iiwa_link_6", (0, 0, 1.18), (PI / 2, 0, PI)),
    ("iiwa_link_7", (0, 0, 1.261), (0, 0, 0)),
]
FLANGE_Z = 0.045  # tool flange above iiwa_link_7's frame (1.261 + 0.045 = 1.306)
# (mass kg, com in link frame, principal moments) -- Drake's iiwa14 values.
INERTIA = [
    (5.0, (-0.1, 0, 0.07), (0.05, 0.06, 0.03)),
    (5.76, (0, -0.03, 0.12), (0.033, 0.0333, 0.0123)),
    (6.35, (0.0003, 0.059, 0.042), (0.0305, 0.0304, 0.011)),
    (3.5, (0, 0.03, 0.13), (0.025, 0.0238, 0.0076)),
    (3.5, (0, 0.067, 0.034), (0.017, 0.006, 0.0164)),
    (3.5, (0.0001, 0.021, 0.076), (0.01, 0.0087, 0.00449)),
    (1.8, (0, 0.0006, 0.0004), (0.0049, 0.0047, 0.0036)),
    (1.2, (0, 0, 0.02), (0.001, 0.001, 0.001)),
]
# Datasheet limits for joints 1..7: position (deg), velocity (deg/s), torque (Nm).
POSITION_LIMIT_DEG = (170, 120, 170, 120, 170, 120, 175)
VELOCITY_LIMIT_DEG = (85, 85, 100, 75, 130, 135, 135)
EFFORT_LIMIT = (320, 320, 176, 176, 110, 40, 40)
DAMPING = 0.5  # N m s / rad
LINK_RADIUS = (0.09, 0.065, 0.065, 0.06, 0.06, 0.055, 0.05, 0.045)
ORANGE = (1.0, 0.42, 0.04, 1.0)
GREY = (0.55, 0.55, 0.58, 1.0)


def _rot(rpy: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cx, sx, cy, sy, cz, sz = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _segment(i: int) -> np.ndarray:
    """Vector from link i's origin to link i+1's origin (or the flange), in link i's frame."""
    p_i = np.array(LINK_POSES[i][1], dtype=float)
    if i + 1 < len(LINK_POSES):
        p_next = np.array(LINK_POSES[i + 1][1], dtype=float)
    else:
        p_next = p_i + np.array([0, 0, FLANGE_Z])
    v = _rot(LINK_POSES[i][2]).T @ (p_next - p_i)
    v[np.abs(v) < 1e-9] = 0.0
    return v


def _link_geometry(i: int) -> list[str]:
    """Capsule (or base cylinder) along the link's segment, visual and collision alike."""
    v = _segment(i)
    length = float(np.linalg.norm(v))
    r = LINK_RADIUS[i]
    mid = v / 2
    # The segment is along local z (rpy 0) or local y (roll 90 deg).
    rpy = (0, 0, 0) if abs(v[2]) > abs(v[1]) else (PI / 2, 0, 0)
    at = sdf.pose(mid, rpy)
    colour = GREY if i in (0, 7) else ORANGE
    if i in (0, 7):
        geom = cgeom = sdf.cylinder(r, length)
    else:
        # Collision slightly thinner so that neighbours-but-one never touch in folded poses.
        geom = sdf.capsule(r, max(length - 2 * r, 0.01))
        cgeom = sdf.capsule(r * 0.9, max(length - 2 * r, 0.01))
    return [
        sdf.visual("visual", geom, colour, at),
        sdf.collision("collision", cgeom, None, at),
    ]


def _joint(i: int) -> str:
    """Revolute joint i (1..7) between iiwa_link_{i-1} and iiwa_link_i, about the child's z."""
    q = math.radians(POSITION_LIMIT_DEG[i - 1])
    v = math.radians(VELOCITY_LIMIT_DEG[i - 1])
    return (
        f'<joint name="iiwa_joint_{i}" type="revolute">\n'
        f"  <parent>iiwa_link_{i - 1}</parent>\n"
        f"  <child>iiwa_link_{i}</child>\n"
        "  <axis>\n"
        "    <xyz>0 0 1</xyz>\n"
        f"    <limit><lower>{sdf.fmt(-q)}</lower><upper>{sdf.fmt(q)}</upper>"
        f"<effort>{sdf.fmt(EFFORT_LIMIT[i - 1])}</effort>"
        f"<velocity>{sdf.fmt(v)}</velocity></limit>\n"
        f"    <dynamics><damping>{sdf.fmt(DAMPING)}</damping></dynamics>\n"
        "  </axis>\n"
        "</joint>"
    )


def iiwa14_sdf() -> str:
    """The full arm SDF text."""
    body: list[str] = []
    for i, (name, xyz, rpy) in enumerate(LINK_POSES):
        mass, com, moments = INERTIA[i]
        elements = [sdf.inertial(mass, moments, com), *_link_geometry(i)]
        body.append(sdf.link(name, elements, sdf.pose(xyz, rpy)))
        if i > 0:
            body.append(_joint(i))
    body.append(
        '<frame name="iiwa_link_ee" attached_to="iiwa_link_7">\n'
        f"  {sdf.pose((0, 0, FLANGE_Z), relative_to='iiwa_link_7')}\n"
        "</frame>"
    )
    return sdf.model("iiwa", body)
