"""Hooks for the figure and diagnostic scripts: see each attempt of a task's episode.

A task module (``station.tasks.clear``, ``station.tasks.retrieve``) builds its station with
``build_station`` and runs each attempt with ``advance_attempt``; ``route_attempts`` swaps
both, for the rest of the process, so that a script sees the episode's station and runs
each attempt itself. Nothing the episode does changes unless the script's ``attempt`` does.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType


def route_attempts(task: ModuleType, attempt: Callable) -> None:
    """Run every attempt of ``task``'s episodes as ``attempt(station, simulator, cycle,
    until, advance)``: ``station`` is the one the episode built last, ``advance`` the
    original ``advance_attempt`` (call it to play the attempt out, and return its status)."""
    stations: list = []
    build, advance = task.build_station, task.advance_attempt

    def keep(*args, **kwargs):
        stations.append(build(*args, **kwargs))
        return stations[-1]

    def routed(simulator, cycle, until):
        return attempt(stations[-1], simulator, cycle, until, advance)

    task.build_station, task.advance_attempt = keep, routed
