"""Where a grasp's fingers and palm go in the sensed cloud: clear, raisable, or refused.

Points are in the grasp frame G (``planning.grasp_centring.to_grasp_frame``): x along the
closing axis, y along the approach (down into the object, so a smaller y is higher), z across
the fingers. ``jaw_obstacles`` looks at the volume each finger sweeps from its open position
to the object's edge, the space between the jaws and the palm's box. A low obstacle under a
jaw is cleared by raising the grasp while the pads still overlap the top of the target's
lower side by ``min_overlap``. Two options of ``SensedSceneConfig``, off by default:

* ``palm_raise``: raise it so over foreign points under the palm too (the target's own top
  under the palm means the grasp is as deep as the target allows: always refused);
* ``round_reach``: raise a target whose top is round across the jaws
  (``planning.grasp_centring.rounded_across``: a can lying across them) while the
  fingertips stay that far below its widest part (``round_widest``); by default such a
  target is not raised over: squeezed above its widest part, it turns out of the hand.

Neither is on by default: docs/measurement_history.md (2026-12-24, sixth stop) has what they
did on `dev` and `test` seeds.
"""

from __future__ import annotations

import numpy as np

from perception.gripper_model import GripperGeometry
from planning.grasp_centring import rounded_across
from planning.refusals import Refusal, Refused
from planning.sensed_config import SensedSceneConfig


def jaw_obstacles(foreign: np.ndarray, target: np.ndarray, width: float, opening: float,
                  g: GripperGeometry, cfg: SensedSceneConfig,
                  table_y: float | None = None) -> tuple[float | None, Refused | str]:
    """(how far to raise the grasp, "") for a clear or raisable grasp, else (None, why);
    ``foreign`` and ``target``: the cloud's points in the grasp frame; ``table_y``: the
    table's G.y below the grasp (None: unknown)."""
    across = np.abs(foreign[:, 2]) <= 0.5 * g.finger_width + cfg.jaw_margin
    tip, root = g.fingertip_below, g.fingertip_below - g.finger_length
    along = (foreign[:, 1] <= tip + cfg.jaw_margin) & (foreign[:, 1] >= root)
    x = np.abs(foreign[:, 0])
    swept = across & along & (x >= 0.5 * width) & (x <= 0.5 * opening + g.finger_thickness
                                                   + cfg.jaw_margin)
    between = (np.abs(foreign[:, 2]) <= 0.5 * g.finger_width) & along & (x < 0.5 * width)
    own = across & under_target(foreign, target, g, cfg)
    swept &= ~own
    between &= ~own
    palm_lift = _palm_lift(foreign, target, g, cfg)
    if palm_lift is None:
        return None, Refused(Refusal.PALM, "the palm would hit sensed points")
    if between.sum() >= cfg.min_points:
        return None, Refused(Refusal.BETWEEN_JAWS, "something foreign lies between the jaws")
    jaw_lift = 0.0
    if swept.sum() >= cfg.min_points:  # over the highest obstacle point in the swept volume
        jaw_lift = tip - float(np.sort(foreign[swept, 1])[cfg.min_points - 1]) \
            + cfg.raise_margin
    lift = max(palm_lift, jaw_lift)
    if lift <= 0.0:
        return 0.0, ""
    what = (f"a jaw lands on sensed points {1000 * (jaw_lift - cfg.raise_margin):.0f} mm "
            "above its fingertip" if jaw_lift >= palm_lift else
            f"the palm would hit sensed points unless raised {1000 * palm_lift:.0f} mm")
    code = Refusal.JAW_ON_NEIGHBOUR if jaw_lift >= palm_lift else Refusal.PALM
    overlap = tip - lift - lower_side_top(target, width, g, cfg)
    if overlap < cfg.min_overlap:
        pad = (f"a pad would overlap the target only {1000 * overlap:.0f} mm on its side"
               if overlap > 0 else f"a pad would stay {-1000 * overlap:.0f} mm above the "
               "target on its side")
        return None, Refused(code, f"{what} (raised, {pad})")
    if rounded_across(target, g, cfg.min_points):
        if cfg.round_reach is None:
            return None, Refused(code, f"{what}, and raised the pads would squeeze the round "
                                 "target above its widest part")
        reach = tip - lift - round_widest(target, width, g, table_y)
        if reach < cfg.round_reach:
            return None, Refused(code, (
                f"{what}, and raised the fingertips would stay {1000 * -reach:.0f} mm above "
                "the round target's widest part" if reach <= 0 else
                f"{what}, and raised the fingertips would reach only {1000 * reach:.0f} mm "
                "below the round target's widest part"))
    return lift, ""


def _palm_lift(foreign: np.ndarray, target: np.ndarray, g: GripperGeometry,
               cfg: SensedSceneConfig) -> float | None:
    """0 when the palm's box holds fewer than ``min_points`` points; else how far to raise the
    grasp so that every point under the palm (but ``min_points`` - 1) is below it, or None
    when the target's own points are in the box (the grasp is as deep as the target allows:
    raised over them, the pads would leave it) or ``palm_raise`` is off."""
    half = 0.5 * np.asarray(g.palm_size)
    bottom, top = -g.palm_depth + cfg.jaw_margin, -g.palm_depth - 2 * half[1]
    ys = []  # per point set: G.y of its points under the palm (at or above its underside)
    for points in (foreign, target):
        footprint = (np.abs(points[:, 0]) <= half[0]) & (np.abs(points[:, 2]) <= half[2])
        ys.append(points[footprint & (points[:, 1] <= bottom), 1])
    other, own = (int((y >= top).sum()) for y in ys)
    if own + other < cfg.min_points:
        return 0.0
    if not cfg.palm_raise or own >= cfg.min_points:
        return None
    return bottom - float(np.sort(np.concatenate(ys))[cfg.min_points - 1]) + cfg.raise_margin


def round_widest(target: np.ndarray, width: float, g: GripperGeometry,
                 table_y: float | None = None) -> float:
    """The widest part (G.y) of a target round across the jaws (a lying can's axis): its
    highest point in the fingers' band less half its ``width`` there, or halfway from that
    point down to the table (``table_y``), whichever is lower. The first is too high when the
    jaws span a chord of the can, the second when the can rests on something."""
    band = target[np.abs(target[:, 2]) <= 0.5 * g.finger_width]
    top = float(band[:, 1].min())
    return max(top + 0.5 * width, top if table_y is None else 0.5 * (top + table_y))


def lower_side_top(target: np.ndarray, width: float, g: GripperGeometry,
                   cfg: SensedSceneConfig) -> float:
    """The target's top (grasp frame: smallest G.y) where a pad meets it, on the side
    where it is lower: of its points between the jaws (in the fingers' band), the
    highest within the outer ``side_band`` of the width on each side, the lower of the
    two. A side with fewer than ``min_points`` there counts the highest point between
    the jaws (as does a target seen between them on neither side). On a box tilted or
    stepped across the jaws, raising the grasp over a neighbour may leave the pad on its
    low side above the box although the other pad overlaps the high side well: the box
    squeezes out as it is lifted."""
    between = target[(np.abs(target[:, 0]) < 0.5 * width)
                     & (np.abs(target[:, 2]) <= 0.5 * g.finger_width)]
    if not len(between):
        return 0.0
    top = float(between[:, 1].min())
    sides = [between[side * between[:, 0] > (0.5 - cfg.side_band) * width, 1]
             for side in (-1.0, 1.0)]
    return max((float(y.min()) if len(y) >= cfg.min_points else top) for y in sides)


def under_target(foreign: np.ndarray, target: np.ndarray, g: GripperGeometry,
                 cfg: SensedSceneConfig) -> np.ndarray:
    """Mask of the foreign points (grasp frame) inside the span the target's points cover
    along the closing axis within the jaws' band and below its highest point there: within
    the band (the caller's ``across``) they can only be the target's own side. The
    detection marks the face the template shows (its mapped outline); seen obliquely, away
    from the image centre, the walls below that face fall outside the outline. Anything
    on top of the target stays foreign, and so does anything beside it."""
    band = target[np.abs(target[:, 2]) <= 0.5 * g.finger_width + cfg.jaw_margin]
    if len(band) < cfg.min_points:
        return np.zeros(len(foreign), bool)
    lo, hi, top = band[:, 0].min(), band[:, 0].max(), band[:, 1].min()
    return ((foreign[:, 0] >= lo - cfg.jaw_margin) & (foreign[:, 0] <= hi + cfg.jaw_margin)
            & (foreign[:, 1] > top + cfg.jaw_margin))
