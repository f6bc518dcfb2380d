"""The README's "on top first" figure: a jello box on its side lying on a book.

    python tools/on_top_figure.py [--out docs/images/on_top.png]

Left: what the clear-the-table detector picked before (the book: its template outline mapped
into the scene, and its best grasp). Right: what it picks now (``perception.on_top``): the
pixels rising over the book's top inside that outline (tinted), and the network's best grasp
on them.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from pydrake.systems.framework import DiagramBuilder

from core.atomic_io import write_image
from perception.detector_system import GraspDetector
from perception.figures import draw_grasp
from perception.on_top import covering_blob
from perception.templates import TemplateLibrary
from station.scenes.staged import jello_on_book
from station.sim.builder import build_station
from station.sim.camera_io import capture, connect_camera
from station.sim.paths import DEFAULT_LIBRARY
from station.sim.scenario import load_scenario
from station.tasks.clear import unknown_grasper

CROP = (slice(120, 360), slice(160, 480))  # rows, columns around the two objects


def _panel(color: np.ndarray, detections, text: str, blob: np.ndarray | None) -> np.ndarray:
    img = cv2.cvtColor(np.ascontiguousarray(color[:, :, :3]), cv2.COLOR_RGB2BGR)
    if blob is not None:
        img[blob] = (0.5 * img[blob] + 0.5 * np.array([255, 0, 255])).astype(np.uint8)
    outline = detections.diagnostics.get("target_outline")
    if outline is not None and blob is None:
        cv2.polylines(img, [np.round(np.asarray(outline)).astype(np.int32)], True,
                      (0, 200, 0), 2, cv2.LINE_AA)
    draw_grasp(img, detections.candidates[0].image_grasp, thickness=2)
    img = cv2.resize(img[CROP], None, fx=1.5, fy=1.5)
    cv2.rectangle(img, (0, 0), (img.shape[1], 24), (255, 255, 255), -1)
    cv2.putText(img, text, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs/images/on_top.png")
    args = p.parse_args()
    scenario = load_scenario(None)
    station = build_station(scenario, jello_on_book())
    frame = capture(station, station.diagram.CreateDefaultContext())
    library, grasper = TemplateLibrary.load(DEFAULT_LIBRARY), unknown_grasper(scenario)
    builder = DiagramBuilder()
    st = builder.AddSystem(station.diagram)
    detectors = [builder.AddSystem(GraspDetector(library, intrinsics=station.intrinsics(),
                                                 any_target=True, unknown=grasper,
                                                 on_top_first=first)) for first in (False, True)]
    for det in detectors:
        connect_camera(builder, st, det)
    context = builder.Build().CreateDefaultContext()
    before, now = (d.GetOutputPort("candidates").Eval(d.GetMyContextFromRoot(context))
                   for d in detectors)
    diag = before.diagnostics
    blob = covering_blob(frame.depth, frame.K, frame.X_WC, diag["target_outline"],
                         diag["target_pixels"])
    figure = np.hstack([
        _panel(frame.color, before, f"before: {diag['target']} (outline) and its grasp", None),
        _panel(frame.color, now, f"now: what lies on the {now.diagnostics['on_top_of']} first",
               blob)])
    write_image(args.out, figure)
    print(f"{args.out}: before {diag['target']}, now {now.diagnostics['target']} "
          f"on top of {now.diagnostics['on_top_of']}")


if __name__ == "__main__":
    main()
