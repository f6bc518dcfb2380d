"""``occgrasp detect``: find a library template in any image and transfer its grasps."""

from __future__ import annotations

import argparse


def matcher_name(name: str) -> str:
    """``name`` when it is a matcher of ``perception.matching.MATCHERS`` (argparse type)."""
    from perception.matching import MATCHERS

    if name not in MATCHERS:
        raise argparse.ArgumentTypeError(f"unknown matcher {name!r}; choose from "
                                         f"{', '.join(MATCHERS)}")
    return name


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``detect`` verb."""
    p = subparsers.add_parser(
        "detect", help="detect a target's grasps in a scene image via its template",
        description="Match the target's template to the scene (SIFT or XFeat features, "
                    "--matcher), transfer its grasps and write a Fig.-8-style figure and/or "
                    "JSON. Exit 0 with grasps, 1 when none "
                    "was found (reason given), 2 on bad input.")
    p.add_argument("--library", required=True, help="template library folder")
    p.add_argument("--target", required=True, help="template (object) name")
    p.add_argument("--scene", required=True, help="scene image (PNG/JPG)")
    p.add_argument("--depth", default=None, help="scene depth image (TIFF/PNG/NPY)")
    p.add_argument("--depth-scale", type=float, default=1.0,
                   help="metres per depth unit (default 1.0; 0.001 for millimetre PNGs)")
    p.add_argument("--matcher", type=matcher_name, default="ours",
                   help="a matcher of perception.matching.MATCHERS (sift, paper, ours, xfeat, "
                        "...; xfeat needs the 'learned' extra); default: ours")
    p.add_argument("--out", default=None, help="figure PNG to write")
    p.add_argument("--json", default=None, help="JSON result file to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run detection; returns the exit code."""
    from core.atomic_io import (
        atomic_write_json,
        check_output_file,
        refuse_overwriting_inputs,
    )
    from core.errors import InputError
    from perception.figures import (
        detection_figure,
        detection_record,
        downscale_scene,
        save_figure,
    )
    from perception.matching import make_matcher
    from perception.templates import TemplateLibrary, read_depth, read_image
    from perception.transfer import detect

    refuse_overwriting_inputs([("--out", args.out), ("--json", args.json)],
                              [("--scene", args.scene), ("--depth", args.depth)],
                              [("--library", args.library)])
    for path, image in ((args.out, True), (args.json, False)):
        if path:
            check_output_file(path, image)
    matcher = make_matcher(args.matcher)  # exit 2 naming the extra when it is missing
    template = TemplateLibrary(args.library).get(args.target)
    scene = read_image(args.scene)
    depth = None
    if args.depth:
        depth = read_depth(args.depth, args.depth_scale, check_range=True)
        if depth.shape != scene.shape[:2]:
            raise InputError(f"depth {args.depth} is {depth.shape}, scene image is "
                             f"{scene.shape[:2]}")
    full = scene.shape[:2]
    scene, depth, scale = downscale_scene(scene, depth)
    if scale < 1.0:
        print(f"note: scene {args.scene} is {full[1]}x{full[0]} px; detecting on a copy "
              f"shrunk to {scene.shape[1]}x{scene.shape[0]} (scale {scale:.3f}); the JSON "
              "gives original pixels, the figure shows the shrunk scene")
    det = detect(template, scene, depth, matcher)
    record = detection_record(args.target, args.matcher, det, scale)
    if args.out:
        view = template.all_views[det.view]  # the view that matched (a rolled can's side)
        save_figure(args.out, detection_figure(view.image, view.grasps, scene, det))
    if args.json:
        atomic_write_json(args.json, record)
    if det.grasps:
        best = record["grasps"][0]
        print(f"{args.target}: {len(det.grasps)} grasps, {record['inliers']} inliers; best "
              f"x={best['x']:.1f} y={best['y']:.1f} theta={best['theta_deg']:.1f} deg "
              f"score={best['score']:.3f}")
        return 0
    print(f"{args.target}: no grasp found ({det.reason})")
    return 1
