"""The bookkeeping of one clear-the-table round (``station.tasks.clear``): its attempts, the
stop rule and how it ended."""

from __future__ import annotations

from enum import Enum
from typing import Any

import numpy as np

from station.truth.clear_judge import object_poses, positions_of


class RoundEnd(str, Enum):
    """How a round ended (the record's ``end_kind``; ``end_reason`` is the message)."""

    TABLE_CLEAR = "table clear"
    FAILURES = "failed grasps in a row"
    REFUSED = "grasps refused"
    NOTHING = "nothing detected"
    LIMIT = "attempt limit"
    DIVERGED = "diverged"


class Round:
    """Bookkeeping of one round: attempts, the stop rule, the end reason, all from the
    cycle's outcome (``placed``), never the judge's. An attempt that executed no grasp (its
    plan failed) is no failed grasp: its object is skipped by the next looks until the
    cycle places an object (``skip``); so is the object of a retry's look (after a missed
    grasp) whose every grasp the planner refused."""

    def __init__(self, config: Any) -> None:  # a station.tasks.clear.EpisodeConfig
        self.config = config
        self.attempts: list[dict] = []
        self.failures = 0
        self.end: str | None = None
        self.end_kind: RoundEnd | None = None
        self.limit = config.max_attempts or 3 * config.objects
        self.final: dict[str, np.ndarray] = {}  # object positions after the last attempt
        self.poses: dict = {}  # ... and their poses (RigidTransform)
        self.skip: list[str] = []

    def observe(self, station: Any, plant_context: Any) -> None:
        """Where the objects are now (``final``, ``poses``)."""
        self.poses = object_poses(station, plant_context)
        self.final = positions_of(self.poses)

    def add(self, attempt: dict) -> None:
        self.attempts.append(attempt)
        if attempt["placed"]:
            self.failures, self.skip = 0, []
            return
        if attempt["executed"]:
            self.failures += 1
        for name in (attempt["target"] if not attempt["executed"] else None,
                     attempt.get("blocked")):
            if name and name not in self.skip:
                self.skip.append(name)

    def finish(self, kind: RoundEnd, message: str) -> None:
        """End the round: its kind and the message for the record."""
        self.end_kind, self.end = kind, message

    def go_on(self, left: list[str]) -> bool:
        """Whether to attempt again (sets ``end`` when not)."""
        if not left:
            self.finish(RoundEnd.TABLE_CLEAR, "table clear")
        elif self.failures >= self.config.max_failures:
            self.finish(RoundEnd.FAILURES, f"{self.failures} consecutive failed attempts")
        elif len(self.attempts) >= self.limit:
            self.finish(RoundEnd.LIMIT, f"attempt limit ({self.limit})")
        return self.end is None
