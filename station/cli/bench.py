"""``occgrasp bench occlusion``: the image-level occlusion benchmark."""

from __future__ import annotations

import argparse
from pathlib import Path

from station.cli import verb_group


def _floats(text: str) -> list[float]:
    from core.errors import InputError

    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--levels: expected comma-separated numbers, got {text!r}") from None
    if not values or not all(0.0 < v <= 1.0 for v in values):
        raise InputError(f"--levels: visible fractions must lie in (0, 1], got {text!r}")
    return values


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` verb group."""
    _, verbs = verb_group(subparsers, "bench", "benchmarks")
    o = verbs.add_parser(
        "occlusion", help="grasp success vs visible fraction per matcher and the network",
        description="Seeded station scenes at each visible fraction (cached under "
                    "OUT/scenes), scored against the visible analytic ground truth. Writes "
                    "OUT/occlusion.json, OUT/occlusion.png and OUT/occlusion_details.json.")
    o.add_argument("--scenes", type=int, default=30, help="scenes per level (default 30)")
    o.add_argument("--levels", default="1.0,0.8,0.6,0.5,0.4,0.3",
                   help="visible fractions (default 1.0,0.8,0.6,0.5,0.4,0.3)")
    o.add_argument("--methods", default="sift,paper,ours,network",
                   help="comma-separated: network and matchers of "
                        "perception.matching.MATCHERS (sift, paper, ours, xfeat, ...)")
    o.add_argument("--templates", type=int, choices=(1, 10), default=1,
                   help="templates matched per scene (the target's first; default 1)")
    o.add_argument("--library", default=None, help="template library (default: shipped)")
    o.add_argument("--scenario", default=None,
                   help="scenario YAML: camera, plant, scene settings (default: shipped)")
    from station.cli.objects import add_arguments

    add_arguments(o)
    o.add_argument("--weights", default=None, help="grasp network weights (default: shipped)")
    o.add_argument("--targets", default=None, metavar="A,B",
                   help="the targets, in turn (default: every object of the set that the "
                        "library holds)")
    o.add_argument("--out", default="out/bench/occlusion", help="output folder")
    o.add_argument("--cache", default=None, help="scene cache folder (default OUT/scenes)")
    o.add_argument("--split", choices=("dev", "test"), default="test",
                   help="seeds: test (from 1000000, held out; default) or dev (0..9999, "
                        "the tuning seeds)")
    o.add_argument("--family", choices=("lean", "pile", "packed"), default="lean",
                   help="scene family (default lean)")
    o.add_argument("--cached-only", action="store_true",
                   help="score only the scenes already in the cache (generate none)")
    o.add_argument("--workers", type=int, default=1,
                   help="processes that generate uncached scenes in parallel (default 1)")
    o.add_argument("--no-progress", action="store_true", help="no progress bar")
    o.set_defaults(func=occlusion)


def occlusion(args: argparse.Namespace) -> int:
    """Run the occlusion benchmark; returns the exit code."""
    from core.atomic_io import refuse_other_kind, refuse_overwriting_inputs
    from core.errors import InputError
    from station.cli.objects import check_library, scenario_from
    from station.evaluation.occlusion_bench import METHODS, format_table, run_occlusion_bench
    from station.sim.catalog import base_objects
    from station.sim.object_sets import BUNDLED, scenario_objects

    refuse_other_kind(args.out, "--out", "an occlusion benchmark")
    refuse_overwriting_inputs([("--out", args.out), ("--cache", args.cache)],
                              [("--weights", args.weights)], [("--library", args.library)])
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise InputError(f"--methods: unknown {bad or methods}; choose from {', '.join(METHODS)}")
    if args.scenes < 1:
        raise InputError("--scenes must be >= 1")
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    if args.cached_only:
        cache = Path(args.cache) if args.cache else Path(args.out) / "scenes"
        if not cache.is_dir() or not any(cache.iterdir()):
            raise InputError(f"--cached-only: the scene cache {cache} is missing or empty, so "
                             "there is nothing to score; run without --cached-only to "
                             "generate the scenes (or point --cache at a filled cache)")
    scenario = scenario_from(args)
    if scenario.scene.targets:  # the named targets: their templates first
        check_library(args, scenario, list(scenario.scene.targets))
    elif scenario.object_set != BUNDLED:  # every object of the set is a target
        check_library(args, scenario, base_objects(list(scenario_objects(scenario).names)))
    from station.evaluation.progress import WARNINGS_LOG, warnings_to_file

    with warnings_to_file(Path(args.out) / WARNINGS_LOG, "this benchmark"):
        report = run_occlusion_bench(args.out, args.scenes, _floats(args.levels), methods,
                                     args.templates, args.library or scenario.templates or None,
                                 args.weights, scenario=scenario,
                                     progress=not args.no_progress, cache=args.cache,
                                     split=args.split, family=args.family,
                                     cached_only=args.cached_only, workers=args.workers)
    print(format_table(report))
    print(f"wrote {args.out}/occlusion.json and {args.out}/occlusion.png")
    return 0
