"""Ablation of `ours`' guided matching and tight grasps on the occlusion benchmark's scenes.

``python -m bench.ours_ablation [--scenes N] [--out DIR]`` runs ``occgrasp bench occlusion``'s
scoring for ``ours`` four times (guided matching on/off x tight grasps kept/rejected), on the
same cached scenes (``out/bench/occlusion/scenes``, generated when missing), and prints the
success per visible fraction. Writes ``DIR/ablation.json``.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from core.atomic_io import atomic_write_json

CACHE = Path("out/bench/occlusion/scenes")


def run(scenes: int = 30, out: Path = Path("out/bench/ablation")) -> dict[str, dict]:
    """{variant: {level: success}} for the four variants."""
    import perception.transfer as transfer
    import station.evaluation.occlusion_bench as bench
    from perception.matching import make_matcher

    table: dict[str, dict] = {}
    original = transfer.transfer_ours
    try:
        for guided in (False, True):
            for tight in (False, True):
                name = f"guided={guided} tight={tight}"
                transfer.transfer_ours = functools.partial(
                    original, max_blocked_tight=0.35 if tight else 0.1)
                bench.make_matcher = functools.partial(_matcher, make_matcher, guided)
                report = bench.run_occlusion_bench(out / name.replace(" ", "_"), scenes,
                                                   methods=["ours"], cache=CACHE,
                                                   progress=False, split="dev")
                table[name] = {k: v["success"] for k, v in report["methods"]["ours"].items()}
                print(f"{name:24s}", "  ".join(f"{k} {v:.2f}" for k, v in table[name].items()),
                      flush=True)
    finally:
        transfer.transfer_ours, bench.make_matcher = original, make_matcher
    atomic_write_json(out / "ablation.json", table)
    return table


def _matcher(make_matcher, guided: bool, name: str, **kw):
    return make_matcher(name, guided=guided, **kw) if name == "ours" else make_matcher(name, **kw)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.ours_ablation", description=__doc__)
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument("--out", type=Path, default=Path("out/bench/ablation"))
    args = parser.parse_args(argv)
    run(args.scenes, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
