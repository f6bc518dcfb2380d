"""Modes, settings, state and status of the pick cycle (plain data; no Drake systems).

``CycleState`` is the value of ``PickCycle``'s abstract state: it is replaced (never mutated
in place) by each update, so everything the cycle knows lives in the Drake Context.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from perception.grasp import GraspCandidate
from perception.gripper_model import default_gripper
from perception.observation import GraspObservation
from perception.scene_cloud import SceneCloud
from planning.grasp_planner import GraspPlan, PlannerConfig
from planning.refusals import Failure


class Mode(str, Enum):
    """Pick-cycle modes, in the order a successful pick visits them."""

    HOME = "HOME"
    PERCEIVE = "PERCEIVE"
    PLAN = "PLAN"
    APPROACH = "APPROACH"
    CLOSE = "CLOSE"
    LIFT = "LIFT"
    PLACE = "PLACE"
    OPEN = "OPEN"
    RETREAT = "RETREAT"  # after a missed grasp: open, back off along the approach ...
    RESET = "RESET"  # ... then home, out of the camera's view, and PERCEIVE again
    PUSH = "PUSH"  # every grasp blocked by a touching neighbour: slide the object out first
    DONE = "DONE"
    FAILED = "FAILED"


@dataclass
class PickConfig:
    """Timing, thresholds and retry budget of the pick cycle."""

    period: float = 0.02  # s between mode updates
    start_delay: float = 0.05  # s in HOME before PERCEIVE
    settle: float = 0.05  # s to wait after a trajectory ends
    close_min: float = 0.3  # s: CLOSE lasts at least this long ...
    close_max: float = 1.5  # ... and at most this long
    close_rate: float = 0.005  # m/s: fingers count as stopped below this opening rate
    open_time: float = 0.25  # s for OPEN
    open_width: float = field(default_factory=lambda: default_gripper().open_width)  # m
    miss_opening: float = 0.004  # m: a closed opening below max(this, fraction * width) misses
    miss_width_fraction: float = 0.25
    slip_fraction: float = 0.5  # LIFT misses when the opening shrank below this of CLOSE's
    # m inside the bin's walls where a body let go at the grasp frame lands, when the hand is
    # first seen empty during the carry, for the object to count as released into the bin
    # (None: never; PickCycle._lands_in_bin)
    release_margin: float | None = 0.02
    max_retries: int = 2
    max_pushes: int = 0  # singulating pushes per cycle (planning.push_planner; sensed only)
    # m the fingers are commanded past shut in CLOSE when nothing lies on the target (the
    # planning scene's ``target_covered``): the WSG then presses kp x (opening + this), up
    # to its force limit; 0: always commanded shut (``add_pick_cycle`` sets it from the
    # scenario's ``gripper_firm_force``)
    firm_squeeze: float = 0.0
    firm_under_cover: bool = False  # squeeze even a target something lies on (clearing the
    #                                 table: what comes along goes into the bin too)
    # m: ``SensedSceneConfig.shed_offset`` for a target something lies on, gripped weakly (not
    # with ``firm_under_cover``); ``add_pick_cycle`` sets it from the scenario's
    # ``cover_shed_offset``
    shed_offset: float = 0.0
    retry_distance: float = 0.015  # m: a new candidate this near a missed grasp is skipped ...
    retry_angle: float = 0.35  # rad: ... unless turned at least this much from it
    planner: PlannerConfig = field(default_factory=PlannerConfig)


def pick_config(overrides: dict | None = None) -> PickConfig:
    """A ``PickConfig`` with ``overrides`` (field -> value; ``planner``: a dict of
    ``PlannerConfig`` fields). Unknown fields are a ValueError naming them."""
    overrides = dict(overrides or {})
    planner = dict(overrides.pop("planner", None) or {})
    fields = {f.name for f in dataclasses.fields(PickConfig)}
    planner_fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    unknown = sorted(set(overrides) - fields) + sorted(f"planner.{k}" for k in
                                                      set(planner) - planner_fields)
    if unknown:
        raise ValueError(f"unknown pick-cycle settings: {', '.join(unknown)}")
    return PickConfig(**overrides, planner=PlannerConfig(**planner))


def _shared_copy(value):
    """The copy Drake makes of an abstract state or output value (it deep-copies a Python
    value at every update and output evaluation): a new top-level object sharing its fields.
    ``CycleState`` and ``PickStatus`` are values by convention -- every transition builds a
    new one (``dataclasses.replace``, new lists), nothing is mutated in place -- so sharing
    is safe, and the cloud, the plan's trajectories and the candidates are not copied 50
    times a simulated second."""
    return copy.copy(value)


@dataclass
class PickStatus:
    """What the ``status`` output reports."""

    mode: str
    retries: int = 0
    reason: str | None = None
    failure: Failure | None = None  # why it ended FAILED (typed; ``reason`` is the message)
    stage_times: dict[str, float] = field(default_factory=dict)  # sim s each mode last began
    history: list[tuple[str, float]] = field(default_factory=list)  # (mode, sim s) entries
    plan_wall_s: float = 0.0  # wall seconds spent planning (all PLAN entries)
    misses: list[str] = field(default_factory=list)
    candidate_rank: int | None = None  # index (source rank order) of the candidate executed
    grasp_source: str | None = None  # its source ("ours", "ours+lean15": leaned, see planner)
    n_candidates: int = 0  # how many candidates PERCEIVE received
    perceive_wall_s: float = 0.0  # wall seconds spent evaluating the candidates input
    perceived: list[GraspCandidate] = field(default_factory=list)  # as received (world frame)
    perceive_diagnostics: dict = field(default_factory=dict)  # the source's own diagnostics
    observation: GraspObservation | None = None  # what the first PERCEIVE received
    perceptions: int = 0  # PERCEIVE entries (1 + one per re-perception after a miss)
    perceive_times: list[float] = field(default_factory=list)  # sim s of each PERCEIVE
    last_target: str | None = None  # the object the last PERCEIVE's detection names
    pushes: list[str] = field(default_factory=list)  # what each PUSH did (push_planner)
    firm_grips: int = 0  # CLOSE entries that squeezed (PickConfig.firm_squeeze)
    raised_carries: int = 0  # executed plans carried higher for a hanging object
    released_over_bin: bool = False  # the hand emptied during the carry where it falls in the bin

    @property
    def done(self) -> bool:
        return self.mode in (Mode.DONE.value, Mode.FAILED.value)

    def __deepcopy__(self, memo) -> PickStatus:
        return _shared_copy(self)

    def mode_durations(self, t_end: float) -> dict[str, float]:
        """Sim seconds spent in each mode (summed over repeats) up to ``t_end``."""
        out: dict[str, float] = {}
        ends = [t for _, t in self.history[1:]] + [t_end]
        for (mode, t0), t1 in zip(self.history, ends, strict=True):
            out[mode] = out.get(mode, 0.0) + max(0.0, t1 - t0)
        return out


@dataclass
class CycleState:
    """The cycle's whole memory (abstract state)."""

    mode: Mode = Mode.HOME
    mode_t0: float = 0.0  # sim time the mode began
    q_hold: np.ndarray | None = None  # arm command when no trajectory runs
    traj: PiecewisePolynomial | None = None  # runs from sim time ``traj_t0``
    traj_t0: float = 0.0
    gripper: float = field(default_factory=lambda: default_gripper().open_width)  # command
    candidates: list[GraspCandidate] = field(default_factory=list)  # world frame, as perceived
    ranks: list[int] = field(default_factory=list)  # each one's rank in the source's output
    cloud: SceneCloud | None = None  # the sensed scene of the last PERCEIVE (non-oracle)
    next_rank: int = 0  # first candidate not yet executed
    plan: GraspPlan | None = None
    grip_opening: float = 0.0  # measured opening when CLOSE ended
    squeeze: float = 0.0  # m past shut CLOSE commands for the planned grasp (firm_squeeze or 0)
    descending: bool = False  # PLACE runs the plan's ``descent`` (the grip was checked above)
    over_bin: bool | None = None  # PLACE: hand first seen empty where it falls in the bin?
    missed: list[np.ndarray] = field(default_factory=list)  # X_WG of grasps that missed
    status: PickStatus = field(default_factory=lambda: PickStatus(Mode.HOME.value))

    def __deepcopy__(self, memo) -> CycleState:
        return _shared_copy(self)

    def to(self, mode: Mode, t: float, **changes) -> CycleState:
        """A copy in ``mode`` (begun at ``t``) with ``changes``; records the transition."""
        status = changes.pop("status", self.status)
        status = dataclasses.replace(
            status, mode=mode.value, stage_times={**status.stage_times, mode.value: t},
            history=[*status.history, (mode.value, t)])
        return dataclasses.replace(self, mode=mode, mode_t0=t, status=status, **changes)

    def command(self, t: float) -> np.ndarray:
        """Desired arm joints at sim time ``t``."""
        if self.traj is None:
            return self.q_hold
        tt = min(max(t - self.traj_t0, self.traj.start_time()), self.traj.end_time())
        return self.traj.value(tt).ravel()

    def traj_done(self, t: float, settle: float) -> bool:
        return self.traj is None or t - self.traj_t0 >= self.traj.end_time() + settle


def unpack_candidates(value) -> tuple[list[GraspCandidate], str | None]:
    """(candidates, reason) from the ``candidates`` input.

    Accepts a ``list[GraspCandidate]``, a ``(list, reason)`` pair or any object with
    ``candidates`` and ``reason`` attributes (e.g. a detector's result).
    """
    if value is None:
        return [], "no_candidates"
    if hasattr(value, "candidates"):
        return list(value.candidates), getattr(value, "reason", None)
    if isinstance(value, tuple) and len(value) == 2 and not isinstance(value[0], GraspCandidate):
        return list(value[0]), value[1]
    return list(value), None


def untried(candidates: list[GraspCandidate], missed: list[np.ndarray],
            config: PickConfig) -> list[int]:
    """Ranks (indices into ``candidates``, in the source's order) of the candidates that do
    not repeat a grasp that already missed (centre within ``retry_distance`` and closing
    axis within ``retry_angle``)."""
    out = []
    for rank, c in enumerate(candidates):
        X = np.asarray(c.X_WG)
        repeat = False
        for M in missed:
            near = np.linalg.norm(X[:3, 3] - M[:3, 3]) < config.retry_distance
            turn = np.arccos(min(1.0, abs(float(X[:3, 0] @ M[:3, 0]))))
            repeat |= bool(near and turn < config.retry_angle)
        if not repeat:
            out.append(rank)
    return out


def closed_on_air(opening: float, width: float, config: PickConfig) -> bool:
    """True when the fingers closed (almost) fully: nothing between them."""
    return opening < max(config.miss_opening, config.miss_width_fraction * width)


def slipped(opening: float, grip_opening: float, config: PickConfig) -> bool:
    """True when the fingers closed further during LIFT: the object slid out of the hand."""
    return opening < config.slip_fraction * grip_opening
