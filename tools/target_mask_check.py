"""How well the sensed target matches the label image, over a batch run's scenes.

    PYTHONPATH=. python tools/target_mask_check.py RUN SCENARIO LIBRARY [METHOD]

For each episode of ``METHOD`` (default ``ours``) in ``RUN/episodes.jsonl`` whose scene is in
``RUN/scene_cache``, the target is detected on the scene's first camera frame and grown over
the depth image as the sensed pick cycle does (``perception.scene_cloud.grown_target``), with
its flank followed beyond the outline and without (``SIDE_GROW`` 0). Printed per object: the
share of the target's label pixels the sensed target misses, and the neighbours' pixels it
takes, as a share of the target's pixels (the simulator's label image is read here, by a
check, never by a method).
"""

from __future__ import annotations

import glob
import json
import sys

import numpy as np

from perception.detection import detect_candidates
from perception.observation import GraspObservation, target_region
from perception.scene_cloud import OUTLINE_GROW, grown_target, side_grow_px, world_image
from perception.templates import TemplateLibrary
from station.sim.builder import build_station
from station.sim.scenario import load_scenario
from station.sim.scene_spec import SceneSpec
from station.testing import capture_frame


def main(run: str, scenario_path: str, library: str, method: str = "ours") -> None:
    scenario = load_scenario(scenario_path)
    lib = TemplateLibrary.load(library)
    scenes = {}
    for path in glob.glob(f"{run}/scene_cache/*.json"):
        record = json.loads(open(path).read())
        if "scene" in record:
            scenes.setdefault(record["scene"]["seed"], record["scene"])
    totals: dict[tuple[str, bool], list[int]] = {}
    for line in open(f"{run}/episodes.jsonl"):
        episode = json.loads(line)
        if episode["method"] != method or episode["seed"] not in scenes:
            continue
        spec = SceneSpec.from_dict(scenes[episode["seed"]])
        station = build_station(scenario, spec)
        frame = capture_frame(station)
        found = detect_candidates(lib.get(spec.target), frame.color, frame.depth, frame.K,
                                  frame.X_WC, method)
        obs = GraspObservation.from_detections(found)
        if obs.outline is None:
            continue
        outline, seeds, _ = target_region(obs, frame.K, frame.X_WC)
        true = frame.label == station.object_label(spec.target)
        others = np.isin(frame.label, station.obstacle_labels(spec.target))
        height = world_image(frame.depth, frame.K, frame.X_WC)[2]
        for sides in (False, True):
            grow = side_grow_px(frame.K, frame.depth, seeds) if sides else OUTLINE_GROW
            sensed = grown_target(frame.depth, outline, seeds, height if sides else None, grow)
            row = totals.setdefault((spec.target, sides), [0, 0, 0])
            row[0] += int((true & ~sensed).sum())
            row[1] += int((sensed & others).sum())
            row[2] += int(true.sum())
    for (name, sides), (missed, taken, total) in sorted(totals.items()):
        print(f"{name:28s} flank {'followed' if sides else 'ignored '}: missed "
              f"{missed / total:.3f}, a neighbour's taken {taken / total:.3f} of the target's")


if __name__ == "__main__":
    main(*sys.argv[1:])
