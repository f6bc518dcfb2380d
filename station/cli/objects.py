"""``--object-set`` / ``--package-path`` / ``--library``: the object set flags of ``demo``,
``evaluate``, ``bench occlusion``, ``templates build`` and ``dataset synth`` (argparse glue;
the sets themselves: ``station.sim.object_sets``)."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--object-set`` and ``--package-path``."""
    p.add_argument("--object-set", default=None, metavar="bundled|ycb|FILE",
                   help="the objects of the scenes: bundled (default: the 18 stock objects), "
                        "ycb (every ycb/*.sdf of Drake's drake_models package) or an object "
                        "set YAML file (package_paths: and objects: model files)")
    p.add_argument("--package-path", action="append", default=[], metavar="NAME=DIR",
                   help="resolve package://NAME/ in DIR (repeatable), e.g. "
                        "drake_models=../shared/data/drake_models (offline)")


def scenario_from(args: argparse.Namespace):
    """The scenario of ``--scenario`` with ``--object-set`` / ``--package-path`` (and
    ``--library``, where the verb has it) applied, its object set loaded and checked."""
    import dataclasses
    from pathlib import Path

    from station.sim.object_sets import parse_package_path
    from station.sim.scenario import load_scenario, with_object_set

    scenario = load_scenario(getattr(args, "scenario", None))
    paths = dict(parse_package_path(t) for t in args.package_path)
    scenario = with_object_set(scenario, args.object_set, paths)
    library = getattr(args, "library", None)
    if library:
        scenario = dataclasses.replace(scenario, templates=str(Path(library).resolve()))
    targets = parse_targets(getattr(args, "targets", None), scenario)
    if targets:
        from station.sim.scenario import replace_scene

        scenario = replace_scene(scenario, targets=targets)
    return scenario


def parse_targets(text: str | None, scenario) -> list[str]:
    """``--targets A,B`` -> names of the scenario's object set (InputError for others)."""
    if not text:
        return []
    from core.errors import InputError
    from station.sim.object_sets import scenario_objects

    names = [n.strip() for n in text.split(",") if n.strip()]
    known = scenario_objects(scenario).names
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise InputError(f"--targets: {', '.join(bad) or repr(text)} not in the object set "
                         f"{scenario.object_set} ({', '.join(known)})")
    return sorted(set(names))


def scenario_path(args: argparse.Namespace) -> str | None:
    """``--scenario`` as given when no object set flag (nor ``--library``, ``--targets``) is,
    else the path
    of a scenario file holding them (``station.sim.object_sets.scenario_file``: what batch
    workers load)."""
    if not any(getattr(args, k, None) for k in ("object_set", "package_path", "library",
                                                 "targets")):
        return getattr(args, "scenario", None)
    from station.sim.object_sets import scenario_file

    return str(scenario_file(scenario_from(args)))


def check_library(args: argparse.Namespace, scenario, targets: list[str] | None = None,
                  method: str = "ours") -> None:
    """Exit 2 (InputError naming the object and the ``templates build`` command) when a
    perception method's library lacks a template of ``targets`` (default: every object the
    scenario's scenes may draw)."""
    if method == "oracle" or ":" in method:  # ground truth, or a user's grasp source
        return
    from station.sim.object_sets import check_templates, scenario_objects
    from station.sim.scenario import template_library
    from station.tasks.single import worker_library

    names = targets or list(scenario.scene.objects or scenario_objects(scenario).names)
    library = template_library(scenario, getattr(args, "library", None))
    check_templates(names, worker_library(library), scenario)
