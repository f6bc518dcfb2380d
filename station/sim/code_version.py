"""A hash of the project code a module depends on: its static import closure.

Caches keyed on generated data (settled scenes, ground truth) must change when any module the
generator imports changes, not only the ones somebody remembered to list. ``source_closure``
follows every ``import`` / ``from ... import`` statement (function-local ones included) that
names one of the project's own packages, and ``code_hash`` hashes those files' bytes.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from collections.abc import Iterable
from functools import cache
from pathlib import Path

PROJECT_PACKAGES = ("core", "station", "perception", "planning")


def _module_file(name: str) -> Path | None:
    """The source file of project module ``name`` (a package's ``__init__.py``), or None."""
    if name.split(".")[0] not in PROJECT_PACKAGES:
        return None
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def imported_names(path: Path, module: str) -> set[str]:
    """Every module name ``path`` imports, with ``from pkg import sub`` giving ``pkg.sub`` too."""
    names: set[str] = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")
                parent = parts[: len(parts) - node.level + (1 if is_pkg else 0)]
                base = ".".join(parent + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


@cache
def source_closure(roots: tuple[str, ...]) -> tuple[Path, ...]:
    """The project source files reachable from modules ``roots`` by import statements,
    parent packages' ``__init__`` included, sorted."""
    seen: dict[str, Path] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None:
            continue
        seen[name] = path
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))
        todo.extend(imported_names(path, name))
    return tuple(sorted(set(seen.values())))


def code_hash(roots: Iterable[str], extra_files: Iterable[str | Path] = ()) -> str:
    """SHA-256 over the import closure of ``roots`` and ``extra_files`` (data files the code
    reads), each entered with its path relative to the repository so a moved file counts."""
    top = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for path in [*source_closure(tuple(roots)), *map(Path, extra_files)]:
        path = Path(path).resolve()
        rel = path.relative_to(top) if path.is_relative_to(top) else path
        digest.update(str(rel).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()
