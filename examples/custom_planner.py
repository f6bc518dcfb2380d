"""A planner of your own: the default ``plan_pick``, trying the candidates nearest the target's
estimated centre (``scene.X_WO``: the sensed target points' centroid) first.

Pass it to the cycle: ``add_pick_cycle(builder, station, planner=CentreFirst())`` or
``station.testing.run_cycle(..., planner=CentreFirst())``.
"""

import numpy as np

from planning.grasp_planner import PlannerConfig, PlanResult, plan_pick
from planning.planning_scene import PlanningScene


class CentreFirst:
    """A ``planning.planner.GraspPlanner``: reorders, plans with ``plan_pick``, maps back."""

    def __init__(self) -> None:
        self.calls = 0  # how often PLAN called it

    def __call__(self, scene: PlanningScene, candidates: list, q_start: np.ndarray,
                 config: PlannerConfig) -> PlanResult:
        self.calls += 1
        centre = np.asarray(scene.X_WO.translation())[:2]
        order = sorted(range(len(candidates)), key=lambda k: np.linalg.norm(
            np.asarray(candidates[k].X_WG)[:2, 3] - centre))
        result = plan_pick(scene, [candidates[k] for k in order], q_start, config)
        result.failures = [(order[rank], why) for rank, why in result.failures]
        if result.chosen is not None:  # ranks in the result index the candidates given
            result.chosen = order[result.chosen]
        return result
