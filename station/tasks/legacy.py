"""Episode-function names of earlier versions, in today's terms (resuming old batches).

Before the tasks were plain functions, ``config.json`` named a round ``station.clear_task:
clear_round_5_retries_1_pushes_1`` (a name without ``_pushes_P`` ran without pushes) and a
retrieval ``station.retrieve_task:retrieve_4``; before the regrouping of ``station/`` the
single pick was ``station.episode:run_episode``. ``upgrade_identity`` turns a stored identity
into today's (episode function + ``params``), so the resume check compares like with like.
"""

from __future__ import annotations

import re

_MODULES = {"station.episode": "station.tasks.single", "station.clear_task": "station.tasks.clear",
            "station.retrieve_task": "station.tasks.retrieve"}
_ROUND = re.compile(r"clear_round_([1-9]\d*)(?:_retries_([0-9]))?(?:_pushes_([0-9]))?")
_RETRIEVE = re.compile(r"retrieve_(\d+)")


def upgrade_episode_fn(spec: str) -> tuple[str, dict | None]:
    """(today's ``module:function``, its ``params``) for a stored episode function."""
    module, _, name = str(spec).partition(":")
    module = _MODULES.get(module, module)
    if module == "station.tasks.clear" and (match := _ROUND.fullmatch(name)):
        objects, retries, pushes = (int(g or 0) for g in match.groups())
        return f"{module}:run_round", {"objects": objects, "retries": retries,
                                       "pushes": pushes}
    if module == "station.tasks.retrieve" and (match := _RETRIEVE.fullmatch(name)):
        return f"{module}:run_retrieval", {"declutter": int(match.group(1))}
    return f"{module}:{name}", None


def upgrade_identity(identity: dict) -> dict:
    """A stored ``config.json`` identity with a legacy episode function in today's terms
    (unchanged when it is today's already)."""
    if "episode_fn" not in identity or identity.get("params") is not None:
        return identity
    spec, params = upgrade_episode_fn(identity["episode_fn"])
    return {**identity, "episode_fn": spec, "params": params}
