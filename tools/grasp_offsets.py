"""How far from the object's centre each clear-the-table grasp closes, and which slid out.

    python tools/grasp_offsets.py --rounds 20 --seed 5 --out out/grasp_offsets_s5.jsonl

Runs ``dev`` clear-the-table rounds of ``ours`` (``station.tasks.clear.run_round``, the seeds
``occgrasp evaluate --task clear --split dev --seed S`` uses) and records, for every attempt
that executed a grasp: the grasped object (the one whose centre lay nearest the grasp point
when the attempt began), how far the grasp point lay from its true centre along its long
axis, how far from the sensed planner's estimate of that centre (``X_WO``: the middle of
the target's visible points), the error of that estimate, the misses, and the candidates
that PLAN was offered with what it did with each (``offered``). A diagnostic: it
wraps ``plan_pick`` and each attempt (``episode_hooks.route_attempts``) to read the executed
plan and the true poses, and changes nothing the rounds do. Prints the grasps and the slips
by distance from the centre.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from episode_hooks import route_attempts

import planning.pick_cycle as pick_cycle
import station.tasks.clear as clear_task
from core.atomic_io import atomic_write_text
from planning.push_planner import main_axis
from station.evaluation.seeds import episode_seed
from station.sim.catalog import get_object

BINS_MM = (0, 10, 20, 30, 50, 1000)


class _Recorder:
    """Wraps the planner and the attempt loop of ``clear_task`` to record each grasp."""

    def __init__(self) -> None:
        self.records: list[dict] = []
        self.seed, self.plans = None, []
        self._plan, pick_cycle.plan_pick = pick_cycle.plan_pick, self.plan_pick
        route_attempts(clear_task, self.advance_attempt)

    def plan_pick(self, scene, candidates, q_start, config=None):
        result = self._plan(scene, candidates, q_start, config)
        if result.plan is not None:
            self.plans.append((result.plan.poses.grasp.translation().copy(),
                               np.asarray(scene.X_WO.translation()).copy(),
                               _offered(scene, candidates, result)))
        return result

    def advance_attempt(self, station, simulator, cycle, until, advance):
        plant = station.plant
        plant_ctx = plant.GetMyContextFromRoot(simulator.get_context())
        poses = {n: plant.EvalBodyPoseInWorld(plant_ctx, station.object_body(n))
                 for n in station.objects}
        self.plans = []
        status = advance(simulator, cycle, until)
        if self.plans:
            self.records.append(self._record(poses, *self.plans[-1], status))
        return status

    def _record(self, poses: dict, p_grasp: np.ndarray, centre: np.ndarray, offered: list,
                status) -> dict:
        name = min(poses, key=lambda n: np.linalg.norm(poses[n].translation()[:2] - p_grasp[:2]))
        X_WO, info = poses[name], get_object(name)
        axis = X_WO.rotation().matrix()[:, int(np.argmax(info.extents()))]
        return {"seed": self.seed, "object": name, "length_m": float(max(info.extents())),
                "off_centre_mm": 1000 * abs(float((p_grasp - X_WO.translation()) @ axis)),
                "off_estimate_mm": 1000 * abs(float((p_grasp - centre) @ axis)),
                "estimate_error_mm": 1000 * float(np.linalg.norm(
                    (centre - X_WO.translation())[:2])),
                "misses": list(status.misses), "mode": status.mode, "reason": status.reason,
                "offered": offered}


def _offered(scene, candidates: list, result) -> list[dict]:
    """Each candidate of the executed plan's PLAN, in rank order: how far (mm) its grasp
    point lies from the middle of the target's visible points along their main axis (as
    offered, before the jaw check moves it), and what the planner did with it (its
    refusal, "chosen", or "not tried" after the chosen one)."""
    centre, axis = main_axis(scene.cloud.target_points)
    why = dict(result.failures)
    return [{"off_visible_mm": 1000 * float((np.asarray(c.X_WG)[:2, 3] - centre) @ axis),
             "score": float(c.score),
             "outcome": "chosen" if rank == result.chosen else why.get(rank, "not tried")}
            for rank, c in enumerate(candidates)]


def slid(record: dict) -> bool:
    """Whether the grasp's object slid out of the hand (during LIFT or PLACE)."""
    return any("slid out" in m for m in record["misses"]) or "slid out" in str(record["reason"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--seed", type=int, default=5, help="batch seed (dev split)")
    p.add_argument("--scenes", default="pile", choices=("pile", "packed"))
    p.add_argument("--out", default="out/grasp_offsets.jsonl")
    args = p.parse_args()
    recorder = _Recorder()
    for index in range(args.rounds):
        recorder.seed = episode_seed(args.seed, index, "dev")
        clear_task.run_round(clear_task.EpisodeConfig(method="ours", scene_family=args.scenes),
                             recorder.seed)
    records = recorder.records
    atomic_write_text(args.out, "".join(json.dumps(r) + "\n" for r in records))
    print(f"{len(records)} grasps, {sum(map(slid, records))} slid out ({args.out})")
    for lo, hi in zip(BINS_MM[:-1], BINS_MM[1:], strict=True):
        inside = [r for r in records if lo <= r["off_centre_mm"] < hi]
        print(f"{lo:3d}-{hi:<4d} mm off the centre: {len(inside):3d} grasps, "
              f"{sum(map(slid, inside))} slid out")


if __name__ == "__main__":
    main()
