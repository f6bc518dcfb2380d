"""``occgrasp dataset synth``: render a Cornell-format dataset with analytic labels."""

from __future__ import annotations

import argparse

from station.cli import seed_int, verb_group


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` verb group."""
    parser, verbs = verb_group(subparsers, "dataset", "grasp datasets (synthetic, Cornell layout)")
    synth = verbs.add_parser("synth", help="render single-object images with analytic labels")
    synth.add_argument("--out", required=True,
                       help="output folder (Cornell layout); must be new or empty unless "
                            "--overwrite or --append")
    synth.add_argument("--images", type=int, default=1000, help="number of images")
    synth.add_argument("--seed", type=seed_int, default=0)
    synth.add_argument("--objects", default="all", help="comma-separated catalog names or 'all'")
    synth.add_argument("--scenario", default=None, help="scenario YAML (default: shipped)")
    from station.cli.objects import add_arguments

    add_arguments(synth)
    synth.add_argument("--no-progress", action="store_true")
    synth.add_argument("--randomize", action="store_true",
                       help="domain randomization towards real photos: oblique cameras, "
                            "table-like backgrounds, shadows, plain/recoloured objects, "
                            "light, blur, sensor and depth noise with holes")
    synth.add_argument("--procedural", type=float, default=0.0, metavar="FRACTION",
                       help="fraction of the images (0-1, spread evenly) showing a new "
                            "procedural object (mug, L-shape, tool, ring, shoe, plain box or "
                            "cylinder; compound collision geometry) instead of a catalog "
                            "object; z.txt names them proc_<family>_<index> (default 0)")
    mode = synth.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true",
                      help="replace the dataset in --out (removes only its pcdXXXX* files and "
                           "z.txt, once the new images are rendered)")
    mode.add_argument("--append", action="store_true",
                      help="add images after the last image id in --out (z.txt extended)")
    synth.set_defaults(func=_synth)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)


def _synth(args: argparse.Namespace) -> int:
    from core.atomic_io import refuse_other_kind
    from station.cli.objects import scenario_from
    from station.datagen.synthetic_dataset import generate_dataset, prepare_output
    from station.datagen.template_builder import object_names

    refuse_other_kind(args.out, "--out", "a Cornell dataset")
    scenario = scenario_from(args)
    objects = object_names(args.objects, scenario)
    mode = "overwrite" if args.overwrite else "append" if args.append else "new"
    prepare_output(args.out, mode)  # refuse a bad --out before the renderer starts
    mapping = generate_dataset(args.out, args.images, args.seed, objects,
                               scenario, progress=not args.no_progress,
                               mode=mode, randomize=args.randomize,
                               procedural=args.procedural)
    print(f"{args.out} holds {len(mapping)} images of {len(set(mapping.values()))} objects "
          f"({args.images} rendered now)")
    return 0
