"""Seeded scene families and the generator that settles them and *measures* visibility.

A family (``lean``, ``pile``, ``packed``) composes a scene from ``(seed, sub-seed)`` and
places it for a cover parameter ``d``; the generator settles it on a light rig
(``station.scenes.rig``), measures the target's visible fraction from the label image and
bisects ``d`` until the fraction lands in the requested range (within the scenario's
tolerance). A composition that cannot get there is retried with the next sub-seed, and the
log and the final error say why (e.g. "with the most cover the target stays 0.62 visible").
The accepted scene records the objects touching the target and whether the oracle has a
collision-free top-down grasp on it (``graspable``), so impossible scenes can be counted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from core.errors import InputError
from station.scenes.geometry import on_table
from station.scenes.lean import Lean
from station.scenes.pile import Packed, Pile
from station.scenes.rig import scene_rig
from station.sim.scenario import Scenario
from station.sim.scene_spec import SceneSpec
from station.truth.scene_measure import clear_grasps, out_of_view, touching

log = logging.getLogger(__name__)
FAMILIES = {"lean": Lean(), "pile": Pile(), "packed": Packed()}
MIN_ALONE_PIXELS = 200  # the target must cover at least this many pixels when alone
TABLE_RADIUS = {"lean": 0.35}  # m from the workspace centre; others: the default below
WIDE_TABLE_RADIUS = 0.5
# Families that settle to rest (``pile``): a settle is looked at after ``rig.WATCH_AT`` s and
# stopped there when the target's visible fraction is this far outside the range (it seldom
# comes back: on 40 ``dev`` seeds at 0.3, 6 of 169 such settles ended in the range).
EARLY_MARGIN = 0.1
# Families with ``fresh_when_far``: a composition whose first settle leaves the target this
# far above the range is dropped for the next sub-seed (on 60 ``dev`` seeds at 0.3, 3 of 42
# such compositions reached the range, after 69 more settles).
FAR_MARGIN = 0.15


def get_family(name: str):
    """The family called ``name``; InputError listing the known ones otherwise."""
    if name not in FAMILIES:
        raise InputError(f"unknown scene family {name!r}; choose from {', '.join(FAMILIES)}")
    return FAMILIES[name]


@dataclass
class _Tries:
    """What the attempts of one composition reached (to say why a range was missed)."""

    fractions: list[float] = field(default_factory=list)  # of acceptable poses
    failures: dict[str, int] = field(default_factory=dict)

    def fail(self, reason: str) -> None:
        self.failures[reason] = self.failures.get(reason, 0) + 1

    def why(self, lo: float, hi: float, tol: float) -> str:
        parts = []
        if self.fractions:
            least, most = min(self.fractions), max(self.fractions)
            if least > hi + tol:
                parts.append(f"with the most cover tried the target stays {least:.2f} visible")
            elif most < lo - tol:
                parts.append(f"with the least cover tried the target is only {most:.2f} "
                             "visible")
            else:
                parts.append(f"visible {least:.2f}-{most:.2f} over "
                             f"{len(self.fractions)} settled tries, none inside the range")
        else:
            parts.append("no try settled acceptably")
        parts += [f"{n} x {reason}" for reason, n in sorted(self.failures.items())]
        return "; ".join(parts)


@dataclass
class _Bracket:
    """Safeguarded regula falsi on the cover parameter ``d``: the visible fraction grows with
    ``d``; ends without a measurement use the priors (0.2 at d = 0, 1.0 at d = 1)."""

    lo: float = 0.0
    hi: float = 1.0
    f_lo: float | None = 0.2
    f_hi: float | None = 1.0

    def next(self, goal: float) -> float:
        width = self.hi - self.lo
        if self.f_lo is None or self.f_hi is None or self.f_hi <= self.f_lo:
            return self.lo + 0.5 * width
        t = (goal - self.f_lo) / (self.f_hi - self.f_lo)
        return self.lo + width * min(0.8, max(0.2, t))

    def update(self, d: float, frac: float, failure: str | None, hi: float) -> None:
        if failure is not None and "free end" in failure:
            self.lo, self.f_lo = d, frac  # the occluder reaches the far end: move it out
        elif failure is not None:
            self.hi, self.f_hi = d, None  # slid off: cover more
        elif frac > hi:
            self.hi, self.f_hi = d, frac  # too visible: cover more
        else:
            self.lo, self.f_lo = d, frac


def _attempt_failure(rig, fam, comp, scenario, settled, label, frac, alone,
                     d, in_view: bool, moving: list[str]) -> str | None:
    radius = TABLE_RADIUS.get(fam.name, WIDE_TABLE_RADIUS)
    if not on_table(settled, scenario, radius):
        return "an object fell off the table or out of the workspace"
    if moving:
        return (f"{', '.join(moving)} still moving after "
                f"{scenario.scene.settle_max_seconds:g} s of settling")
    outside = out_of_view(rig, settled) if in_view else []
    if outside:
        return f"{', '.join(outside)} came to rest outside the camera's view"
    if alone <= MIN_ALONE_PIXELS:
        return f"the target shows only {alone} px even alone"
    if d is not None and frac > 1.0 - fam.min_cover:
        return "everything dropped on the target slid off it"
    return fam.check(rig, comp, settled, label, d)


class _Look:
    """A settle's ``watch``: measures the target at ``rig.WATCH_AT`` s and stops the settle
    when its visible fraction lies outside ``lo..hi`` (``measured`` keeps what
    ``rig.visible_fraction`` said)."""

    def __init__(self, rig, target: str, lo: float, hi: float) -> None:
        self.rig, self.target, self.lo, self.hi = rig, target, lo, hi
        self.measured, self.stopped = None, False

    def __call__(self, context) -> bool:
        self.measured = self.rig.visible_fraction(self.target, context)
        self.stopped = not self.lo <= self.measured[0] <= self.hi
        return self.stopped


class SceneUnreachable(RuntimeError):
    """No composition of a seed reaches the requested visible fraction (the message says
    why). A property of the seed, not of any method: batch evaluation records such a seed as
    ``no_scene`` and leaves it out of every method's rates."""

    record_status = "no_scene"


class UnreachableTarget(InputError, RuntimeError):
    """The named target cannot be occluded to the range in this family, whatever the seed
    (an upright cylinder on ``lean``): bad input where a person named them (exit 2), and a
    RuntimeError to the searches that go on with the next seed or target."""


def generate_scene(scenario: Scenario, seed: int, visible: tuple[float, float] | None = None,
                   target: str | None = None, family: str | None = None,
                   in_view: bool = False) -> SceneSpec:
    """A settled scene of ``family`` (default: the scenario's ``scene.family``) whose
    target's measured visible fraction lies in ``visible`` (+-tolerance); with ``in_view``
    every object's centre also comes to rest inside the camera image (``out_of_view``:
    clear the table, where each object is to be picked, needs them all in sight).

    ``visible`` defaults to the scenario's range. Deterministic for a seed. Up to
    ``scene.max_subseeds`` compositions are searched; those dropped after their first settle
    (``fresh_when_far``) do not count, up to as many again. Raises ``InputError`` for a bad
    range or family, ``SceneUnreachable`` (saying why) when no sub-seed reaches the range.
    """
    cfg = scenario.scene
    fam = get_family(family or cfg.family)
    lo, hi = visible if visible is not None else cfg.visible_fraction
    if not 0.0 < lo <= hi <= 1.0:
        raise InputError(f"visible fraction range must satisfy 0 < lo <= hi <= 1, got {lo}..{hi}")
    search = _Search(scenario, fam, seed, lo, hi, in_view)
    reasons, searched, dropped, subseed = [], 0, 0, 0
    while searched < cfg.max_subseeds and dropped < cfg.max_subseeds:
        comp = fam.compose(scenario, seed, subseed, target)
        never = getattr(fam, "impossible", lambda *_: None)(comp, search.goal < 1.0 - search.tol)
        if never is not None and (target or cfg.target):  # the same target every sub-seed
            raise UnreachableTarget(f"scene seed {seed} ({fam.name}): visible fraction "
                                    f"{lo:.2f}-{hi:.2f} cannot be reached: {never} (choose "
                                    "another target, visible fraction or scene family)")
        found = search.composition(comp, subseed) if never is None else (never, False)
        if isinstance(found, SceneSpec):
            return found
        why, was_dropped = found
        dropped, searched = dropped + was_dropped, searched + (not was_dropped)
        reasons.append(f"sub-seed {subseed}: {why}")
        if never is None:
            # clear the table (in_view) has no target: its visible fraction is an anchor's
            log.warning("scene seed %d (%s, %s %s): sub-seed %d could not reach visible "
                        "fraction %.2f-%.2f: %s", seed, fam.name,
                        "anchor" if in_view else "target", comp.target.name, subseed, lo, hi,
                        why)
        subseed += 1
    raise SceneUnreachable(f"scene seed {seed} ({fam.name}): no composition reached visible "
                           f"fraction {lo:.2f}-{hi:.2f} within {search.tol} after {subseed} "
                           f"sub-seeds ({' | '.join(reasons)})")


class _Search:
    """The search of one seed's compositions for a visible fraction in ``lo..hi``."""

    def __init__(self, scenario: Scenario, fam, seed: int, lo: float, hi: float,
                 in_view: bool) -> None:
        cfg = scenario.scene
        self.scenario, self.fam, self.seed, self.in_view = scenario, fam, seed, in_view
        self.lo, self.hi, self.goal, self.tol = lo, hi, 0.5 * (lo + hi), cfg.tolerance
        self.to_rest = fam.settle_to_rest
        self.rig = scene_rig(scenario, station_step=self.to_rest)
        self.settle_s = cfg.settle_max_seconds if self.to_rest else cfg.settle_seconds

    def composition(self, comp, subseed: int) -> SceneSpec | tuple[str, bool]:
        """The scene of ``comp`` in range, or (why not, whether it was dropped after its
        first settle)."""
        fam, rig, lo, hi, tol = self.fam, self.rig, self.lo, self.hi, self.tol
        tries, bracket = _Tries(), _Bracket()
        d = None if self.goal >= 1.0 - tol or not fam.searchable else bracket.next(self.goal)
        for attempt in range(1, self.scenario.scene.max_attempts + 1):
            look = _Look(rig, comp.target.name, lo - tol - EARLY_MARGIN, hi + tol + EARLY_MARGIN)
            context, settled, moving = rig.settle(
                fam.place(comp, self.scenario, d), self.settle_s, self.to_rest,
                look if self.to_rest and d is not None else None)
            if look.stopped:
                frac, seen, alone, label = look.measured
                moving = []
            else:
                frac, seen, alone, label = rig.visible_fraction(comp.target.name, context)
            failure = _attempt_failure(rig, fam, comp, self.scenario, settled, label, frac,
                                       alone, d, self.in_view, moving)
            log.debug("seed %d sub %d attempt %d d=%s visible=%.3f%s %s", self.seed, subseed,
                      attempt, d, frac, " (stopped early)" if look.stopped else "",
                      failure or "")
            if failure is None and lo - tol <= frac <= hi + tol:
                n_clear = clear_grasps(rig, context, settled, comp.target.name, label)
                contacts = touching(rig, context, comp.target.name, [o.name for o in settled])
                return SceneSpec(
                    seed=self.seed, target=comp.target.name, objects=settled,
                    occluders=fam.occluders(comp, d), visible_fraction=frac,
                    target_pixels=seen, target_pixels_alone=alone, subseed=subseed,
                    attempts=attempt, family=fam.name, graspable=n_clear > 0,
                    clear_grasps=n_clear, touching=contacts)
            covered_end = failure is not None and "free end" in failure
            if (attempt == 1 and fam.fresh_when_far and frac > hi + tol + FAR_MARGIN
                    and not covered_end):
                return (f"the first settle left the target {frac:.2f} visible"
                        f"{f' ({failure})' if failure else ''}: dropped for a new "
                        "composition, likelier to reach the range", True)
            if failure is None:
                tries.fractions.append(frac)
            else:
                tries.fail(failure)
            if d is None or (d < 0.1 and not covered_end and (failure or frac > hi + tol)):
                break  # nothing to search / near the most cover and still too visible
            bracket.update(d, frac, failure, hi)
            if bracket.lo > 0.0 and bracket.f_lo is not None and bracket.f_lo > hi + tol:
                tries.fail(f"the cover reaches the free end while the target is still "
                           f"{bracket.f_lo:.2f} visible")
                break  # more cover hides the free end, less leaves the target too visible
            if bracket.hi - bracket.lo < 0.01:
                break
            d = bracket.next(self.goal)
        return tries.why(lo, hi, tol), False


__all__ = ["FAMILIES", "SceneUnreachable", "generate_scene", "get_family"]
