"""Evaluation settings, ``DIR/config.json`` and the resume check.

``config.json`` records the exact command line, the effective settings, package versions and the
seeds. Resuming into a directory is allowed when the settings that change an episode's outcome
(seed, visible range, timeout, episode function, scenario content) are the same; ``episodes``,
``methods`` and ``workers`` may change (growing a batch, adding a method). Anything else is refused
with an ``InputError``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from core.atomic_io import atomic_write_json, refuse_other_kind
from core.errors import InputError

KNOWN_METHODS = ("oracle", "sift", "paper", "ours")
DEFAULT_EPISODE_FN = "station.tasks.single:run_episode"
CONFIG_NAME = "config.json"
BATCH_KIND = "an evaluation batch"  # core.atomic_io.folder_kind of a batch folder
EPISODES_NAME = "episodes.jsonl"
# Settings that must match when resuming (they change what an episode produces).
IDENTITY_FIELDS = ("seed", "visible", "timeout_s", "episode_fn", "scenario_sha256", "split",
                   "scenes", "params")
_VERSION_PACKAGES = {
    "occgrasp": ("occgrasp",),
    "drake": ("drake",),
    "torch": ("torch",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python"),
    "numpy": ("numpy",),
}
_METHOD_RE = re.compile(r"^[A-Za-z0-9_.+-]+(:[A-Za-z_]\w*)?$")  # a name (xfeat+lg), module:factory
_FN_RE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


@dataclass(frozen=True)
class EpisodeRequest:
    """What an episode is asked to do; used when the episode module defines no ``EpisodeConfig``.

    The runner builds ``module.EpisodeConfig(method=..., visible_fraction=..., scenario=...)``
    when the episode function's module has one, and this class otherwise.
    """

    method: str
    visible_fraction: float
    scenario: str | None = None
    scene_family: str | None = None


@dataclass(frozen=True)
class EvaluationConfig:
    """One batch: ``episodes`` seeded scenes, each run once per method."""

    episodes: int
    methods: tuple[str, ...] = KNOWN_METHODS
    visible: tuple[float, float] = (0.3, 1.0)
    workers: int = 1
    seed: int = 0
    timeout_s: float = 120.0
    episode_fn: str = DEFAULT_EPISODE_FN
    scenario: str | None = None
    split: str | None = "test"  # seeds: "test" (held out), "dev" (tuning), None (raw uint32)
    scenes: str | None = None  # scene family of every episode (None: the scenario's)
    params: dict | None = None  # fields of the episode function's config (a task's own)
    known_methods: tuple[str, ...] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "visible", tuple(float(v) for v in self.visible))
        self.validate()

    def validate(self) -> None:
        """Raise ``InputError`` naming the first bad setting."""
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int):
            raise InputError(f"episodes must be an integer, got {self.episodes!r}")
        if self.episodes < 1:
            raise InputError(f"episodes must be >= 1, got {self.episodes}")
        if not self.methods:
            raise InputError("no methods given")
        if len(set(self.methods)) != len(self.methods):
            raise InputError(f"methods repeated: {','.join(self.methods)}")
        for method in self.methods:
            if not _METHOD_RE.match(method):
                raise InputError(f"bad method name {method!r}")
            if self.known_methods is not None and method not in self.known_methods:
                known = ", ".join(self.known_methods)
                raise InputError(f"unknown method {method!r} (known: {known})")
        lo, hi = self.visible if len(self.visible) == 2 else (float("nan"), float("nan"))
        if not (0.0 < lo <= hi <= 1.0):  # a visible fraction of 0 is no target to see
            raise InputError(f"visible range must satisfy 0 < lo <= hi <= 1, got {self.visible}")
        if self.workers < 1:
            raise InputError(f"workers must be >= 1, got {self.workers}")
        if not (0 < self.timeout_s < float("inf")):  # inf would write Infinity (not JSON)
            raise InputError(f"timeout must be a finite number of seconds > 0, got "
                             f"{self.timeout_s}")
        if not 0 <= self.seed < 2**63:
            raise InputError(f"seed must be in [0, 2**63), got {self.seed}")
        if not _FN_RE.match(self.episode_fn):
            raise InputError(f"episode function must look like 'module:function', got "
                             f"{self.episode_fn!r}")
        if self.scenario is not None and not Path(self.scenario).is_file():
            raise InputError(f"scenario file not found: {self.scenario}")
        if self.split is not None:
            from station.evaluation.seeds import check_split

            check_split(self.split)
        if self.scenes is not None:
            from station.scenes import get_family

            get_family(self.scenes)

    def settings(self) -> dict[str, Any]:
        """The settings as JSON-ready values (what ``config.json`` stores)."""
        data = asdict(self)
        data.pop("known_methods")
        data["methods"] = list(self.methods)
        data["visible"] = list(self.visible)
        return data

    def identity(self) -> dict[str, Any]:
        """The settings that must match for a resume."""
        data = self.settings()
        data["scenario_sha256"] = scenario_digest(self.scenario)
        return {name: data[name] for name in IDENTITY_FIELDS}

    def command_line(self, out_dir: str | os.PathLike) -> str:
        """The canonical ``occgrasp evaluate`` command that reproduces this batch."""
        lo, hi = self.visible
        argv = ["occgrasp", "evaluate", "--episodes", str(self.episodes),
                "--methods", ",".join(self.methods), "--visible", f"{lo:g}:{hi:g}",
                "--workers", str(self.workers), "--seed", str(self.seed),
                "--out", str(out_dir), "--timeout", f"{self.timeout_s:g}"]
        if self.episode_fn != DEFAULT_EPISODE_FN:
            argv += ["--episode-fn", self.episode_fn]
        if self.scenario is not None:
            argv += ["--scenario", self.scenario]
        if self.split is not None:
            argv += ["--split", self.split]
        if self.scenes is not None:
            argv += ["--scenes", self.scenes]
        if self.params:
            argv += ["--params", json.dumps(self.params, sort_keys=True)]
        return shlex.join(argv)


def cap_workers(workers: int, force: bool = False) -> int:
    """``workers`` capped at the machine's CPUs (each worker wants a core and ~0.5 GB) with
    a warning line saying so, unless ``force`` (``--force-workers``)."""
    cpus = os.cpu_count() or 1
    if workers > cpus and not force:
        print(f"warning: --workers {workers} capped at {cpus}, this machine's CPUs (pass "
              f"--force-workers to start {workers})", file=sys.stderr)
        return cpus
    return workers


def scenario_digest(path: str | None) -> str | None:
    """SHA-256 of a scenario file's bytes (``None`` for the default scenario)."""
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def package_versions() -> dict[str, str | None]:
    """Versions of occgrasp, drake, torch, opencv, numpy and python (without importing them)."""
    versions: dict[str, str | None] = {}
    for key, dists in _VERSION_PACKAGES.items():
        versions[key] = None
        for dist in dists:
            try:
                versions[key] = importlib.metadata.version(dist)
                break
            except importlib.metadata.PackageNotFoundError:
                continue
    if versions["occgrasp"] is None:
        versions["occgrasp"] = _source_version()
    versions["python"] = platform.python_version()
    versions["git_commit"] = _git_commit()
    return versions


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def _source_version() -> str | None:
    match = re.search(r'^version\s*=\s*"([^"]+)"', _read_text(_repo_root() / "pyproject.toml"),
                      re.MULTILINE)
    return f"{match.group(1)} (source)" if match else None


def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_repo_root(), capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def prepare_directory(config: EvaluationConfig, out_dir: str | os.PathLike,
                      seeds: dict[str, Any], command: Sequence[str] | None = None) -> dict:
    """Create ``out_dir`` and write (or check and update) ``config.json``; returns its content.

    Raises ``InputError`` when the directory holds a batch with different identity settings, or
    episodes without a ``config.json``.
    """
    stored = check_directory(config, out_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / CONFIG_NAME
    argv = list(sys.argv if command is None else command)
    run = {"started_at": _now(), "command": argv, "command_line": shlex.join(argv),
           "canonical_command": config.command_line(out), "versions": package_versions()}
    if stored is not None:
        if stored.get("versions") != run["versions"]:
            print(f"warning: {path} was written with versions {stored.get('versions')}, now "
                  f"{run['versions']}", file=sys.stderr)
        runs = [*(stored.get("runs") if isinstance(stored.get("runs"), list) else []), run]
        created = stored.get("created_at", run["started_at"])
    else:
        runs, created = [run], run["started_at"]
    content = {"command": argv, "command_line": run["command_line"],
               "canonical_command": run["canonical_command"], "settings": config.settings(),
               "identity": config.identity(), "versions": run["versions"], "seeds": seeds,
               "created_at": created, "runs": runs}
    atomic_write_json(path, content, indent=2)
    return content


def check_directory(config: EvaluationConfig, out_dir: str | os.PathLike) -> dict | None:
    """Check that ``config`` may run into ``out_dir`` (writes nothing); returns the stored
    ``config.json`` content, or ``None`` for a new directory. Raises ``InputError``."""
    out = Path(out_dir)
    refuse_other_kind(out, "--out", BATCH_KIND)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    path = out / CONFIG_NAME
    if path.exists():
        stored = load_config(out)
        _check_resume(stored, config, path)
        return stored
    if (out / EPISODES_NAME).exists():
        raise InputError(f"{out / EPISODES_NAME} exists but {path} does not: refusing to resume "
                         "a batch whose settings are unknown (use a new --out)")
    return None


def load_config(out_dir: str | os.PathLike) -> dict:
    """Read ``DIR/config.json`` (``InputError`` if it is not valid JSON)."""
    path = Path(out_dir) / CONFIG_NAME
    try:
        content = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path} is not valid JSON: {err}") from err
    if not isinstance(content, dict) or not all(
            isinstance(content.get(key, {}), dict) for key in ("settings", "identity")):
        raise InputError(f"{path} is not an occgrasp evaluation config (expected a JSON object "
                         "with 'settings' and 'identity' objects)")
    return content


def _check_resume(stored: dict, config: EvaluationConfig, path: Path) -> None:
    from station.tasks.legacy import upgrade_identity  # episode functions of before

    old = upgrade_identity(stored.get("identity") or {})
    new = config.identity()
    diffs = [f"{name}: {old.get(name)!r} -> {new[name]!r}"
             for name in IDENTITY_FIELDS if old.get(name) != new[name]]
    if diffs:
        raise InputError(f"{path.parent} holds a batch with different settings "
                         f"({'; '.join(diffs)}); rerun with the original settings "
                         f"({stored.get('canonical_command', '?')}) or use a new --out")

