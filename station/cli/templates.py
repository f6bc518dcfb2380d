"""``occgrasp templates build`` (render templates in the station) and ``templates add``
(a template from the user's own camera image)."""

from __future__ import annotations

import argparse

from station.cli import seed_int, verb_group


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``templates`` verb group."""
    _, verbs = verb_group(subparsers, "templates", "manage the template library")
    b = verbs.add_parser(
        "build", help="render catalog objects with the station camera and store templates",
        description="For each object: render it alone in its resting pose, mask it from the "
                    "label image, label grasps (analytic antipodal labeler or the grasp "
                    "network, the default: its weights' name and sha256 go into the manifest) and "
                    "store image, mask, depth, SIFT features, grasps and K. The shipped "
                    "libraries: occgrasp templates build --objects all --out models/templates "
                    "(network) and --grasps analytic --out models/templates_analytic")
    b.add_argument("--scenario", default=None,
                   help="scenario YAML: its camera renders the templates (default: shipped)")
    b.add_argument("--render-scale", type=int, default=1, metavar="K",
                   help="render templates at K x the camera's resolution, same field of view "
                        "(default 1): more SIFT features on sparse printed artwork")
    b.add_argument("--objects", default="all",
                   help="'all' (the object set's objects) or comma-separated names")
    from station.cli.objects import add_arguments

    add_arguments(b)
    b.add_argument("--out", required=True, help="library folder (created if missing)")
    b.add_argument("--grasps", choices=("network", "analytic"), default="network",
                   help="grasp source: the grasp network (default) or the analytic "
                        "antipodal labeler")
    b.add_argument("--weights", default=None,
                   help="grasp network weights for --grasps network (default: the shipped "
                        "models/weights file)")
    b.add_argument("--fit-grasps", choices=("mask", "none"), default="none",
                   help="network grasps: 'none' (default) stores them as the network gave "
                        "them; 'mask' keeps each proposal's centre and angle and re-measures "
                        "its width and jaws on the render's silhouette, dropping those whose "
                        "jaws cannot close on it (perception.template_grasps)")
    b.add_argument("--seed", type=seed_int, default=0, help="labeler seed (default 0)")
    b.add_argument("--rolls", type=int, default=None,
                   help="views of a lying cylinder, evenly spaced in roll about its axis "
                        "(default 8); any other object gets a turned-over view (a box at least "
                        "3.5 cm tall also its two long sides); 1 = the resting pose only")
    b.set_defaults(func=build)
    a = verbs.add_parser(
        "add", help="add a template from an image (and optional depth, mask, intrinsics)",
        description="Compute SIFT once and store the template. Grasps come from --grasps "
                    "(Cornell rectangles: 4 'x y' lines each, ranked in file order, first = "
                    "best) or, without --grasps, from the grasp network (the shipped "
                    "weights or --weights; give --depth for its RG-D input).")
    a.add_argument("--library", required=True, help="library folder (created if missing)")
    a.add_argument("--name", required=True,
                   help="object name (letters, digits, _ . -; not starting with '.')")
    a.add_argument("--image", required=True, help="template image (one object)")
    a.add_argument("--depth", default=None, help="depth image (TIFF/PNG/NPY)")
    a.add_argument("--depth-scale", type=float, default=1.0, help="metres per depth unit")
    a.add_argument("--mask", default=None, help="object mask image (nonzero = object)")
    a.add_argument("--intrinsics", default=None, help="JSON with K or fx, fy, cx, cy")
    a.add_argument("--grasps", default=None, help="Cornell-format grasp rectangles")
    a.add_argument("--weights", default=None,
                   help="grasp network weights used when no --grasps (default: shipped)")
    a.add_argument("--fit-grasps", choices=("mask", "none"), default="none",
                   help="network grasps: 'mask' fits them to --mask as `templates build "
                        "--fit-grasps mask` does (needs --mask, --depth and --intrinsics); "
                        "'none' (default) stores them as predicted")
    a.add_argument("--overwrite", action="store_true",
                   help="replace an existing template (atomically: a rejected input leaves "
                        "the old one as it was)")
    a.set_defaults(func=add)


def build(args: argparse.Namespace) -> int:
    """Build station templates; returns the exit code."""
    from core.atomic_io import refuse_other_kind
    from core.errors import InputError
    from station.cli.objects import scenario_from
    from station.datagen.template_builder import (
        CYLINDER_ROLLS,
        build_library,
        feature_warnings,
        object_names,
    )
    from station.sim.paths import DEFAULT_WEIGHTS

    refuse_other_kind(args.out, "--out", "a template library")
    if args.fit_grasps == "mask" and args.grasps != "network":
        raise InputError(f"--fit-grasps mask fits network grasps; --grasps {args.grasps} "
                         "grasps are stored as labelled")
    scenario = scenario_from(args)
    names = object_names(args.objects, scenario)
    rolls = CYLINDER_ROLLS if args.rolls is None else args.rolls
    if rolls < 1:
        raise InputError(f"--rolls must be >= 1 (got {rolls})")
    weights = args.weights or (DEFAULT_WEIGHTS if args.grasps == "network" else None)
    refused: list[str] = []
    lib = build_library(args.out, names, args.grasps, weights, scenario=scenario,
                        seed=args.seed, rolls=rolls, refused=refused,
                        render_scale=args.render_scale, fit=args.fit_grasps == "mask")
    built = [n for n in names if n in lib]
    for line in refused + feature_warnings(lib, built):
        print(f"warning: {line}")
    total = sum(f.stat().st_size for f in lib.root.rglob("*") if f.is_file())
    views = sum(len(lib.get(n).all_views) for n in built)
    print(f"built {len(built)} templates, {views} views ({args.grasps} grasps) in "
          f"{lib.root}: {len(lib)} in the library, {total / 1e6:.2f} MB")
    if len(built) < len(names):
        print(f"no template for {', '.join(n for n in names if n not in lib)} (see above)")
        return 1
    return 0


def add(args: argparse.Namespace) -> int:
    """Add one template; returns the exit code."""
    import numpy as np

    from core.atomic_io import refuse_other_kind
    from core.errors import InputError
    from perception.templates import (
        TemplateLibrary,
        check_name,
        read_depth,
        read_image,
        read_intrinsics,
        read_user_grasps,
    )

    check_name(args.name)
    refuse_other_kind(args.library, "--library", "a template library")
    lib = TemplateLibrary(args.library, create=True)
    if args.name in lib and not args.overwrite:
        raise InputError(f"template {args.name!r} already exists in {lib.root} "
                         "(pass --overwrite to replace it)")
    image = read_image(args.image)
    depth = read_depth(args.depth, args.depth_scale, check_range=True) if args.depth else None
    mask = None
    if args.mask:
        m = read_image(args.mask)
        mask = (m if m.ndim == 2 else m[:, :, 0]) > 0
        if not mask.any():
            raise InputError(f"--mask {args.mask} is an empty mask (every pixel is 0): "
                             "nothing in it marks the object")
    K = read_intrinsics(args.intrinsics, image.shape[:2]) if args.intrinsics else None
    meta = None
    if args.grasps and args.fit_grasps == "mask":
        raise InputError("--fit-grasps mask fits the network's grasps; --grasps rectangles "
                         "are stored as given")
    if args.grasps:
        grasps, source = read_user_grasps(args.grasps, image.shape[:2]), "user"
    else:
        from perception.template_grasps import fit_to_mask
        from station.datagen.template_builder import FIT_PROPOSALS, network_grasp_fn
        from station.sim.paths import DEFAULT_WEIGHTS

        fit = args.fit_grasps == "mask"
        if fit and any(v is None for v in (mask, depth, K)):
            raise InputError("--fit-grasps mask needs --mask, --depth and --intrinsics "
                             "(the silhouette and its scale in metres)")
        predict = network_grasp_fn(args.weights or DEFAULT_WEIGHTS,
                                   FIT_PROPOSALS if fit else None)
        rgb = image if image.ndim == 3 else image[:, :, None].repeat(3, axis=2)
        grasps, source = predict(np.ascontiguousarray(rgb[..., :3]), depth), "network"
        if fit:
            grasps = fit_to_mask(grasps, mask, depth, K)
        meta = {"grasp_weights": predict.weights_info, "grasp_fit": "mask" if fit else "none"}
        if not grasps:
            fitted = " that fits the mask" if fit else ""
            raise InputError(f"the grasp network found no grasp{fitted} on {args.image}; "
                             "pass --grasps with hand-annotated rectangles")
    t = lib.add_template(args.name, image, depth=depth, mask=mask, K=K, grasps=grasps,
                         grasp_source=source, overwrite=args.overwrite, meta=meta)
    how = source + (", fitted to the mask" if (meta or {}).get("grasp_fit") == "mask" else "")
    print(f"added template {t.name!r} to {lib.root}: {len(t.features)} SIFT features, "
          f"{len(t.grasps)} grasps ({how})")
    return 0
