"""The README's "jaws on the widest part" figure: a grasp beside a standing can's axis.

    python tools/centring_figure.py [--out docs/images/centring.png]

A tuna can standing alone, seen by the station camera. Red: a grasp 20 mm beside the can's
axis, as a transferred rectangle may put it (its jaws would close on a 75 mm chord of the
85 mm can). Green: where the sensed planner's ``grasp_check`` moves it
(``planning.grasp_centring``), opened for the can's width.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from pydrake.math import RigidTransform

from core.atomic_io import write_image
from perception.grasp import GraspCandidate
from perception.grasp3d import grasp_point_height
from perception.labeler import project
from perception.scene_cloud import sense_cloud
from planning.run_pick import station_workspace
from planning.sensed_scene import SensedPlanningScene
from station.scenes.geometry import resting
from station.sim.builder import build_station
from station.sim.camera_io import capture
from station.sim.catalog import get_object
from station.sim.scenario import load_scenario
from station.sim.scene_spec import SceneSpec
from station.truth.oracle import top_down_rotation

CAN = (0.6, 0.0)
CROP = (slice(140, 340), slice(220, 420))  # rows, columns around the can


def _draw_jaws(img: np.ndarray, K, X_WC, X_WG: np.ndarray, opening: float, thickness: float,
               finger_width: float, bgr) -> None:
    """Each jaw's footprint at the grasp height, and the closing line between them."""
    x, z, o = X_WG[:3, 0], X_WG[:3, 2], X_WG[:3, 3]
    for side in (1.0, -1.0):
        inner = o + side * 0.5 * opening * x
        outer = inner + side * thickness * x
        corners = np.array([inner - 0.5 * finger_width * z, outer - 0.5 * finger_width * z,
                            outer + 0.5 * finger_width * z, inner + 0.5 * finger_width * z])
        cv2.polylines(img, [np.round(project(corners, K, X_WC)).astype(np.int32)], True, bgr,
                      2, cv2.LINE_AA)
    ends = np.round(project(np.array([o - 0.5 * opening * x, o + 0.5 * opening * x]), K,
                            X_WC)).astype(int)
    cv2.line(img, tuple(ends[0]), tuple(ends[1]), bgr, 1, cv2.LINE_AA)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs/images/centring.png")
    args = p.parse_args()
    scenario = load_scenario(None)
    can = resting(get_object("tuna_can"), CAN, 0.0)
    station = build_station(scenario, SceneSpec(0, "tuna_can", [can]))
    frame = capture(station, station.diagram.CreateDefaultContext())
    # the can's own pixels stand in for the detection: this figure is about the planner
    outline = cv2.findContours((frame.label == station.object_label("tuna_can")).astype(
        np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0][0][:, 0, :].astype(float)
    cloud = sense_cloud(frame.depth, frame.K, frame.X_WC, station_workspace(station), outline,
                        None)
    scene = SensedPlanningScene(station.diagram, station.plant, station.scene_graph,
                                station.plant.GetDefaultPositions(station.arm), cloud)
    X = RigidTransform(top_down_rotation(np.array([1.0, 0.0])),
                       [CAN[0], CAN[1] + 0.02, grasp_point_height(2 * can.position[2])])
    chord = GraspCandidate(X.GetAsMatrix4(), 1.0, 0.075, "figure")
    moved, why = scene.grasp_check(chord)
    if moved is None:
        raise SystemExit(f"grasp_check refused the grasp: {why}")
    g = scene.geometry
    img = cv2.cvtColor(np.ascontiguousarray(frame.color[:, :, :3]), cv2.COLOR_RGB2BGR)
    _draw_jaws(img, frame.K, frame.X_WC, chord.X_WG, chord.width, g.finger_thickness,
               g.finger_width, (0, 0, 255))
    _draw_jaws(img, frame.K, frame.X_WC, np.asarray(moved.X_WG), moved.width,
               g.finger_thickness, g.finger_width, (0, 170, 0))
    img = cv2.resize(img[CROP], None, fx=2.0, fy=2.0)
    cv2.rectangle(img, (0, 0), (img.shape[1], 44), (255, 255, 255), -1)
    for row, (text, bgr) in enumerate([
            (f"perceived: 20 mm beside the axis, a {1000 * chord.width:.0f} mm chord", (0, 0, 255)),
            (f"planned: on the axis, {1000 * moved.width:.0f} mm wide", (0, 130, 0))]):
        cv2.putText(img, text, (6, 17 + 20 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.5, bgr, 1,
                    cv2.LINE_AA)
    write_image(args.out, img)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
