"""How a held object moves in the hand: grasp, lift, then hold the arm still and watch.

    python tools/hold_test.py spatula 0.10     # grasp 10 cm from the centre along the long axis

Builds the station with one catalog object lying on the table at (0.6, 0), plans a
top-down grasp across it (on the truth scene), ``offset`` metres from its centre along its
long axis, runs approach, close and lift on the real station diagram, then holds the lift
configuration for ``--seconds`` and prints, every second, how far the object has moved and
turned in the gripper's frame since the lift ended. A grasp through the centre holds still;
one off the centre pivots about the jaws' axis under the object's weight.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from perception.grasp import GraspCandidate
from perception.grasp3d import grasp_point_height
from planning.grasp_planner import GraspPlan, plan_grasp
from planning.planning_scene import PlanningScene
from station.scenes.geometry import half_extent_along, long_axis_direction, resting
from station.sim.builder import build_station
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario
from station.sim.scene_spec import SceneSpec
from station.truth.oracle import top_down_rotation

STEP = 0.01  # s between arm commands
OPEN = 0.1  # m: the finger opening commanded before the grasp


class _Driver:
    """Steps the station with the arm and the fingers commanded through its inputs."""

    def __init__(self, station, context) -> None:
        self.station, self.simulator = station, Simulator(station.diagram, context)
        self.root = self.simulator.get_mutable_context()
        station.diagram.GetInputPort("wsg.force_limit").FixValue(
            self.root, station.scenario.gripper_force_limit)

    def follow(self, q_of_t, seconds: float, opening: float) -> None:
        """Command ``q_of_t(s)`` (s: seconds from now) and the opening for ``seconds``."""
        d = self.station.diagram
        t0 = t = self.root.get_time()
        while t < t0 + seconds - 1e-9:
            t = min(t0 + seconds, t + STEP)
            d.GetInputPort("iiwa.position").FixValue(self.root, q_of_t(t - t0))
            d.GetInputPort("wsg.position").FixValue(self.root, opening)
            self.simulator.AdvanceTo(t)

    def play(self, traj, opening: float) -> None:
        start, end = traj.start_time(), traj.end_time()
        self.follow(lambda s: traj.value(min(start + s, end)).ravel(), end - start, opening)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("object", help="catalog object name, e.g. spatula")
    p.add_argument("offset", type=float, help="m from the centre along the long axis")
    p.add_argument("--seconds", type=int, default=10)
    args = p.parse_args()

    scenario, info = load_scenario(), get_object(args.object)
    placed = resting(info, (0.6, 0.0), 0.0, lift=0.0)
    station = build_station(scenario, SceneSpec(0, args.object, [placed]))
    context = station.diagram.CreateDefaultContext()
    scene = PlanningScene(station.diagram, station.plant, station.scene_graph, context,
                          station.object_body(args.object))
    heading = long_axis_direction(info, 0.0)
    axis = np.array([math.cos(heading), math.sin(heading), 0.0])
    point = placed.pose().translation() + args.offset * axis
    point[2] = grasp_point_height(2.0 * info.resting_height())
    X_WG = RigidTransform(top_down_rotation(np.array([-axis[1], axis[0]])), point)
    width = 2.0 * half_extent_along(info, 0.0, heading + 0.5 * math.pi)
    plan = plan_grasp(scene, GraspCandidate(X_WG.GetAsMatrix4(), 1.0, width, "hold_test"),
                      scene.arm_positions())
    if not isinstance(plan, GraspPlan):
        raise SystemExit(f"no plan: {plan}")

    drive = _Driver(station, context)
    drive.play(plan.approach, OPEN)
    drive.follow(lambda s: plan.q["grasp"], 1.0, 0.0)  # close
    drive.play(plan.lift, 0.0)
    plant = station.plant
    plant_ctx = plant.GetMyContextFromRoot(drive.root)
    hand = plant.GetBodyByName("body", station.gripper)
    body = station.object_body(args.object)

    def in_hand() -> RigidTransform:
        return (plant.EvalBodyPoseInWorld(plant_ctx, hand).inverse()
                @ plant.EvalBodyPoseInWorld(plant_ctx, body))

    start = in_hand()
    print(f"{args.object}, grasp {1000 * args.offset:.0f} mm from the centre; object at "
          f"z = {plant.EvalBodyPoseInWorld(plant_ctx, body).translation()[2]:.3f} m after "
          "the lift")
    for second in range(1, args.seconds + 1):
        drive.follow(lambda s: plan.q["lift"], 1.0, 0.0)
        now = start.inverse() @ in_hand()
        turn = np.degrees(now.rotation().ToAngleAxis().angle())
        print(f"held {second:2d} s: moved {1000 * np.linalg.norm(now.translation()):6.2f} mm, "
              f"turned {turn:5.2f} deg in the hand")


if __name__ == "__main__":
    main()
