"""The README's push figure: a boxed-in object slid out of its row, then picked.

    python tools/push_figure.py [--seed 2616] [--out docs/images/push.png]

Runs a clear-the-table round (method ``ours``, a ``packed`` scene of the ``dev`` split) and,
for the first attempt that pushes, saves the camera's colour image at its first look, at
its look after the push and after the attempt, side by side and captioned.
"""

from __future__ import annotations

import argparse

import numpy as np
from episode_hooks import route_attempts

from core.atomic_io import write_image
from perception.figures import captioned_panel
from station.sim.camera_io import capture
from station.tasks import clear as clear_task

PANEL_W = 320
STEP = 0.05  # s of simulated time between checks of the cycle's mode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=2616)
    p.add_argument("--out", default="docs/images/push.png")
    args = p.parse_args()

    looks: list[list[np.ndarray]] = []  # per attempt: the image at each PERCEIVE, then after

    def looking(station, simulator, cycle, until, advance):
        root = simulator.get_context()

        def image() -> np.ndarray:
            return capture(station, station.diagram.GetMyContextFromRoot(root)).color

        frames, seen = [], 0
        cycle_ctx = cycle.GetMyContextFromRoot(root)
        while root.get_time() < until - 1e-9:
            status = cycle.cycle_state(cycle_ctx).status
            if status.done:
                break
            if status.perceptions > seen:  # what that look saw (the arm out of view)
                seen = status.perceptions
                frames.append(image())
            simulator.AdvanceTo(min(until, root.get_time() + STEP))
        status = advance(simulator, cycle, until)
        looks.append([*frames, image()])
        return status

    route_attempts(clear_task, looking)
    record = clear_task.run_round(clear_task.EpisodeConfig(
        method="ours", objects=5, scene_family="packed"), args.seed)
    pushed = next((k for k, a in enumerate(record["attempts"]) if a.get("pushes")), None)
    if pushed is None:
        raise SystemExit(f"seed {args.seed}: no attempt pushed ({record['end_reason']})")
    attempt = record["attempts"][pushed]
    frames = looks[pushed]
    captions = [f"look: every grasp of {attempt['target']} blocked",
                f"after the push ({attempt['pushes'][0].split(' from')[0]})",
                f"after the attempt: {'picked' if attempt['success'] else 'failed'}"]
    panels = []
    for frame, text in zip([frames[0], frames[1], frames[-1]], captions, strict=True):
        panels.append(captioned_panel(frame, text, PANEL_W, font_scale=0.42))
    write_image(args.out, np.hstack(panels))
    print(f"{args.out}: attempt {pushed} of seed {args.seed}, {attempt['pushes'][0]}, "
          f"{record['end_reason']}")


if __name__ == "__main__":
    main()
