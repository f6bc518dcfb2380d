"""The episode record (one JSON line of ``episodes.jsonl``): building, failure records, I/O.

An episode function returns a dict with (at least) ``pick_success``; the other episode fields
default to ``None``. The runner owns ``method``, ``index``, ``seed``, ``visible_target``,
``status`` and ``wall_seconds`` and overwrites them; extra keys the episode returns are kept.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from core.errors import InputError

STATUSES = ("ok", "error", "timeout", "crashed", "no_scene")
# An episode function's exception with ``record_status = "no_scene"`` (e.g.
# ``station.scenes.SceneUnreachable``): the seed has no scene; no method is scored on it.
UNSCORED = ("no_scene",)
STAGES = ("perceive", "plan", "execute")
RUNNER_FIELDS = ("method", "index", "seed", "visible_target", "status", "wall_seconds")
EPISODE_FIELDS = ("target", "visible_fraction", "detection_success", "pick_success",
                  "occluder_disturbed", "occluder_lifted", "retries", "looks", "reason",
                  "failure", "stages", "sim_seconds")
RECORD_ORDER = ("method", "index", "seed", "visible_target", *EPISODE_FIELDS, "wall_seconds",
                "status")
TIMING_FIELDS = ("wall_seconds",)


def to_jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays, tuples and non-finite floats made strict JSON."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return to_jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"episode record value {value!r} ({type(value).__name__}) is not JSON")


def episode_record(job: Mapping[str, Any], result: Any, wall_seconds: float) -> dict[str, Any]:
    """The full record of a finished episode from its job and the episode function's dict."""
    if not isinstance(result, Mapping):
        raise TypeError(f"episode function returned {type(result).__name__}, not a dict")
    data = to_jsonable(result)
    if data.get("pick_success") not in (True, False):
        raise ValueError("episode record lacks a boolean 'pick_success'")
    data["pick_success"] = bool(data["pick_success"])
    return _assemble(job, data, "ok", wall_seconds)


def failure_record(job: Mapping[str, Any], status: str, reason: str, wall_seconds: float,
                   traceback: str | None = None) -> dict[str, Any]:
    """The record of an episode that raised, timed out or crashed (counted as a failed pick)."""
    data: dict[str, Any] = {"pick_success": False, "reason": reason}
    if traceback:
        data["traceback"] = traceback
    return _assemble(job, data, status, wall_seconds)


def _assemble(job: Mapping[str, Any], data: dict[str, Any], status: str,
              wall_seconds: float) -> dict[str, Any]:
    if status not in STATUSES:
        raise ValueError(f"unknown status {status!r}")
    runner = {"method": job["method"], "index": int(job["index"]), "seed": int(job["seed"]),
              "visible_target": float(job["visible_target"]), "status": status,
              "wall_seconds": round(float(wall_seconds), 4)}
    merged = {**data, **runner}
    record = {name: merged.get(name) for name in RECORD_ORDER}
    record.update((k, v) for k, v in merged.items() if k not in record)
    return record


def record_key(record: Mapping[str, Any]) -> tuple[str, int]:
    """The (method, index) pair identifying an episode."""
    return str(record["method"]), int(record["index"])


def strip_timings(record: Mapping[str, Any]) -> dict[str, Any]:
    """A copy without wall-clock measurements (``wall_seconds``, ``stages.*.wall_s``)."""
    out = {k: v for k, v in record.items() if k not in TIMING_FIELDS}
    stages = out.get("stages")
    if isinstance(stages, Mapping):
        out["stages"] = {name: {k: v for k, v in (s or {}).items() if k != "wall_s"}
                         for name, s in stages.items()}
    return out


def latest_by_key(records: Iterable[Mapping[str, Any]]) -> dict[tuple[str, int], dict]:
    """One record per (method, index): the last one written."""
    return {record_key(r): dict(r) for r in records}


def read_records(path: str | os.PathLike, *, repair: bool = False) -> list[dict[str, Any]]:
    """Records of a JSONL file; a missing file gives ``[]``.

    An unterminated last line (a write cut by ``kill -9``) is ignored, and with ``repair`` it is
    cut off the file so appending can go on. A malformed complete line raises ``InputError``.
    """
    path = Path(path)
    if not path.exists():
        return []
    raw = path.read_bytes()
    complete = raw[: raw.rfind(b"\n") + 1]
    if repair and len(complete) != len(raw):
        with open(path, "r+b") as f:
            f.truncate(len(complete))
            f.flush()
            os.fsync(f.fileno())
    records = []
    for number, line in enumerate(complete.decode("utf-8", "replace").splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as err:
            raise InputError(f"{path}:{number}: not an episode record ({err})") from err
        problem = record_problem(record)
        if problem:
            raise InputError(f"{path}:{number}: not an episode record: {problem}")
        records.append(record)
    return records


# The fields the summaries compute with, by the type they must have (None allowed: unknown).
NUMBER_FIELDS = ("visible_target", "visible_fraction", "wall_seconds", "sim_seconds",
                 "cpu_seconds", "retries", "removal_grasps")
FLAG_FIELDS = ("pick_success", "detection_success", "occluder_disturbed", "occluder_lifted",
               "graspable", "table_clear")
COUNT_FIELDS = ("n_objects", "looks")


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(
        value)


def _is_count(value: Any) -> bool:
    return _is_number(value) and float(value).is_integer() and value >= 0


def record_problem(record: Any) -> str | None:
    """What is wrong with a record read back from a file (a hand edit, another program's
    line), or None: the key, ``status`` and every field a summary computes with must have
    their types, so a bad line is refused naming the field instead of breaking a summary."""
    if not isinstance(record, dict):
        return f"expected a JSON object, got {type(record).__name__}"
    if not isinstance(record.get("method"), str) or not record["method"]:
        return f"'method' must be a name, got {record.get('method')!r}"
    if not _is_count(record.get("index")):
        return f"'index' must be an integer >= 0, got {record.get('index')!r}"
    if record.get("status") not in STATUSES:
        return (f"'status' must be one of {', '.join(STATUSES)}, got "
                f"{record.get('status', '(missing)')!r}")
    for name in NUMBER_FIELDS:
        if record.get(name) is not None and not _is_number(record[name]):
            return f"'{name}' must be a number, got {record[name]!r}"
    for name in FLAG_FIELDS:
        if record.get(name) is not None and not isinstance(record[name], bool):
            return f"'{name}' must be true or false, got {record[name]!r}"
    for name in COUNT_FIELDS:
        if record.get(name) is not None and not _is_count(record[name]):
            return f"'{name}' must be an integer >= 0, got {record[name]!r}"
    stages = record.get("stages")
    if stages is not None:
        if not isinstance(stages, dict) or not all(isinstance(s, dict | None)
                                                   for s in stages.values()):
            return f"'stages' must map stage names to objects, got {stages!r}"
        for name, stage in stages.items():
            wall = (stage or {}).get("wall_s")
            if wall is not None and not _is_number(wall):
                return f"'stages.{name}.wall_s' must be a number, got {wall!r}"
    for name in ("attempts", "in_bin"):
        if record.get(name) is not None and not isinstance(record[name], list):
            return f"'{name}' must be a list, got {record[name]!r}"
    for k, attempt in enumerate(record.get("attempts") or []):
        if not isinstance(attempt, dict):
            return f"'attempts[{k}]' must be an object, got {attempt!r}"
        if attempt.get("grasps") is not None and not _is_count(attempt["grasps"]):
            return f"'attempts[{k}].grasps' must be an integer >= 0, got {attempt['grasps']!r}"
        if attempt.get("pushes") is not None and not isinstance(attempt["pushes"], list):
            return f"'attempts[{k}].pushes' must be a list, got {attempt['pushes']!r}"
    return None


def duplicate_keys(records: Iterable[Mapping[str, Any]]) -> list[tuple[str, int]]:
    """The (method, index) keys that more than one record has (each once, in file order)."""
    seen: set[tuple[str, int]] = set()
    dups: dict[tuple[str, int], None] = {}
    for record in records:
        key = record_key(record)
        if key in seen:
            dups[key] = None
        seen.add(key)
    return list(dups)


class EpisodeLog:
    """Append-only JSONL writer: every record is flushed and fsync'd before ``append`` returns."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        created = not self.path.exists()
        self._file = open(self.path, "a", encoding="utf-8")
        if created:
            _fsync_dir(self.path.parent)

    def append(self, record: Mapping[str, Any]) -> None:
        """Write one record as one line and make it durable."""
        self._file.write(json.dumps(record, allow_nan=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def __enter__(self) -> EpisodeLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
