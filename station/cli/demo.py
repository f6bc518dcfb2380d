"""``occgrasp demo``: one seeded pick of a partly occluded target, with Meshcat and files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from station.cli import seed_int
from station.tasks.methods import PLANNER_HELP


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` verb."""
    p = subparsers.add_parser("demo", help="pick one partly occluded object (Meshcat + files)")
    p.add_argument("--method", default="ours",
                   help="oracle, a matcher (sift, paper, ours, ...) or module:factory, a "
                        "grasp-source factory (station.tasks.methods); default ours")
    p.add_argument("--planner", default=None,
                   help=PLANNER_HELP)
    p.add_argument("--seed", type=seed_int, default=1)
    p.add_argument("--visible", type=float, default=0.5,
                   help="requested visible fraction of the target (+-0.05)")
    p.add_argument("--target", default=None, help="catalog name of the target (default: seeded)")
    p.add_argument("--scenario", default=None, help="scenario YAML (default: shipped)")
    p.add_argument("--library", default=None, help="template library (default: shipped)")
    from station.cli.objects import add_arguments

    add_arguments(p)
    p.add_argument("--out", default="out/demo", help="folder for recording, images, result.json")
    p.add_argument("--headless", action="store_true",
                   help="no live viewer: the Meshcat URL is not announced; files are written")
    p.set_defaults(func=_demo)


VISIBLE_TOLERANCE = 0.05  # --visible's promise (+-)
# what a demo writes into --out (and clears there first)
DEMO_FILES = ("recording.html", "camera_*.png", "camera_*.tiff", "perception.png", "result.json")


def _demo(args: argparse.Namespace) -> int:
    import logging

    from core.atomic_io import (
        atomic_write_json,
        output_folder,
        refuse_other_kind,
        refuse_overwriting_inputs,
    )
    from core.errors import InputError
    from station.cli.objects import check_library, scenario_path
    from station.sim.recording import make_meshcat
    from station.sim.scenario import load_scenario
    from station.tasks.single import EpisodeConfig, run_episode, visible_range

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    refuse_other_kind(args.out, "--out", "a demo folder")
    refuse_overwriting_inputs([("--out", args.out)], [("--scenario", args.scenario)],
                              [("--library", args.library)])
    from station.tasks.methods import resolve_method, resolve_planner

    resolve_method(args.method)  # exit 2 naming a bad method before any output
    resolve_planner(args.planner)  # ... and a bad planner
    out = output_folder(args.out, "--out", create=False)  # made when the first file is written
    config = EpisodeConfig(method=args.method, visible_fraction=args.visible,
                           scenario=scenario_path(args), target=args.target,
                           library=args.library, planner=args.planner)
    scenario = load_scenario(config.scenario)
    visible_range(config, scenario)  # bad input fails before any output
    check_library(args, scenario, [args.target] if args.target else None, args.method)
    clear_demo_files(out)  # a reused --out keeps no file of an earlier demo
    meshcat = make_meshcat(headless=args.headless)
    if not args.headless:
        print(f"Meshcat (live): {meshcat.web_url()}", flush=True)
    print(f"demo: method={args.method} seed={args.seed} visible~{args.visible}", flush=True)
    from station.scenes import SceneUnreachable

    try:
        record = run_episode(config, args.seed, meshcat=meshcat, out_dir=out)
    except SceneUnreachable as err:  # a property of this seed and range: another one works
        raise InputError(f"--seed {args.seed} --visible {args.visible}: no scene "
                         f"({str(err)[:300]}); try another --seed or --visible") from None
    result = {"method": record["method"], "seed": record["seed"], "target": record["target"],
              "visible_fraction": round(record["visible_fraction"], 4),
              "pick_success": record["pick_success"], "reason": record["reason"],
              "failure": record["failure"], "retries": record["retries"],
              "looks": record["looks"], "detection_success": record["detection_success"],
              "stages": record["stages"], "sim_seconds": record["sim_seconds"],
              "wall_seconds": record["wall_seconds"]}
    atomic_write_json(out / "result.json", result, indent=2)
    for stage, info in record["stages"].items():
        extra = "".join(f" {k}={v}" for k, v in info.items() if k != "wall_s")
        print(f"  {stage:9s} {info['wall_s']:7.2f} s{extra}")
    verdict = ("picked" if result["pick_success"] else
               f"FAILED at look {result['looks']} ({result['failure']}: {result['reason']})")
    print(f"{verdict}: {result['target']} at visible fraction {result['visible_fraction']:.2f}, "
          f"{result['sim_seconds']:.1f} s simulated in {result['wall_seconds']:.1f} s wall")
    print(f"wrote {out}/recording.html, camera_*.png, perception.png (perception methods), "
          "result.json")
    if abs(result["visible_fraction"] - args.visible) > VISIBLE_TOLERANCE:
        print(f"warning: the scene's target is {result['visible_fraction']:.2f} visible, not "
              f"{args.visible:g} +-{VISIBLE_TOLERANCE:g} as asked (the generator's closest)",
              file=sys.stderr)
    if not args.headless:
        keep_viewer_up(meshcat.web_url())
    return 0 if result["pick_success"] else 1


def clear_demo_files(out: Path) -> None:
    """Remove the files a demo writes (``DEMO_FILES``) from ``out``, nothing else."""
    if out.is_dir():
        for pattern in DEMO_FILES:
            for path in out.glob(pattern):
                if path.is_file():
                    path.unlink()


def keep_viewer_up(url: str) -> None:
    """Keep this process (and so its Meshcat server) alive until Enter or Ctrl-C, when a
    person is at the terminal; otherwise say that the viewer closes with the process."""
    if sys.stdin is not None and sys.stdin.isatty():
        try:
            input(f"Meshcat viewer at {url} stays up: press Enter (or Ctrl-C) to close it ")
        except (EOFError, KeyboardInterrupt):
            print()
    else:
        print(f"stdin is not a terminal: the viewer at {url} closes now (the recording "
              "stays in recording.html)")
