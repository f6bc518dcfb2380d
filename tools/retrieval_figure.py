"""The README's retrieval figure: what the camera sees before each attempt of one episode.

    python tools/retrieval_figure.py [--seed 8196] [--out docs/images/retrieval.png]

Runs ``station.tasks.retrieve.run_retrieval`` (method ``ours``, a ``pile`` scene of the
``dev`` split) and saves the colour image at the start of each attempt, side by side, each
captioned with the attempt's role, object and outcome, and the image after the last one.
"""

from __future__ import annotations

import argparse

import numpy as np
from episode_hooks import route_attempts

from core.atomic_io import write_image
from perception.figures import captioned_panel
from station.sim.camera_io import capture
from station.tasks import retrieve as retrieve_task

PANEL_W = 320


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=8196)
    p.add_argument("--visible", type=float, default=0.49381800463745895)
    p.add_argument("--out", default="docs/images/retrieval.png")
    args = p.parse_args()

    frames: list[np.ndarray] = []
    last: list[np.ndarray] = []  # the image after the latest attempt

    def looking(station, simulator, cycle, until, advance):  # the image before the attempt
        root = simulator.get_context()
        frames.append(capture(station, station.diagram.GetMyContextFromRoot(root)).color)
        status = advance(simulator, cycle, until)
        last[:] = [capture(station, station.diagram.GetMyContextFromRoot(root)).color]
        return status

    route_attempts(retrieve_task, looking)
    record = retrieve_task.run_retrieval(retrieve_task.EpisodeConfig(
        method="ours", visible_fraction=args.visible, scene_family="pile"), args.seed)
    panels = []
    captions = []
    for attempt in record["attempts"]:
        verdict = "picked" if attempt["success"] else (
            "failed" if attempt["executed"] else "no grasp executable")
        captions.append(f"{attempt['role']}: {attempt['object']} - {verdict}")
    for frame, text in zip(frames + last, [*captions, "after"], strict=True):
        panels.append(captioned_panel(frame, text, PANEL_W))
    write_image(args.out, np.hstack(panels))
    print(f"{args.out}: {len(panels)} attempts, target {record['target']}, "
          f"{record['end_reason']}")


if __name__ == "__main__":
    main()
