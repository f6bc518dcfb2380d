"""The grip force is the WSG controller's gain times the opening, up to the force limit.

Drake's ``SchunkWsgPositionController`` grips with min(kp x (commanded - opening), force
limit). At the station's gain (``Scenario.gripper_kp``, Drake's default 200 N/m) the fingers
commanded shut on a 39 mm wide box press with about 8 N, and the YCB sugar box (0.514 kg)
standing on its long edge slides out of the pads as it is lifted; at 2000 N/m the grip
saturates at the force limit and holds it. (The stronger grip is not the default: it also
carries an occluder resting on the target into the bin; docs/measurement_history.md.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from ycb_marks import needs_ycb

from perception.grasp import GraspCandidate
from planning.pick_modes import Failure, Mode
from station.sim.builder import build_station
from station.sim.scenario import load_scenario, with_object_set
from station.sim.scene_spec import PlacedObject, SceneSpec
from station.testing import run_cycle
from station.truth.oracle import top_down_rotation

SUGAR = "004_sugar_box"
SIZE = (0.0867, 0.1703, 0.0391)  # its collision box (m), from the model file


def _standing_sugar_box(scenario):
    """The sugar box standing on its long edge at (0.6, 0): 87 mm tall, 39 mm across y."""
    R = RotationMatrix(np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]))  # box x up, z along y
    spec = SceneSpec(0, SUGAR, [PlacedObject.from_pose(
        SUGAR, RigidTransform(R, [0.6, 0.0, 0.5 * SIZE[0] + 0.001]))])
    return build_station(scenario, spec)


def _pick(scenario):
    station = _standing_sugar_box(scenario)
    X = RigidTransform(top_down_rotation(np.array([0.0, 1.0])), [0.6, 0.0, SIZE[0]])
    grasp = GraspCandidate(X.GetAsMatrix4(), 1.0, SIZE[2], "test")
    return run_cycle(station, [grasp], target=SUGAR, truth=True,
                     pick={"max_retries": 0}, timeout=20.0)


@needs_ycb
def test_a_heavy_narrow_box_slips_at_the_default_gain_and_is_held_at_the_force_limit():
    ycb = with_object_set(load_scenario(), "ycb")
    weak = _pick(ycb)
    assert weak.mode == Mode.FAILED.value and weak.status.failure is Failure.MISSED
    assert weak.in_bin == []
    held = _pick(dataclasses.replace(ycb, gripper_kp=2000.0))  # 78 N at 39 mm: the limit
    assert held.mode == Mode.DONE.value and held.in_bin == [SUGAR], held.reason
