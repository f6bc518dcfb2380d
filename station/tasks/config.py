"""``TaskConfig``: the one base of every task's ``EpisodeConfig``.

The runner (``station.evaluation.runner``) builds the config class of an episode function's
module with ``method``, ``visible_fraction``, ``scenario``, ``scene_family``, ``scene_cache``
and the batch's ``params`` (``EvaluationConfig.params``, saved in ``config.json``: e.g. a
clear-the-table round's ``objects``, ``retries``, ``pushes``; a retrieval's ``declutter``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TaskConfig:
    """What every episode runs with; each task adds its own fields."""

    method: str = "ours"  # a method string (``station.tasks.methods``)
    visible_fraction: float | None = None  # requested (None: the scenario's range)
    scenario: str | None = None  # scenario YAML (None: shipped)
    scene_family: str | None = None  # lean | pile | packed (None: the task's default)
    scene_cache: str | None = None  # folder shared by a batch's methods (station.scenes.cache)
    library: str | None = None  # template library folder (None: the scenario's / shipped)
    max_sim_seconds: float = 45.0  # per pick attempt
    pick: dict | None = None  # PickConfig field overrides ("planner": PlannerConfig fields)
    planner: str | None = None  # module:factory of a planning.planner.GraspPlanner (None:
    #                             plan_pick); factory() returns the planner


def check_params(episode_fn: str, params: dict | None) -> dict | None:
    """``params`` if each names a field of ``episode_fn``'s config class (InputError naming
    the unknown ones; an episode function that does not import is left to the runner)."""
    import dataclasses

    from core.errors import InputError
    from station.evaluation.jobs import resolve_episode_fn

    if not params:
        return params
    try:
        _, config_cls = resolve_episode_fn(episode_fn)
    except Exception:  # noqa: BLE001  (the runner's own check names it)
        return params
    fields = {f.name for f in dataclasses.fields(config_cls)} \
        if dataclasses.is_dataclass(config_cls) else set()
    unknown = sorted(set(params) - fields)
    if unknown:
        raise InputError(f"--params: {', '.join(unknown)} not a field of {episode_fn}'s "
                         f"config ({', '.join(sorted(fields))})")
    return params
