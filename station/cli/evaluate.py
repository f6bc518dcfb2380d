"""``occgrasp evaluate`` (headless batch of pick episodes) and ``occgrasp report DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from core.errors import InputError
from station.evaluation.config import DEFAULT_EPISODE_FN, KNOWN_METHODS
from station.tasks.methods import PLANNER_HELP


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` and ``report`` verbs."""
    p = subparsers.add_parser(
        "evaluate", help="run seeded pick episodes over methods and occlusion levels",
        description="Headless batch evaluation; rerunning the same command resumes.")
    p.add_argument("--episodes", default=None, help="scenes per method (default 20)")
    p.add_argument("--task", choices=("single", "retrieve", "clear"), default="single",
                   help="single: one named target per episode (default); retrieve: the same "
                        "target, moving up to --declutter objects off it first "
                        "(station.tasks.retrieve); clear: clear-the-table rounds, no target "
                        "named (station.tasks.clear)")
    p.add_argument("--declutter", default=None,
                   help="--task retrieve: removal grasps allowed before the target (4)")
    p.add_argument("--objects", default=None,
                   help="--task clear: objects per clear-the-table round (5)")
    p.add_argument("--rounds", default=None, help="--task clear: rounds per method (= --episodes)")
    p.add_argument("--retries", default=None,
                   help="--task clear: missed grasps an attempt retries inside itself (0..3; "
                        "default 0: every grasp is an attempt)")
    p.add_argument("--pushes", default=None,
                   help="--task clear: pushes an attempt may make to slide an object whose "
                        "grasps a touching neighbour blocks out of its row (0..3; default 1)")
    p.add_argument("--methods", default=",".join(KNOWN_METHODS),
                   help=f"comma-separated: built in ({','.join(KNOWN_METHODS)}, and every "
                        "matcher of perception.matching.MATCHERS) or module:factory, a "
                        "grasp-source factory (station.tasks.methods), e.g. "
                        "examples.custom_detector:make")
    p.add_argument("--visible", default="0.3:1.0",
                   help="visible-fraction range LO:HI to draw targets from (default 0.3:1.0)")
    p.add_argument("--workers", default="1",
                   help="worker processes (default 1; capped at the machine's CPUs)")
    p.add_argument("--force-workers", action="store_true",
                   help="start --workers processes even beyond the machine's CPUs")
    p.add_argument("--seed", default="0", help="batch seed (default 0)")
    p.add_argument("--out", required=True, help="output directory (resumed if it exists)")
    p.add_argument("--timeout", default=None,
                   help="wall-clock seconds per episode (120; a clear-the-table round: 900)")
    p.add_argument("--episode-fn", default=DEFAULT_EPISODE_FN,
                   help=f"episode function module:function (default {DEFAULT_EPISODE_FN})")
    p.add_argument("--params", default=None,
                   help="JSON object of fields of the episode function's config, e.g. "
                        "'{\"objects\": 4}' (--task clear/retrieve set their own)")
    p.add_argument("--planner", default=None,
                   help=PLANNER_HELP)
    p.add_argument("--scenario", default=None, help="scenario YAML passed to every episode")
    p.add_argument("--library", default=None,
                   help="template library of the perception methods (default: the scenario's "
                        "templates, else the shipped one)")
    p.add_argument("--targets", default=None, metavar="A,B",
                   help="single / retrieve: draw targets only from these objects of the set")
    from station.cli.objects import add_arguments

    add_arguments(p)
    p.add_argument("--split", choices=("dev", "test"), default="test",
                   help="episode seeds: test (from 1000000, held out; default) or dev (0..9999, "
                        "for tuning)")
    p.add_argument("--scenes", choices=("lean", "pile", "packed"), default=None,
                   help="scene family of every episode (default: the scenario's scene.family)")
    p.add_argument("--backend", default="local",
                   help="local (worker processes, default) or ray (one Ray task per episode)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join: auto, HOST:PORT or ray://HOST:10001 (default: "
                        "start a local Ray instance with --workers CPUs)")
    p.add_argument("--runtime-env", default=None,
                   help="Ray runtime_env as JSON or a .json file, e.g. '{\"working_dir\": \".\"}'")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_evaluate)

    r = subparsers.add_parser("report", help="summary table, summary.json and plots of a DIR "
                                             "(or of several, combined into --out)")
    r.add_argument("dir", nargs="+", help="an `occgrasp evaluate` output directory; several "
                                          "are summarised together into --out")
    r.add_argument("--out", default=None,
                   help="with several DIRs: the folder for the combined summary and plots "
                        "(not an evaluation directory; the DIRs are left as they are)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--mixed-splits", action="store_true",
                   help="combine batches of the test and the dev seeds (refused otherwise: "
                        "tuning seeds would pass for held-out ones)")
    r.add_argument("--markdown", default=None, metavar="FILE",
                   help="instead: write FILE (docs/results.md) from result folders DIR "
                        "(an evaluate batch's summary.json + config.json, or a bench "
                        "occlusion run's occlusion.json)")
    r.add_argument("--headline", default=None, metavar="README",
                   help="with --markdown: also rewrite README's headline-figures block")
    r.set_defaults(func=_report)


def _number(text: str, name: str, kind: type = int) -> int | float:
    try:
        return kind(text)
    except ValueError:
        raise InputError(f"--{name} must be a{'n integer' if kind is int else ' number'}, "
                         f"got {text!r}") from None


def parse_visible(text: str) -> tuple[float, float]:
    """``"0.3:1.0"`` -> ``(0.3, 1.0)`` (the range itself is checked by ``EvaluationConfig``)."""
    parts = text.split(":")
    if len(parts) != 2:
        raise InputError(f"--visible must be LO:HI, e.g. 0.3:1.0, got {text!r}")
    return _number(parts[0], "visible", float), _number(parts[1], "visible", float)


def parse_methods(text: str) -> tuple[str, ...]:
    """``"oracle,ours"`` -> ``("oracle", "ours")`` (names are checked by ``EvaluationConfig``)."""
    return tuple(m.strip() for m in text.split(",") if m.strip())


def _params(text: str | None) -> dict | None:
    """``--params``: a JSON object (None when not given)."""
    if text is None:
        return None
    from station.evaluation.jobs import json_object

    return json_object(text, "--params") or None


def _check_counts(args: argparse.Namespace) -> None:
    """Refuse the flags that would do nothing: ``--objects`` outside ``--task clear``,
    ``--rounds`` with ``--episodes`` (a clear batch counts rounds), an empty ``--rounds``;
    then fill in the defaults (20 episodes, 5 objects)."""
    if args.task != "clear" and args.objects is not None:
        raise InputError("--objects needs --task clear (objects per round)")
    if args.rounds is not None and args.episodes is not None:
        raise InputError("--task clear counts rounds: give --rounds or --episodes, not both")
    if args.rounds is not None and not args.rounds.strip():
        raise InputError("--rounds must be a number of rounds, got ''")
    args.episodes = args.episodes if args.episodes is not None else "20"
    args.objects = args.objects if args.objects is not None else "5"


def _task_settings(args: argparse.Namespace) -> tuple[str, str, str | None, str, dict | None]:
    """(episodes, episode function, scene family, timeout, params) for ``--task``:
    ``retrieve`` runs ``station.tasks.retrieve:run_retrieval`` with ``--declutter``
    removals; ``clear`` runs ``station.tasks.clear:run_round`` on ``--objects`` objects,
    ``--rounds`` times, on ``pile`` unless ``--scenes`` says ``packed``."""
    if args.task != "clear" and args.rounds is not None:
        raise InputError("--rounds needs --task clear (use --episodes)")
    if args.task != "retrieve" and args.declutter is not None:
        raise InputError("--declutter needs --task retrieve")
    if args.task != "clear" and args.retries is not None:
        raise InputError("--retries needs --task clear")
    if args.task != "clear" and args.pushes is not None:
        raise InputError("--pushes needs --task clear")
    _check_counts(args)
    if args.task == "single":
        return (args.episodes, args.episode_fn, args.scenes, args.timeout or "120",
                _params(args.params))
    if args.episode_fn != DEFAULT_EPISODE_FN or args.params is not None:
        raise InputError(f"--task {args.task} sets the episode function and its params; drop "
                         "--episode-fn and --params")
    if args.task == "retrieve":
        from station.tasks import retrieve

        return (args.episodes, retrieve.EPISODE_FN,
                args.scenes, args.timeout or "300",
                retrieve.task_params(_number(args.declutter or "4", "declutter")))
    if args.scenes == "lean":
        raise InputError("--task clear takes --scenes pile or packed")
    from station.tasks import clear

    return (args.rounds or args.episodes, clear.EPISODE_FN, args.scenes or "pile",
            args.timeout or "900",
            clear.task_params(_number(args.objects, "objects"),
                              _number(args.retries or "0", "retries"),
                              _number(args.pushes or str(clear.PUSHES), "pushes")))


def _evaluate(args: argparse.Namespace) -> int:
    from station.cli.objects import check_library, scenario_path
    from station.evaluation.config import EvaluationConfig, cap_workers
    from station.evaluation.report import write_report
    from station.evaluation.runner import run_batch
    from station.sim.scenario import load_scenario
    from station.tasks.config import check_params
    from station.tasks.methods import check_methods, resolve_planner

    episodes, episode_fn, scenes, timeout, params = _task_settings(args)
    if args.planner is not None:
        resolve_planner(args.planner)  # exit 2 naming a bad planner before any episode
        params = {**(params or {}), "planner": args.planner}
    params = check_params(episode_fn, params)  # exit 2 naming an unknown field
    config = EvaluationConfig(
        episodes=_number(episodes, "episodes"),
        methods=check_methods(parse_methods(args.methods)),  # exit 2 naming a bad one
        visible=parse_visible(args.visible),
        workers=cap_workers(_number(args.workers, "workers"), args.force_workers),
        seed=_number(args.seed, "seed"), timeout_s=_number(timeout, "timeout", float),
        episode_fn=episode_fn,
        scenario=scenario_path(args), split=args.split, scenes=scenes, params=params)
    scenario = load_scenario(config.scenario)
    for method in config.methods:  # a target without a template: exit 2 before any episode
        check_library(args, scenario, scenario.scene.targets or None, method)
    if episode_fn == DEFAULT_EPISODE_FN and (scenes or scenario.scene.family) == "lean":
        from station.scenes.lean import never_drawn

        for name in never_drawn(scenario):
            print(f"warning: --targets {name}: `lean` scenes never make it the target (no "
                  "free end to leave uncovered: its resting footprint is near square or "
                  "round); --scenes pile draws it", file=sys.stderr)
    result = run_batch(config, args.out, progress=not args.no_progress, backend=args.backend,
                       address=args.address, runtime_env=args.runtime_env)
    counts = result.status_counts
    write_report(args.out, plots=not args.no_plots)  # files first: a closed stdout loses none
    print(f"{result.ran} episodes run, {result.skipped} resumed, in {result.elapsed_s:.1f} s "
          f"({result.episodes_per_min:.1f}/min); status: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    return 0 if counts.get("ok") else 1


def _report(args: argparse.Namespace) -> int:
    from station.evaluation.report import write_combined_report, write_report

    if args.markdown is not None:
        return _markdown(args)

    if args.out is None and len(args.dir) > 1:
        raise InputError(f"{len(args.dir)} directories given: --out names the folder for "
                         "their combined summary")
    if args.out is None:
        write_report(args.dir[0], plots=not args.no_plots)
    else:
        write_combined_report(args.dir, args.out, plots=not args.no_plots,
                              mixed_splits=args.mixed_splits)
    return 0


def _markdown(args: argparse.Namespace) -> int:
    """``report --markdown FILE [--headline README] DIR...``: the measured-figures page."""
    from core.atomic_io import atomic_write_text
    from station.evaluation import markdown

    results = markdown.load_results(args.dir)
    atomic_write_text(args.markdown, markdown.results_markdown(results))
    if args.headline is not None:
        readme = Path(args.headline)
        table = markdown.headline_table([r for r in results if r.split == "test"],
                                        readme.parent)
        atomic_write_text(readme, markdown.replace_headline(readme.read_text(), table))
    print(f"{args.markdown}: {len(results)} results")
    return 0
