"""Where the sensed target says the jaws should close: pure geometry on the target's points.

A transferred grasp rectangle scores well on the Cornell metric yet may cross a round
object off its axis: on a standing can a rectangle 20 mm beside the axis closes on a chord,
the pads meet the wall at an angle and squeeze the can out of the hand. And a grasp raised
over a neighbour may squeeze a can lying on its side above its widest part, pushing it down
and out when lifted. Both show in the target's sensed points, in the grasp frame G (x the
closing axis, y the approach, pointing down, z across the fingers):

* ``centre_on_target`` slides the grasp across the fingers (G.z) to the middle of the
  offsets where the target is widest between the jaws, and along the closing axis to the
  middle of the target there, so that both pads touch at once (a box, as wide everywhere,
  keeps its offset); given the target's estimated centre of mass it slides instead to the
  offset nearest it among those widest ones unless the target is round there (a box held
  far from its centre pivots out of the pads under its own weight);
* ``rounded_across`` says whether the target's top falls away on both sides of the jaws'
  middle (a round profile): such a target is not raised over (its widest part is lower
  than the camera sees well);
* ``closing_extent`` is the target's extent along the closing line where the jaws are, and
  ``round_across`` says whether the target narrows like a circle to both sides of its
  widest part, with a chord centred on its axis (a standing can's top; not a box, whose
  chords shift as it narrows towards a corner); ``chord_shortfall`` is how much narrower
  the jaws' line is than the widest part of such a target (a circle's chord there when an
  end of the jaws' line is hidden): the planner refuses a grasp whose jaws close on a chord
  clearly narrower (a can squeezed beside its axis turns out of the hand as it is lifted).
"""

from __future__ import annotations

import numpy as np

from perception.gripper_model import GripperGeometry

MAX_SHIFT = 0.03  # m across the fingers
SHIFT_STEP = 0.002  # m between the offsets tried
SLIDE_STEP = 0.01  # m between the alternative poses of ``widest_poses``
WIDEST_TOL = 0.003  # m: offsets this close to the widest extent count as widest
LINE_HALF = 0.004  # m: the points within this of a closing line measure its extent
MIN_POINTS = 5
PAD_TAPER = 0.01  # m: ``pads_on_target``: the target's extent across the pads varies less
ROUND_DROP = 0.15  # of the half extent: a top falling away more on both sides is round
ROUND_OFFSET, ROUND_MIN_DROP = 0.025, 0.004  # m: ``round_across``: where, how much less
ROUND_MID_TOL = 0.005  # m: a round target's chords have their middles this close to its axis


def to_grasp_frame(X_WG: np.ndarray, points_W: np.ndarray) -> np.ndarray:
    """(N, 3) world points in the grasp frame of the 4x4 pose ``X_WG``."""
    X_GW = np.linalg.inv(np.asarray(X_WG, float))
    return np.asarray(points_W, float) @ X_GW[:3, :3].T + X_GW[:3, 3]


def _extent(points_G: np.ndarray, dz: float, half_width: float,
            min_points: int) -> tuple[float, float] | None:
    """(extent along x, its middle) of the points within ``half_width`` of offset ``dz``."""
    band = points_G[np.abs(points_G[:, 2] - dz) <= half_width]
    if len(band) < min_points:
        return None
    lo, hi = float(band[:, 0].min()), float(band[:, 0].max())
    return hi - lo, 0.5 * (lo + hi)


def _above_tips(X_WG: np.ndarray, target_W: np.ndarray,
                geometry: GripperGeometry) -> np.ndarray:
    """The target's points in the grasp frame of ``X_WG``, those above the fingertips."""
    pts = to_grasp_frame(X_WG, target_W)
    return pts[pts[:, 1] <= geometry.fingertip_below]


def closing_extent(X_WG: np.ndarray, target_W: np.ndarray, geometry: GripperGeometry,
                   min_points: int = MIN_POINTS) -> float | None:
    """The target's extent (m) along the closing line of the 4x4 grasp pose ``X_WG``, from
    its points above the fingertips within ``LINE_HALF`` of that line; None when fewer than
    ``min_points`` lie there."""
    row = _extent(_above_tips(np.asarray(X_WG, float), target_W, geometry), 0.0, LINE_HALF,
                  min_points)
    return None if row is None else row[0]


def pads_on_target(X_WG: np.ndarray, target_W: np.ndarray, geometry: GripperGeometry,
                   min_points: int = MIN_POINTS, foreign_W: np.ndarray | None = None,
                   max_taper: float = PAD_TAPER, lines: int = 3) -> bool:
    """Whether the target lies square between the pads: of ``lines`` closing lines from one
    edge of the pads to the other (``LINE_HALF`` inside them), the middle one crosses
    ``min_points`` of the target's points above the fingertips, and the target's extents on
    those that do differ by at most ``max_taper``. A middle line without them closes on air
    beside the target; a target much narrower at one edge of the pads than at the other is
    a corner between the jaws, which turns out of the hand or slips past a pad (a line past
    the target's end, with the middle one on it, is a pad partly over the end: it holds).
    A line on which ``foreign_W`` points within the gripper's stroke lie as high as the
    target's top or higher is hidden (something lies over or against the target there) and
    says nothing; with the middle one hidden the answer is yes (the jaw checks judge the
    neighbour)."""
    pts = _above_tips(np.asarray(X_WG, float), target_W, geometry)
    if not len(pts):
        return False
    half = max(0.0, 0.5 * geometry.finger_width - LINE_HALF)
    offsets = np.linspace(-half, half, lines)
    hidden = np.zeros(lines, bool)
    if foreign_W is not None and len(foreign_W):
        f = to_grasp_frame(np.asarray(X_WG, float), foreign_W)
        top = float(pts[:, 1].min())  # the target's highest point (G.y points down)
        f = f[(np.abs(f[:, 0]) <= 0.5 * geometry.max_opening) & (f[:, 1] <= top + LINE_HALF)]
        hidden = np.array([int((np.abs(f[:, 2] - dz) <= LINE_HALF).sum()) >= min_points
                           for dz in offsets])
    rows = [None if h else _extent(pts, float(dz), LINE_HALF, min_points)
            for dz, h in zip(offsets, hidden, strict=True)]
    if rows[lines // 2] is None and not hidden[lines // 2]:
        return False
    extents = [r[0] for r in rows if r is not None]
    return not extents or max(extents) - min(extents) <= max_taper


def _narrows(pts_G: np.ndarray, middle: tuple[float, float], min_points: int) -> bool:
    """Whether the points (grasp frame) ``ROUND_OFFSET`` to either side of the closing line
    (both measured) span at least ``ROUND_MIN_DROP`` less than the ``middle`` line's (extent,
    centre), at least one of them centred within ``ROUND_MID_TOL`` of it as a circle's
    parallel chords are (the other side may be partly hidden by a neighbour). A box turned to
    the line narrows towards its corners, but the chords' centres shift to both sides."""
    sides = [_extent(pts_G, dz, LINE_HALF, min_points) for dz in (-ROUND_OFFSET, ROUND_OFFSET)]
    return (all(side is not None and side[0] <= middle[0] - ROUND_MIN_DROP for side in sides)
            and any(abs(side[1] - middle[1]) <= ROUND_MID_TOL for side in sides))


def round_across(X_WG: np.ndarray, target_W: np.ndarray, geometry: GripperGeometry,
                 min_points: int = MIN_POINTS) -> bool:
    """Whether the target, seen from above, narrows like a circle across the fingers of the
    grasp pose ``X_WG`` (at its widest part): its extent along the closing line
    ``ROUND_OFFSET`` to either side (both measured) is at least ``ROUND_MIN_DROP`` less than
    at ``X_WG``. A circle 66-86 mm across drops 11-15 mm there (6-8 mm with the pose 5 mm
    off its axis); a box, as wide beside its middle as on it, does not drop, and a target
    that does not say (too few points to a side) is not round."""
    pts = _above_tips(np.asarray(X_WG, float), target_W, geometry)
    middle = _extent(pts, 0.0, LINE_HALF, min_points)
    return middle is not None and _narrows(pts, middle, min_points)


def chord_shortfall(X_widest: np.ndarray, X_jaws: np.ndarray, target_W: np.ndarray,
                    geometry: GripperGeometry, min_points: int = MIN_POINTS) -> float | None:
    """How much narrower (m) the target is along the closing line of the grasp pose
    ``X_jaws`` (the same orientation as ``X_widest``) than along that of ``X_widest`` (its
    widest part), for a target that is ``round_across`` at ``X_widest``; None when it is not
    round there or an extent is unknown. When the jaws' chord is not centred within
    ``ROUND_MID_TOL`` on the widest one (an end of it is hidden, so its seen extent says
    nothing), the chord of a circle as wide as the widest part at the jaws' offset is taken.
    A box's extent does not fall away beside its middle: a chord of it holds."""
    X_widest, X_jaws = np.asarray(X_widest, float), np.asarray(X_jaws, float)
    pts = _above_tips(X_widest, target_W, geometry)
    middle = _extent(pts, 0.0, LINE_HALF, min_points)
    if middle is None or not _narrows(pts, middle, min_points):
        return None
    jaws = _extent(_above_tips(X_jaws, target_W, geometry), 0.0, LINE_HALF, min_points)
    if jaws is None:
        return None
    centre_G = to_grasp_frame(X_widest, (X_jaws[:3, :3] @ [jaws[1], 0.0, 0.0]
                                         + X_jaws[:3, 3])[None])[0]  # the jaws' chord middle
    if abs(centre_G[0] - middle[1]) <= ROUND_MID_TOL:
        return middle[0] - jaws[0]
    half = 0.5 * middle[0]
    return middle[0] - 2.0 * float(np.sqrt(max(0.0, half * half - centre_G[2] ** 2)))


def centre_on_target(X_WG: np.ndarray, target_W: np.ndarray, width: float,
                     geometry: GripperGeometry, min_points: int = MIN_POINTS,
                     toward: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
    """(the grasp pose moved onto the target's widest part, the width there) or None when
    the target's points above the fingertips do not say (fewer than ``min_points`` on the
    closing line).

    Offsets across the fingers from -``MAX_SHIFT`` to ``MAX_SHIFT``: the target's extent
    along the closing line at each (its points within ``LINE_HALF`` of it); of the
    contiguous offsets around the widest one that come within ``WIDEST_TOL`` of it, the
    middle one, or with ``toward`` (a world point: the target's estimated centre of mass)
    the one nearest that point's offset unless the target narrows like a circle there (a
    can keeps its axis); then the closing axis is centred on the target's
    extent there. The width is at least ``width``."""
    poses = widest_poses(X_WG, target_W, width, geometry, min_points, toward)
    return poses[0] if poses else None


def widest_poses(X_WG: np.ndarray, target_W: np.ndarray, width: float,
                 geometry: GripperGeometry, min_points: int = MIN_POINTS,
                 toward: np.ndarray | None = None,
                 step: float = SLIDE_STEP) -> list[tuple[np.ndarray, float]]:
    """``centre_on_target``'s pose first, then the other offsets of the same widest run
    every ``step`` (m), nearest first: where a neighbour leans over the chosen place, the
    jaws may still close on the target's widest part beside it (along a lying can's axis,
    along a box). A target that narrows like a circle there (a standing can) keeps its axis:
    no other pose. Empty when the target's points do not say."""
    X_WG = np.asarray(X_WG, float)
    pts = _above_tips(X_WG, target_W, geometry)
    offsets = np.arange(-MAX_SHIFT, MAX_SHIFT + 1e-9, SHIFT_STEP)
    rows = [_extent(pts, float(dz), LINE_HALF, min_points) for dz in offsets]
    known = [i for i, r in enumerate(rows) if r is not None]
    if not known or rows[len(offsets) // 2] is None:
        return []
    widest = max(rows[i][0] for i in known)
    best = max(known, key=lambda i: (rows[i][0], -abs(offsets[i])))
    lo = hi = best
    while lo - 1 >= 0 and rows[lo - 1] is not None and rows[lo - 1][0] >= widest - WIDEST_TOL:
        lo -= 1
    while hi + 1 < len(rows) and rows[hi + 1] is not None and \
            rows[hi + 1][0] >= widest - WIDEST_TOL:
        hi += 1
    dz = 0.5 * (offsets[lo] + offsets[hi])
    row = _extent(pts, float(dz), LINE_HALF, min_points) or rows[best]
    round_here = _narrows(pts - [0.0, 0.0, dz], row, min_points)
    if toward is not None and not round_here:
        aim = to_grasp_frame(X_WG, np.asarray(toward, float).reshape(1, 3))[0, 2]
        dz = float(offsets[lo + int(np.argmin(np.abs(offsets[lo:hi + 1] - aim)))])
    others = [] if round_here else sorted((float(o) for o in offsets[lo:hi + 1]),
                                          key=lambda o: abs(o - dz))
    out = []
    for offset in _spaced([float(dz), *others], step):
        extent, middle = _extent(pts, offset, LINE_HALF, min_points) or rows[best]
        moved = X_WG.copy()
        moved[:3, 3] = X_WG[:3, 3] + X_WG[:3, 0] * middle + X_WG[:3, 2] * offset
        out.append((moved, max(float(width), extent)))
    return out


def _spaced(offsets: list[float], step: float) -> list[float]:
    """``offsets`` in order, without those within ``step`` of one kept before them."""
    kept: list[float] = []
    for o in offsets:
        if all(abs(o - k) >= step - 1e-9 for k in kept):
            kept.append(o)
    return kept


def rounded_across(target_G: np.ndarray, geometry: GripperGeometry,
                   min_points: int = MIN_POINTS) -> bool:
    """Whether the target's top falls away on both sides of the closing axis (a can lying
    across the jaws, not a box): the median height of its points in the outer quarters of
    its extent in the finger band lies more than ``ROUND_DROP`` x half that extent below the
    median of the middle half, on both sides."""
    band = target_G[np.abs(target_G[:, 2]) <= 0.5 * geometry.finger_width]
    if len(band) < 3 * min_points:
        return False
    x, y = band[:, 0], band[:, 1]
    lo, hi = float(x.min()), float(x.max())
    quarter = 0.25 * (hi - lo)
    parts = (x <= lo + quarter, np.abs(x - 0.5 * (lo + hi)) <= quarter, x >= hi - quarter)
    if min(int(m.sum()) for m in parts) < min_points:
        return False
    left, middle, right = (float(np.median(y[m])) for m in parts)
    return min(left, right) - middle > ROUND_DROP * 2.0 * quarter  # G.y points down
