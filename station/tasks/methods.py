"""The method registry: what ``--methods`` of ``occgrasp evaluate`` (and ``demo --method``)
accepts, and how a method's grasp source is built.

A method is named by one string, kept as given in the records and summaries:

* ``oracle`` -- ground truth (``station.truth.oracle_system.OracleGraspSource``; its cycle
  plans on the plant's body poses);
* every matcher of ``perception.matching.MATCHERS`` (``sift``, ``paper``, ``ours``, and any
  matcher added there) -- a ``perception.detector_system.GraspDetector`` with that matcher;
* ``module:factory`` -- any importable callable ``factory(ctx: SourceContext) -> LeafSystem``
  (the current directory is on the import path, as for ``python -m``), e.g.
  ``examples.custom_detector:make``.

A factory's system is a grasp source: it outputs a ``perception.observation.GraspObservation``
on an output port named ``observation``. Its inputs, all optional, are connected by name:
``color_image`` (ImageRgba8U), ``depth_image`` (ImageDepth32F, metres) and ``X_WC`` (abstract
RigidTransform) from the station camera; the multi-attempt tasks fix ``target`` (str),
``exclude`` (list of names) and ``near`` (a scene-pixel outline) when it declares them. It
sees what a real cell has: nothing of the simulator's state.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import InputError

ORACLE = "oracle"


@dataclass(frozen=True)
class SourceContext:
    """What a grasp-source factory receives.

    ``intrinsics``: the station camera's 3x3 K; ``library``: the template library folder
    (``TemplateLibrary.load`` it if you match templates); ``target``: the catalog name of the
    object to pick, None when any object will do (``--task clear``, a retrieval's removals);
    ``scenario``: the ``station.sim.scenario.Scenario`` (camera, workspace, objects);
    ``method``: the method string as given."""

    intrinsics: np.ndarray
    library: str
    target: str | None
    scenario: object
    method: str


Factory = Callable[[SourceContext], object]


@dataclass(frozen=True)
class Method:
    """A resolved method: its string and, except for the oracle, its factory."""

    name: str
    factory: Factory | None

    @property
    def truth(self) -> bool:
        """The oracle: built on the station's ground truth, its cycle plans on body poses."""
        return self.factory is None

    @property
    def matcher(self) -> str | None:
        """The built-in matcher's name, None for the oracle and user factories."""
        from perception.matching import MATCHERS

        return self.name if self.name in MATCHERS else None


def builtin_methods() -> tuple[str, ...]:
    """``oracle`` and every matcher name of ``perception.matching.MATCHERS``."""
    from perception.matching import MATCHERS

    return (ORACLE, *MATCHERS)


def _detector_factory(matcher: str) -> Factory:
    def make(ctx: SourceContext):
        from perception.detector_system import GraspDetector

        return GraspDetector(worker_library(ctx.library), matcher=matcher, target=ctx.target,
                             intrinsics=ctx.intrinsics, any_target=ctx.target is None)

    return make


def _import_factory(spec: str, what: str = "method") -> Factory:
    module_name, _, attr = spec.partition(":")
    cwd = os.getcwd()
    if cwd not in sys.path:  # like ``python -m``: modules of the current directory import
        sys.path.insert(0, cwd)
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except Exception as err:  # any failure to import the user's module is bad input
        raise InputError(f"{what} {spec!r}: cannot load {attr!r} from {module_name!r} "
                         f"({type(err).__name__}: {err})") from err
    if not callable(factory):
        raise InputError(f"{what} {spec!r}: {attr!r} is not callable")
    return factory


def resolve_method(spec: str) -> Method:
    """The ``Method`` named by ``spec`` (see the module docstring); ``InputError`` naming it
    when it is neither built in nor an importable ``module:factory``."""
    from perception.matching import MATCHERS

    spec = str(spec).strip()
    if spec == ORACLE:
        return Method(spec, None)
    if spec in MATCHERS:
        MATCHERS[spec].check_available()  # InputError naming a missing extra's install line
        return Method(spec, _detector_factory(spec))
    if ":" in spec:
        return Method(spec, _import_factory(spec))
    raise InputError(f"unknown method {spec!r}; choose from {', '.join(builtin_methods())} "
                     "or give module:factory")


PLANNER_HELP = ("module:factory of your grasp planner (factory() returns a "
                "planning.planner.GraspPlanner, e.g. examples.custom_planner:CentreFirst); "
                "default plan_pick")


def resolve_planner(spec: str | None):
    """The ``planning.planner.GraspPlanner`` that ``spec`` (``module:factory``, called with no
    arguments) builds, or None for the default ``plan_pick``; ``InputError`` naming it."""
    if spec is None:
        return None
    if ":" not in str(spec):
        raise InputError(f"planner {spec!r}: give module:factory, e.g. "
                         "examples.custom_planner:CentreFirst")
    planner = _import_factory(str(spec).strip(), "planner")()
    if not callable(planner):
        raise InputError(f"planner {spec!r}: its factory returned {type(planner).__name__}, "
                         "not a callable planner(scene, candidates, q_start, config)")
    return planner


def check_methods(specs: Iterable[str]) -> tuple[str, ...]:
    """``specs`` if every one resolves (``InputError`` naming the first bad one)."""
    specs = tuple(specs)
    for spec in specs:
        resolve_method(spec)
    return specs


def build_source(method: Method, intrinsics: np.ndarray, library: str | Path,
                 target: str | None, scenario) -> object:
    """The grasp-source system of a non-oracle ``method`` (not yet in a diagram); a system
    without an ``observation`` output is an ``InputError``."""
    if method.truth:
        raise ValueError("the oracle's source is built on the station (add_grasp_source)")
    system = method.factory(SourceContext(np.asarray(intrinsics, float), str(library), target,
                                          scenario, method.name))
    if not hasattr(system, "HasOutputPort") or not system.HasOutputPort("observation"):
        raise InputError(f"method {method.name!r}: the factory must return a LeafSystem with "
                         "an output port named 'observation' (a GraspObservation)")
    return system


def connect_source_camera(builder, station_system, source) -> None:
    """Connect the station camera's ``camera.<port>`` outputs to those of ``source``'s inputs
    that it declares among ``color_image``, ``depth_image`` and ``X_WC``."""
    from station.sim.camera_io import DETECTOR_PORTS

    for port in DETECTOR_PORTS:
        if source.HasInputPort(port):
            builder.Connect(station_system.GetOutputPort(f"camera.{port}"),
                            source.GetInputPort(port))


_LIBRARIES: dict[tuple[str, tuple], object] = {}


def worker_library(root: str | Path):
    """The template library at ``root``, loaded once per process (a batch worker runs many
    episodes): reloaded only when a template's manifest changed on disk."""
    from perception.templates import MANIFEST, TemplateLibrary

    root = Path(root).resolve()
    stamp = tuple(sorted((p.parent.name, p.stat().st_mtime_ns)
                         for p in root.glob(f"*/{MANIFEST}")))
    key = (str(root), stamp)
    if key not in _LIBRARIES:
        _LIBRARIES.clear()
        _LIBRARIES[key] = TemplateLibrary.load(root)
    return _LIBRARIES[key]
