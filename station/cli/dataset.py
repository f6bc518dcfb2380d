"""``occgrasp dataset synth``: render a Cornell-format dataset with analytic labels."""

from __future__ import annotations

import argparse

from station.cli import verb_group


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` verb group."""
    parser, verbs = verb_group(subparsers, "dataset", "grasp datasets (synthetic, Cornell layout)")
    synth = verbs.add_parser("synth", help="render single-object images with analytic labels")
    synth.add_argument("--out", required=True, help="output folder (Cornell layout)")
    synth.add_argument("--images", type=int, default=1000, help="number of images")
    synth.add_argument("--seed", type=int, default=0)
    synth.add_argument("--objects", default="all", help="comma-separated catalog names or 'all'")
    synth.add_argument("--scenario", default=None, help="scenario YAML (default: shipped)")
    synth.add_argument("--no-progress", action="store_true")
    synth.set_defaults(func=_synth)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)


def _synth(args: argparse.Namespace) -> int:
    from station.scenario import load_scenario
    from station.synthetic_dataset import generate_dataset

    objects = None if args.objects == "all" else [o for o in args.objects.split(",") if o]
    mapping = generate_dataset(args.out, args.images, args.seed, objects,
                               load_scenario(args.scenario), progress=not args.no_progress)
    print(f"wrote {len(mapping)} images of {len(set(mapping.values()))} objects to {args.out}")
    return 0
