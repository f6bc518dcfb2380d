"""The truth boundary as a structure: no perception method's code path imports ``station.truth``.

``station.truth`` holds everything that reads the simulator's state (the oracle, the judge,
ground truth, occlusion and scene measurement). The perception core, the planner and the
GraspDetector see only what a real cell has; these tests fail as soon as any import statement
on their path (function-local ones included) reaches the truth package.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from station.sim.code_version import source_closure

REPO = Path(__file__).resolve().parents[1]
TRUTH = REPO / "station" / "truth"
# What the camera-only methods (sift, paper, ours) run: perception, the detector system,
# the planner and the pick cycle.
METHOD_PATH = ("perception", "perception.detector_system", "perception.detect_any",
               "perception.unknown_objects", "planning", "planning.pick_cycle",
               "planning.run_pick", "planning.sensed_scene", "planning.grasp_planner",
               "planning.push_planner", "planning.pick_modes")


def _package_modules(package: str) -> list[str]:
    root = REPO / package
    return sorted(".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
                  for p in root.rglob("*.py"))


@pytest.mark.parametrize("package", ["perception", "planning"])
def test_no_module_of_the_package_reaches_the_truth_by_any_import(package):
    modules = _package_modules(package)
    assert len(modules) > 10
    closure = source_closure(tuple(modules))
    reached = sorted(str(p.relative_to(REPO)) for p in closure if TRUTH in p.parents)
    assert reached == [], f"{package} imports the truth package: {reached}"
    # nor anything of the station: the perception core and the planner stand on their own
    station = sorted(str(p.relative_to(REPO)) for p in closure
                     if (REPO / "station") in p.parents)
    assert station == [], f"{package} imports the station: {station}"


def test_the_closure_follows_function_local_imports(tmp_path):
    """The check is not vacuous: a function-local import of the truth is found."""
    closure = source_closure(("station.scenes.bench_scenes",))
    assert TRUTH / "ground_truth.py" in closure  # imported inside a function there


def test_importing_a_method_path_loads_no_truth_module():
    code = ("import sys, importlib\n"
            f"for m in {METHOD_PATH!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.startswith('station')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                         text=True, check=True).stdout
    assert "station.truth" not in out, out
