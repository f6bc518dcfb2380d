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
    return scenario


def scenario_path(args: argparse.Namespace) -> str | None:
    """``--scenario`` as given when no object set flag (nor ``--library``) is, else the path
    of a scenario file holding them (``station.sim.object_sets.scenario_file``: what batch
    workers load)."""
    if args.object_set is None and not args.package_path and not getattr(args, "library", None):
        return getattr(args, "scenario", None)
    from station.sim.object_sets import scenario_file

    return str(scenario_file(scenario_from(args)))
