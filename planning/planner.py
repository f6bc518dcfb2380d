"""``GraspPlanner``: the interface ``PickCycle`` plans with (its ``planner`` argument).

A planner is any callable ``planner(scene, candidates, q_start, config) -> PlanResult``:

* ``scene`` -- the ``PlanningScene`` of this PLAN (``SensedPlanningScene`` for every
  perception method: the robot, the static cell and the depth cloud; the ground-truth one
  for the oracle), with ``grasp_check``, ``first_collision``, ``closest``,
  ``target_covered`` and the filtered plant contexts;
* ``candidates`` -- the observation's candidates not yet tried, in the source's rank order;
* ``q_start`` -- the arm's measured joints;
* ``config`` -- the cycle's ``PlannerConfig`` (``PickConfig.planner``).

It returns a ``planning.grasp_planner.PlanResult``: the first feasible ``GraspPlan`` and
``chosen`` (its index into ``candidates``), or no plan and ``failures`` (rank,
``planning.refusals.Refused``), whose codes decide whether the cycle pushes. The default is
``planning.grasp_planner.plan_pick``; wrapping it (reordering or filtering the candidates,
then mapping ``chosen`` back) is the usual way to write another (``examples/custom_planner.py``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from perception.grasp import GraspCandidate
from planning.grasp_planner import PlannerConfig, PlanResult
from planning.planning_scene import PlanningScene


class GraspPlanner(Protocol):
    """What ``PickCycle`` calls in PLAN (see the module docstring)."""

    def __call__(self, scene: PlanningScene, candidates: list[GraspCandidate],
                 q_start: np.ndarray, config: PlannerConfig) -> PlanResult:
        ...
