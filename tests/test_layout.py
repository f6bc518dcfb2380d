"""The layout the architecture promises: stages as packages, no import circles."""

from __future__ import annotations

from pathlib import Path

from station.scenes import FAMILIES
from station.sim.code_version import PROJECT_PACKAGES, imported_names
from station.sim.scenario import SCENE_FAMILIES

REPO = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    return {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__"): p
            for pkg in PROJECT_PACKAGES for p in (REPO / pkg).rglob("*.py")}


def _import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere (function-local imports included;
    an import of a parent package of the importer is not an edge)."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        deps = set()
        for dep in imported_names(path, name):
            while dep and dep not in mods:
                dep = dep.rpartition(".")[0]
            if dep and dep != name and not name.startswith(dep + "."):
                deps.add(dep)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (iterative Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        comp.append(top)
                        if top == node:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(graph[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return found


def test_no_import_circles_even_through_function_local_imports():
    graph = _import_graph()
    assert len(graph) > 100
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_station_has_no_loose_modules():
    loose = sorted(p.name for p in (REPO / "station").glob("*.py")
                   if p.name not in ("__init__.py", "__main__.py"))
    assert loose == []


def test_the_scenario_names_the_families_the_generator_implements():
    assert set(SCENE_FAMILIES) == set(FAMILIES)
