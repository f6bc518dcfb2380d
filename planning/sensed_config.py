"""``SensedSceneConfig``: the tolerances of the sensed planning scene's cloud checks
(``planning.sensed_scene``, ``planning.jaw_clearance``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SensedSceneConfig:
    """Tolerances of the cloud checks."""

    wide_clearance: float = 0.02  # m per side between an open pad and the object (first try)
    narrow_clearance: float = 0.008  # m per side (second try)
    jaw_margin: float = 0.004  # m grown around each jaw's swept volume
    min_overlap: float = 0.012  # m of pad below the target's top when raised over an obstacle,
    side_band: float = 0.25  # ... on each pad's side (its outer quarter of the width)
    round_reach: float | None = None  # m of fingertip below a round top's widest part when
    #                                   raised over an obstacle (None: a round top is not)
    palm_raise: bool = False  # raise the grasp over foreign points under the palm as well
    centre: bool = True  # move each grasp onto the target's widest part first (fallback: as is)
    toward_centre: bool = True  # ... the widest offset nearest the target's estimated centre
    slides: int = 6  # ... then (both refused) this many other widest offsets, nearest first
    shed_offset: float = 0.0  # m: a covered target gripped weakly slides towards the point
    #   this far from its whole centre away from what lies on it (``SceneCloud.cover_centre``):
    #   held off its centre it pivots in the pads and that slides off (through its centre it
    #   is carried along); 0: towards its visible centre like any other
    pads_on_target: bool = True  # refuse a pose the target is not square between the pads at
    max_chord_shortfall: float = 0.006  # m: the fallback's jaws close on at most this less
    raise_margin: float = 0.005  # m above the highest obstacle point under a jaw
    min_points: int = 5  # fewer foreign points than this in a volume are sensor noise
    max_cover: float = 0.02  # share of the target's outline seen covered above which
    #                          something lies on it (``SceneCloud.covered``)
    extrude_step: float = 0.01  # m between the extruded copies of the target's points
    table_z: float = 0.0
