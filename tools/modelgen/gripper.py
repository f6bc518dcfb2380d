"""Schunk WSG 50-style parallel gripper (model `wsg`).

Body frame: welded to the arm at its origin; body +y is the approach direction (fingers extend
along +y), body x is the closing axis. The body box spans y in [-0.069, -0.019]; its back face
touches the arm flange (the weld sits 0.069 m beyond it). Each finger link's frame coincides with
the body frame at q = 0 and its pad face lies in the finger frame's x = 0 plane, so
joint q = +-0.055 puts the pad faces at x = +-0.055 (opening 0.110 m) and q = 0 closes them.
"""

from __future__ import annotations

from . import sdf

BODY_SIZE = (0.146, 0.05, 0.073)
BODY_Y = -0.044  # body box centre along y
FINGER_ROOT_Y = BODY_Y + BODY_SIZE[1] / 2  # -0.019
FINGER_LENGTH = 0.09  # beyond the body
FINGER_THICK = 0.014  # along x, behind the pad
FINGER_WIDTH = 0.025  # along z
PAD_THICK = 0.004
PAD_LENGTH = 0.035
TIP_Y = FINGER_ROOT_Y + FINGER_LENGTH
PAD_Y = TIP_Y - PAD_LENGTH / 2  # pad centre along y == grasp_frame y
FINGER_MASS = 0.08
BODY_MASS = 1.0
STROKE = 0.055
EFFORT = 80.0
PAD_CONTACT = sdf.Contact(
    mu_static=1.0, mu_dynamic=1.0, dissipation=5.0, stiffness=1e5, hydro_modulus=1e7
)
FINGER_CONTACT = sdf.Contact(mu_static=0.5, mu_dynamic=0.4, dissipation=5.0, stiffness=1e5)
DARK = (0.2, 0.2, 0.22, 1.0)
METAL = (0.7, 0.7, 0.72, 1.0)
RUBBER = (0.05, 0.05, 0.05, 1.0)


def _finger(name: str, side: float) -> str:
    """Finger link; side = -1 for the left finger (on -x), +1 for the right one."""
    bar_size = (FINGER_THICK, FINGER_LENGTH, FINGER_WIDTH)
    bar_at = sdf.pose((side * (PAD_THICK + FINGER_THICK / 2), FINGER_ROOT_Y + FINGER_LENGTH / 2, 0))
    pad_size = (PAD_THICK, PAD_LENGTH, FINGER_WIDTH)
    pad_at = sdf.pose((side * PAD_THICK / 2, PAD_Y, 0))
    com = (side * (PAD_THICK + FINGER_THICK / 2), FINGER_ROOT_Y + FINGER_LENGTH / 2, 0)
    body = [
        sdf.inertial(FINGER_MASS, sdf.box_inertia(FINGER_MASS, bar_size), com),
        sdf.visual("finger_visual", sdf.box(bar_size), METAL, bar_at),
        sdf.visual("pad_visual", sdf.box(pad_size), RUBBER, pad_at),
        sdf.collision("finger_collision", sdf.box(bar_size), FINGER_CONTACT, bar_at),
        sdf.collision("pad_collision", sdf.box(pad_size), PAD_CONTACT, pad_at),
    ]
    return sdf.link(name, body, sdf.pose())


def _slider(name: str, child: str, lower: float, upper: float) -> str:
    """Prismatic joint along the body's x axis."""
    return (
        f'<joint name="{name}" type="prismatic">\n'
        "  <parent>body</parent>\n"
        f"  <child>{child}</child>\n"
        "  <axis>\n"
        '    <xyz expressed_in="body">1 0 0</xyz>\n'
        f"    <limit><lower>{sdf.fmt(lower)}</lower><upper>{sdf.fmt(upper)}</upper>"
        f"<effort>{sdf.fmt(EFFORT)}</effort><velocity>0.42</velocity></limit>\n"
        "    <dynamics><damping>0</damping></dynamics>\n"
        "  </axis>\n"
        "</joint>"
    )


def wsg50_sdf() -> str:
    """The full gripper SDF text."""
    at = sdf.pose((0, BODY_Y, 0))
    body_link = sdf.link(
        "body",
        [
            sdf.inertial(BODY_MASS, sdf.box_inertia(BODY_MASS, BODY_SIZE), (0, BODY_Y, 0)),
            sdf.visual("body_visual", sdf.box(BODY_SIZE), DARK, at),
            sdf.collision("body_collision", sdf.box(BODY_SIZE), FINGER_CONTACT, at),
        ],
        sdf.pose(),
    )
    parts = [
        body_link,
        _finger("left_finger", -1.0),
        _finger("right_finger", 1.0),
        _slider("left_finger_sliding_joint", "left_finger", -STROKE, 0.0),
        _slider("right_finger_sliding_joint", "right_finger", 0.0, STROKE),
        '<frame name="grasp_frame" attached_to="body">\n'
        f"  {sdf.pose((0, PAD_Y, 0), relative_to='body')}\n"
        "</frame>",
        sdf.filter_group("gripper", ["body", "left_finger", "right_finger"]),
    ]
    return sdf.model("wsg", parts)
