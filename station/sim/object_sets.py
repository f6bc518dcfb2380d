"""Object sets: which objects a scenario's scenes are made of.

``bundled`` (the default) is the 18 objects of models/objects/catalog.yaml. ``ycb`` is every
``ycb/*.sdf`` of Drake's ``drake_models`` package. Any other value is an object set file:

    package_paths:                 # optional; relative folders are relative to this file
      drake_models: ../shared/data/drake_models
    objects:                       # package:// URLs or paths (relative to this file)
      - package://drake_models/ycb/004_sugar_box.sdf
      - my_objects/mug.sdf
      - bundled                    # a whole set: bundled or ycb (mixed sets)

Each object's catalog entry is read from its model file (``station.sim.model_reader``) and
registered with the catalog; a bundled model's URL takes the bundled entry. Package folders
come from, in order: the command line / scenario (``package_paths``), the set file, and for
``drake_models`` the ``OCCGRASP_DRAKE_MODELS`` environment variable or the local copy at
``../shared/data/drake_models`` beside the repository; otherwise Drake downloads it.
A set's scenes depend on its own objects only.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import yaml

from core.errors import InputError
from station.sim.catalog import ObjectInfo, load_catalog, register_objects
from station.sim.paths import REPO_ROOT

BUNDLED, YCB = "bundled", "ycb"
DRAKE_MODELS = "drake_models"
DRAKE_MODELS_ENV = "OCCGRASP_DRAKE_MODELS"
LOCAL_DRAKE_MODELS = REPO_ROOT.parent / "shared" / "data" / DRAKE_MODELS
Packages = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class ObjectSet:
    """A loaded object set: its objects' names (sorted), packages and fingerprint."""

    spec: str
    names: tuple[str, ...]
    packages: Packages = ()
    key: str = ""  # "" for the bundled set; else a hash of its entries


def parse_package_path(text: str) -> tuple[str, str]:
    """``NAME=DIR`` (``--package-path``) -> (name, absolute folder); InputError if malformed
    or the folder does not exist."""
    name, sep, folder = text.partition("=")
    if not sep or not name.strip() or not folder.strip():
        raise InputError(f"--package-path: expected NAME=DIR, got {text!r}")
    path = Path(folder.strip()).expanduser().resolve()
    if not path.is_dir():
        raise InputError(f"--package-path {name.strip()}: folder not found: {path}")
    return name.strip(), str(path)


def default_packages() -> dict[str, str]:
    """Package folders used unless given: ``drake_models`` from ``$OCCGRASP_DRAKE_MODELS`` or
    the local copy beside the repository (when it exists)."""
    env = os.environ.get(DRAKE_MODELS_ENV)
    if env:
        if not Path(env).is_dir():
            raise InputError(f"${DRAKE_MODELS_ENV}: folder not found: {env}")
        return {DRAKE_MODELS: str(Path(env).resolve())}
    if (LOCAL_DRAKE_MODELS / "package.xml").is_file():
        return {DRAKE_MODELS: str(LOCAL_DRAKE_MODELS.resolve())}
    return {}


def _packages(*layers: dict[str, str] | None) -> Packages:
    merged: dict[str, str] = {}
    for layer in layers:
        merged.update(layer or {})
    return tuple(sorted(merged.items()))


def _ycb_models(packages: Packages) -> list[str]:
    from pydrake.multibody.parsing import PackageMap

    folder = dict(packages).get(DRAKE_MODELS)
    if folder is None:
        try:  # online: Drake's own (downloaded) drake_models
            folder = PackageMap().GetPath(DRAKE_MODELS)
        except RuntimeError as err:
            raise InputError("object set ycb: the drake_models package is not available "
                             f"offline; give --package-path {DRAKE_MODELS}=DIR or "
                             f"${DRAKE_MODELS_ENV}") from err
    found = sorted((Path(folder) / "ycb").glob("*.sdf"))
    if not found:
        raise InputError(f"object set ycb: no ycb/*.sdf in the drake_models package at {folder}")
    return [f"package://{DRAKE_MODELS}/ycb/{p.name}" for p in found]


def _set_file(path: Path) -> tuple[list[str], dict[str, str]]:
    """(models, package folders) of an object set file, paths made absolute."""
    if not path.is_file():
        raise InputError(f"object set file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise InputError(f"{path}: not a readable YAML object set ({err})") from err
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list) \
            or not data["objects"]:
        raise InputError(f"{path}: an object set needs an 'objects:' list of model files")
    paths = data.get("package_paths") or {}
    if not isinstance(paths, dict):
        raise InputError(f"{path}: package_paths must map package names to folders")
    packages = {}
    for name, folder in paths.items():
        folder = (path.parent / str(folder)).resolve()
        if not folder.is_dir():
            raise InputError(f"{path}: package {name!r}: folder not found: {folder}")
        packages[str(name)] = str(folder)
    models = []
    for entry in data["objects"]:
        if not isinstance(entry, str) or not entry.strip():
            raise InputError(f"{path}: each object is a package:// URL or a file path, "
                             f"got {entry!r}")
        entry = entry.strip()
        keep = "://" in entry or entry in (BUNDLED, YCB)  # a URL, or a whole set
        models.append(entry if keep else str((path.parent / entry).resolve()))
    return models, packages


def _read(models: list[str], packages: Packages, where: str) -> list[ObjectInfo]:
    from station.sim.model_reader import read_model

    bundled = {info.model_url: info for info in load_catalog().values()}
    infos: dict[str, ObjectInfo] = {}
    for model in models:
        info = bundled.get(model) or read_model(model, packages, where)
        if info.name in infos:
            raise InputError(f"{where}: duplicate object name {info.name!r} "
                             f"({infos[info.name].model_url} and {model})")
        infos[info.name] = info
    return list(infos.values())


def _fingerprint(infos: list[ObjectInfo]) -> str:
    h = hashlib.sha256()
    for info in sorted(infos, key=lambda i: i.name):
        h.update(repr((info.name, info.shape, info.size, info.mass, info.X_BO, info.parts,
                       info.inertia, info.contact_defaults)).encode())
        for path in (info.visual, info.texture):
            if path:
                h.update(hashlib.sha256(Path(path).read_bytes()).digest())
    return h.hexdigest()[:16]


@lru_cache(maxsize=16)
def _load(spec: str, given: Packages) -> ObjectSet:
    if spec == BUNDLED:
        return ObjectSet(BUNDLED, tuple(sorted(load_catalog())))
    if spec == YCB:
        packages = _packages(default_packages(), dict(given))
        models, where = _ycb_models(packages), "object set ycb"
    else:
        path = Path(spec)
        listed, from_file = _set_file(path)
        packages = _packages(default_packages(), from_file, dict(given))
        where = str(path)
        models = [m for entry in listed for m in (
            [i.model_url for _, i in sorted(load_catalog().items())] if entry == BUNDLED else
            _ycb_models(packages) if entry == YCB else [entry])]
    infos = _read(models, packages, where)
    register_objects(infos, where)
    return ObjectSet(spec, tuple(sorted(i.name for i in infos)), packages, _fingerprint(infos))


def load_object_set(spec: str = BUNDLED, package_paths: dict[str, str] | None = None,
                    base: Path | None = None) -> ObjectSet:
    """The object set ``spec`` (``bundled``, ``ycb`` or a set file, relative to ``base``),
    its objects registered with the catalog; InputError naming the file when it is bad."""
    spec = (spec or BUNDLED).strip()
    if spec not in (BUNDLED, YCB):
        spec = str(((base or Path.cwd()) / spec).resolve())
    return _load(spec, _packages(package_paths))


def scenario_objects(scenario) -> ObjectSet:
    """The object set of ``scenario`` (``object_set``, ``package_paths``)."""
    return load_object_set(scenario.object_set, scenario.package_paths)


def scenario_packages(scenario) -> Packages:
    """Package folders a scenario's parsers need (its set's, the defaults, its own)."""
    return _packages(default_packages(), dict(scenario_objects(scenario).packages),
                     scenario.package_paths)


def scenario_file(scenario) -> Path:
    """A scenario file holding ``scenario`` (its object set and package folders included),
    for processes that load a scenario by path (batch workers): content-addressed under
    ``$XDG_CACHE_HOME/occgrasp/scenarios`` (default ``~/.cache``), written atomically."""
    from pydrake.common.yaml import yaml_dump_typed

    return scenario_text_file(yaml_dump_typed(scenario))


def scenario_text_file(text: str) -> Path:
    """The content-addressed scenario file holding ``text`` (``scenario_file``), written
    atomically when this machine lacks it: how a Ray worker on another machine gets the
    driver's scenario."""
    from core.atomic_io import atomic_write_text

    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = root / "occgrasp" / "scenarios" / f"{digest}.yaml"
    if not path.is_file() or path.read_text() != text:
        atomic_write_text(path, text)
    return path


def check_templates(names, library, scenario) -> None:
    """InputError naming the first of ``names`` without a template in ``library`` (a
    ``TemplateLibrary``) and the command that builds it."""
    missing = [n for n in names if n not in library]
    if not missing:
        return
    from station.sim.paths import DEFAULT_LIBRARY

    spec = scenario.object_set
    flags = "".join(f" --package-path {k}={v}" for k, v in sorted(scenario.package_paths.items()))
    shipped = Path(library.root).resolve() == DEFAULT_LIBRARY.resolve()
    out = f"templates_{Path(spec).stem}" if shipped else str(library.root)
    raise InputError(f"no template for {', '.join(missing)} in {library.root}; build "
                     f"{'it' if len(missing) == 1 else 'them'} with: occgrasp templates build "
                     f"--object-set {spec}{flags} --objects {','.join(missing)} --out {out}"
                     + (f" (then pass --library {out})" if shipped else ""))
