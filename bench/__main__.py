"""Run every benchmark and print a table; write out/bench/bench.json."""

from __future__ import annotations

import importlib
import sys
import warnings
from pathlib import Path

from core.atomic_io import atomic_write_json

BENCHMARKS = [
    ("station_bench", "bench_render"),
    ("station_bench", "bench_scene_generation"),
    ("station_bench", "bench_pile_settling"),
    ("station_bench", "bench_parallel_generation"),
    ("episode_bench", "bench_pick_cycle"),
    ("episode_bench", "bench_episode_throughput"),
    ("planning_bench", "bench_planning_scenes"),
    ("perception_bench", "bench_matching"),
    ("matcher_bench", "bench_matchers"),
    ("network_bench", "bench_network_inference"),
    ("ray_bench", "bench_ray_backend"),
]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks named in argv (``module.function`` or function names), or all."""
    warnings.filterwarnings("ignore")
    wanted = set(argv if argv is not None else sys.argv[1:])
    results: dict[str, dict] = {}
    for module_name, fn_name in BENCHMARKS:
        if wanted and fn_name not in wanted:
            continue
        try:
            module = importlib.import_module(f"bench.{module_name}")
        except ModuleNotFoundError:
            continue
        print(f"== {fn_name}", flush=True)
        figures = getattr(module, fn_name)()
        for key, value in figures.items():
            print(f"  {key:40s} {value:12.4g}" if isinstance(value, float) else
                  f"  {key:40s} {value}")
        results[fn_name] = figures
    out = Path("out/bench")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "bench.json", results, indent=2)
    print(f"wrote {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
