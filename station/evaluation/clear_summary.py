"""Summary and plots of clear-the-table rounds (records with ``task: "clear"``).

Per method and per scene family (VGN / GIGA clutter-removal metrics):

* ``grasp_success_rate``: successful attempts / executed grasps, over all rounds (an
  attempt whose plan failed executes no grasp: ``skipped``; an attempt that retried a
  missed grasp executed several: its ``grasps``; records without it count one);
* ``percent_cleared``: 100 x objects in the bin at the end / objects, over all rounds;
* ``percent_cleared_graspable``: the same without the objects a round left on the table in
  a pose no top-down grasp can hold (its record's ``ungraspable``);
  ``by_object``: per object, the rounds it was in, how often it ended in the bin and how
  often it was ``ungraspable``: nothing is dropped silently;
* ``picks_per_min``: 60 x successful picks / wall seconds of the rounds (one worker's rate);
* ``mean_round_wall_s`` and ``mean_round_cpu_s`` (the round's process CPU time: its wall
  time on an idle machine);
* ``rounds``, ``attempts`` (executed), ``grasps``, ``picks``, ``rounds_cleared`` (table
  clear), ``failed`` (rounds that raised, timed out or crashed: they count as rounds with
  nothing cleared, of as many objects as the method's largest round);
* ``pushes``: singulating pushes made (``planning.push_planner``), all attempts;
* ``ends``: how the rounds ended, counted by kind (``END_KINDS``: the table clear, failed
  grasps in a row, every object left refused by the planner, nothing detected, ...).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from station.evaluation.records import latest_by_key
from station.evaluation.stats import wilson_interval

CLEAR_PLOT = "clear_vs_family.png"
_DIGITS = 4
# (kind, how its end reason starts or what it holds), first match wins
END_KINDS = (("table clear", "table clear"), ("failed grasps in a row", "consecutive failed"),
             ("grasps refused", "nothing left to try"), ("nothing detected", "nothing detected"),
             ("attempt limit", "attempt limit"), ("diverged", "simulation diverged"))


def end_kind(record: Mapping[str, Any]) -> str:
    """The kind of end of one round (``END_KINDS``; ``failed`` for a round that raised,
    timed out or crashed, ``other`` for an end reason of no known kind)."""
    if record.get("status") not in (None, "ok"):
        return "failed"
    if record.get("end_kind"):  # typed (station.tasks.clear.RoundEnd); older records: text
        return str(record["end_kind"])
    reason = str(record.get("end_reason") or "")
    return next((kind for kind, text in END_KINDS if text in reason), "other")


def is_clear(records: Iterable[Mapping[str, Any]], episode_fn: str | None = None) -> bool:
    """Whether the records are clear-the-table rounds: the batch's ``episode_fn`` is one of
    ``station.tasks.clear``, or a record says so."""
    return (episode_fn or "").startswith("station.tasks.clear:") or any(
        r.get("task") == "clear" for r in records)


def _family(record: Mapping[str, Any]) -> str:
    return str(record.get("family") or "?")


def summarize_rounds(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The metrics above over ``records`` (rounds of one method)."""
    tried = [a for r in records for a in (r.get("attempts") or [])]
    attempts = [a for a in tried if a.get("executed", True)]
    picks = sum(bool(a.get("success")) for a in attempts)
    grasps = sum(int(a.get("grasps", 1)) for a in attempts)
    usual = max((int(r.get("n_objects") or 0) for r in records), default=0)  # failed rounds
    objects = sum(int(r.get("n_objects") or usual) for r in records)
    binned = sum(len(r.get("in_bin") or []) for r in records)
    wall = sum(float(r.get("wall_seconds") or 0.0) for r in records)
    ci = wilson_interval(picks, grasps)
    by_object = _by_object(records)
    judged = [r for r in records if r.get("ungraspable") is not None]
    graspable = sum(len(r.get("objects") or []) - len(r["ungraspable"]) for r in judged)
    binned_graspable = sum(len(set(r.get("in_bin") or []) - set(r["ungraspable"]))
                           for r in judged)
    return {
        "rounds": len(records), "attempts": len(attempts), "grasps": grasps, "picks": picks,
        "skipped": len(tried) - len(attempts),
        "pushes": sum(len(a.get("pushes") or []) for a in tried),
        "grasp_success_rate": round(picks / grasps, _DIGITS) if grasps else None,
        "grasp_success_ci95": None if ci is None else [round(v, _DIGITS) for v in ci],
        "percent_cleared": round(100.0 * binned / objects, 2) if objects else None,
        "percent_cleared_graspable": round(100.0 * binned_graspable / graspable, 2)
        if graspable and len(judged) == len(records) else None,
        "ungraspable": sum(len(r["ungraspable"]) for r in judged) if judged else None,
        "rounds_cleared": sum(r.get("table_clear") is True for r in records),
        "picks_per_min": round(60.0 * picks / wall, 3) if wall > 0 else None,
        "mean_round_wall_s": round(wall / len(records), 2) if records else None,
        "mean_round_cpu_s": _mean(r.get("cpu_seconds") for r in records),
        "failed": sum(r.get("status") not in (None, "ok") for r in records),
        "ends": dict(Counter(end_kind(r) for r in records).most_common()),
        "by_object": by_object,
    }


def _by_object(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    """``{object: {rounds, in_bin, ungraspable}}`` over the rounds that name their objects."""
    out: dict[str, dict[str, int]] = {}
    for r in records:
        for name in r.get("objects") or []:
            row = out.setdefault(name, {"rounds": 0, "in_bin": 0, "ungraspable": 0})
            row["rounds"] += 1
            row["in_bin"] += name in (r.get("in_bin") or [])
            row["ungraspable"] += name in (r.get("ungraspable") or [])
    return dict(sorted(out.items()))


def summarize_clear(records: Iterable[Mapping[str, Any]],
                    methods: Sequence[str] = ()) -> dict[str, Any]:
    """``{"task": "clear", "methods": {name: {**metrics, "by_family": {family: metrics}}}}``,
    ``methods`` first. A failed round (no ``family``) is counted under its method only."""
    grouped: dict[str, list[Mapping[str, Any]]] = {m: [] for m in methods}
    for record in latest_by_key(records).values():
        grouped.setdefault(record["method"], []).append(record)
    out: dict[str, Any] = {}
    for method, rounds in grouped.items():
        if not rounds:
            continue
        families = sorted({_family(r) for r in rounds if r.get("family")})
        out[method] = {**summarize_rounds(rounds), "by_family": {
            f: summarize_rounds([r for r in rounds if _family(r) == f]) for f in families}}
    return {"task": "clear", "methods": out}


def _mean(values: Iterable[float | None]) -> float | None:
    known = [float(v) for v in values if v is not None]
    return round(sum(known) / len(known), 2) if known else None


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def format_clear_table(summary: Mapping[str, Any]) -> str:
    """One row per method and family: rounds, grasps, success rate, cleared, picks/min."""
    head = (f"{'method':<10}{'family':<9}{'rounds':>7}{'grasps':>9}{'grasp SR':>9}"
            f"{'cleared %':>10}{'cleared':>8}{'picks/min':>10}{'round s':>9}{'cpu s':>7}"
            f"{'failed':>7}")
    lines = ["clear the table", head]
    for name, m in summary["methods"].items():
        for family, row in [("all", m), *m["by_family"].items()]:
            lines.append(f"{name:<10}{family:<9}{row['rounds']:>7}{row['grasps']:>9}"
                         f"{_fmt(row['grasp_success_rate'], '.3f'):>9}"
                         f"{_fmt(row['percent_cleared'], '.1f'):>10}"
                         f"{row['rounds_cleared']:>8}{_fmt(row['picks_per_min'], '.2f'):>10}"
                         f"{_fmt(row['mean_round_wall_s'], '.1f'):>9}"
                         f"{_fmt(row['mean_round_cpu_s'], '.1f'):>7}{row['failed']:>7}")
    for name, m in summary["methods"].items():
        ends = ", ".join(f"{n} {kind}" for kind, n in (m.get("ends") or {}).items())
        lines.append(f"{name} rounds ended: {ends or '-'}")
        if m.get("ungraspable"):
            lines.append(f"{name}: {ungraspable_line(m)}")
    return "\n".join(lines)


def ungraspable_line(m: Mapping[str, Any]) -> str:
    """``P % of the graspable objects cleared; ungraspable at rest: NAME k/n, ...``."""
    names = ", ".join(f"{name} {row['ungraspable']}/{row['rounds']}"
                      for name, row in m["by_object"].items() if row["ungraspable"])
    return (f"{_fmt(m.get('percent_cleared_graspable'), '.1f')} % of the graspable objects "
            f"cleared; ungraspable at rest (rounds): {names}")


def plot_clear(summary: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Grasp success rate and percent cleared per scene family, one bar per method."""
    from station.evaluation.plots import _figure, save_plot

    methods = summary["methods"]
    families = sorted({f for m in methods.values() for f in m["by_family"]})
    figure = _figure(9.0, 3.8)
    width = 0.8 / max(1, len(methods))
    panels = (("grasp_success_rate", 100.0, "grasp success rate (%)"),
              ("percent_cleared", 1.0, "percent cleared (%)"))
    for k, (key, scale, title) in enumerate(panels):
        axes = figure.add_subplot(1, 2, k + 1)
        for i, (name, m) in enumerate(methods.items()):
            xs = [j + (i - (len(methods) - 1) / 2) * width for j in range(len(families))]
            ys = [scale * ((m["by_family"].get(f) or {}).get(key) or 0.0) for f in families]
            axes.bar(xs, ys, width=width, label=name)
        axes.set_xticks(range(len(families)), families)
        axes.set_xlabel("scene family")
        axes.set_ylim(0.0, 120.0)
        axes.set_title(title)
        axes.grid(True, axis="y", alpha=0.3)
        if methods and k == 0:
            axes.legend(loc="upper center", ncol=len(methods), fontsize="small")
    figure.tight_layout()
    return save_plot(figure, path)
