"""Summary of an evaluation directory: ``summary.json``, a printed table and the plots.

An episode that timed out or crashed is a failed pick. One that raised (status ``error``: a
fault of the run, not of the method) is counted as an error (``errors``) and kept out of the
pick rate and the timings; so is a seed that has no scene (status ``no_scene``: the generator
could not compose it, the same for every method), scored for no method. Detection
success is averaged over the records that report it (failed episodes do not). Records are binned
by the measured ``visible_fraction``, or by the requested ``visible_target`` when the episode did
not measure one. ``episodes_per_min`` is ``60 * workers / mean wall_seconds``: the steady-state
rate of the batch's worker count running that method alone. A directory's records are checked
(``records.record_problem``) and two records of one (method, index) are refused.
Clear-the-table batches (``station.tasks.clear``) get ``station.evaluation.clear_summary``'s
summary, table and plot. ``write_combined_report`` summarises several directories' batches
in one folder.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from core.atomic_io import (
    atomic_folder,
    atomic_write_json,
    refuse_other_kind,
    refuse_overwriting_inputs,
    resolved,
)
from core.errors import InputError
from station.evaluation.config import CONFIG_NAME, EPISODES_NAME, load_config
from station.evaluation.records import (
    STAGES,
    STATUSES,
    UNSCORED,
    duplicate_keys,
    latest_by_key,
    read_records,
)
from station.evaluation.stats import (
    DEFAULT_BIN_EDGES,
    bin_index,
    bin_labels,
    mean,
    rate,
    wilson_interval,
)

SUMMARY_NAME = "summary.json"
UNPICKED = ("error",)  # statuses shown as errors, outside the pick rate (see summarize_method)
COMBINED_NAME = "combined_from.json"  # a combined report: the directories it summarises
_DIGITS = 4


def _round(x: float | None) -> float | None:
    return None if x is None else round(float(x), _DIGITS)


def _ci(successes: int, n: int) -> list[float] | None:
    interval = wilson_interval(successes, n)
    return None if interval is None else [_round(v) for v in interval]


def binning_fraction(record: Mapping[str, Any]) -> float | None:
    """The visible fraction a record is binned by (measured, else requested)."""
    value = record.get("visible_fraction")
    return record.get("visible_target") if value is None else value


def summarize_method(records: Sequence[Mapping[str, Any]], *, workers: int = 1,
                     edges: Sequence[float] = DEFAULT_BIN_EDGES) -> dict[str, Any]:
    """The summary of one method's records (see the module docstring)."""
    every = records
    # an episode that raised (status error) is a fault of the run, not a failed pick: shown
    # as an error, kept out of the pick rate and of the timings (its wall time is no episode's)
    records = [r for r in records if r.get("status") not in (*UNSCORED, *UNPICKED)]
    picked, n = rate(r.get("pick_success") is True for r in records)
    detected, n_detect = rate(r.get("detection_success") for r in records)
    labels = bin_labels(edges)
    bins: dict[int, list[bool]] = {}
    for r in records:
        fraction = binning_fraction(r)
        if fraction is not None:
            bins.setdefault(bin_index(float(fraction), edges), []).append(
                r.get("pick_success") is True)
    by_visible = {}
    for i in sorted(bins):
        k, m = sum(bins[i]), len(bins[i])
        by_visible[labels[i]] = {"n": m, "pick_success": _round(k / m), "ci95": _ci(k, m)}
    wall = mean(r.get("wall_seconds") for r in records)
    stage_names = list(STAGES) + sorted({s for r in records for s in (r.get("stages") or {})}
                                        - set(STAGES))
    stage_means = {s: _round(mean(((r.get("stages") or {}).get(s) or {}).get("wall_s")
                                  for r in records)) for s in stage_names}
    graspable = [r for r in records if r.get("graspable") is True]
    known = sum(r.get("graspable") in (True, False) for r in records)
    picked_g, n_g = rate(r.get("pick_success") is True for r in graspable)
    return {
        "episodes": n,
        "pick_success": _round(picked / n) if n else None,
        "pick_success_ci95": _ci(picked, n),
        # scenes where the oracle has a collision-free top-down grasp at all, and the rate on
        # them (None: the episodes do not say): impossible scenes counted apart, not hidden
        "graspable": n_g if known else None,
        "pick_success_graspable": _round(picked_g / n_g) if n_g else None,
        "detection_success": _round(detected / n_detect) if n_detect else None,
        "by_visible": by_visible,
        "by_object": by_object(records),
        "episodes_per_min": _round(60.0 * workers / wall) if wall else None,
        "mean_stage_wall_s": {s: v for s, v in stage_means.items() if v is not None},
        "occluder_disturbed": _mean_flag(records, "occluder_disturbed"),
        "occluder_lifted": _mean_flag(records, "occluder_lifted"),
        "mean_retries": _round(mean(r.get("retries") for r in records)),
        # retrieval (station.tasks.retrieve): grasps that moved other objects off the target
        "mean_removal_grasps": _round(mean(r.get("removal_grasps") for r in records)),
        "mean_wall_s": _round(wall),
        "mean_sim_s": _round(mean(r.get("sim_seconds") for r in records)),
        "errors": sum(r.get("status") in UNPICKED for r in every),
        "status": {s: sum(r.get("status") == s for r in every) for s in STATUSES},
    }


def by_object(records: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Pick success per target object: ``{target: {n, pick_success, ci95, graspable}}``
    (``graspable``: scenes where the oracle has a collision-free top-down grasp; an object
    no top-down grasp can hold where it rests shows 0 there, never left out)."""
    out = {}
    for target in sorted({str(r["target"]) for r in records if r.get("target")}):
        mine = [r for r in records if r.get("target") == target]
        k, m = sum(r.get("pick_success") is True for r in mine), len(mine)
        out[target] = {"n": m, "pick_success": _round(k / m), "ci95": _ci(k, m),
                       "graspable": sum(r.get("graspable") is True for r in mine)}
    return out


def _mean_flag(records: Iterable[Mapping[str, Any]], name: str) -> float | None:
    k, n = rate(r.get(name) for r in records)
    return _round(k / n) if n else None


def summarize(records: Iterable[Mapping[str, Any]], *, workers: int = 1,
              methods: Sequence[str] = (),
              edges: Sequence[float] = DEFAULT_BIN_EDGES) -> dict[str, Any]:
    """``{"methods": {name: summarize_method(...)}}``, ``methods`` first, then any others."""
    grouped: dict[str, list[Mapping[str, Any]]] = {m: [] for m in methods}
    for record in latest_by_key(records).values():
        grouped.setdefault(record["method"], []).append(record)
    return {"methods": {m: summarize_method(rs, workers=workers, edges=edges)
                        for m, rs in grouped.items() if rs}}


def _fmt(x: float | None, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def format_table(summary: Mapping[str, Any]) -> str:
    """Human-readable tables: one row per method, then success per visible-fraction bin."""
    methods = summary["methods"]
    stages = list(dict.fromkeys(s for m in methods.values() for s in m["mean_stage_wall_s"]))
    head = (f"{'method':<10}{'episodes':>9}{'pick':>7}  {'95% CI':<16}{'detect':>7}"
            f"{'failed':>7}{'ep/min':>8}" + "".join(f"{s + ' s':>11}" for s in stages))
    lines = [head]
    for name, m in methods.items():
        ci = m["pick_success_ci95"]
        ci_text = f"[{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "-"
        failed = m["episodes"] - m["status"]["ok"]  # timed out or crashed: failed picks
        lines.append(f"{name:<10}{m['episodes']:>9}{_fmt(m['pick_success']):>7}  {ci_text:<16}"
                     f"{_fmt(m['detection_success']):>7}{failed:>7}"
                     f"{_fmt(m['episodes_per_min'], '.1f'):>8}"
                     + "".join(f"{_fmt(m['mean_stage_wall_s'].get(s)):>11}" for s in stages))
    for name, m in methods.items():
        if m.get("graspable") is not None:
            lines.append(f"{name}: {m['graspable']} of {m['episodes']} scenes graspable (the "
                         f"oracle has a collision-free top-down grasp); pick success on them "
                         f"{_fmt(m['pick_success_graspable'])}")
    for name, m in methods.items():
        if m.get("mean_removal_grasps") is not None:
            lines.append(f"{name}: {m['mean_removal_grasps']:.2f} removal grasps per episode "
                         f"before the target (retrieval)")
    for name, m in methods.items():
        if m.get("errors"):
            lines.append(f"{name}: {m['errors']} episodes raised an error (status error; "
                         "their reason is in episodes.jsonl): kept out of the pick rate")
    unscored = {name: sum(m["status"].get(s, 0) for s in UNSCORED) for name, m in methods.items()}
    if any(unscored.values()):
        lines.append(f"seeds without a scene (no_scene, scored for no method): "
                     f"{max(unscored.values())}")
    labels = [b for b in bin_labels(DEFAULT_BIN_EDGES)
              if any(b in m["by_visible"] for m in methods.values())]
    labels += sorted({b for m in methods.values() for b in m["by_visible"]} - set(labels))
    lines += ["", "pick success by measured visible fraction: rate (n) [95% CI]",
              f"{'method':<10}" + "".join(f"{b:<24}" for b in labels)]
    for name, m in methods.items():
        cells = []
        for b in labels:
            cell = m["by_visible"].get(b)
            cells.append("-" if cell is None else
                         f"{cell['pick_success']:.2f} ({cell['n']}) "
                         f"[{cell['ci95'][0]:.2f}, {cell['ci95'][1]:.2f}]")
        lines.append(f"{name:<10}" + "".join(f"{c:<24}" for c in cells))
    objects = sorted({t for m in methods.values() for t in m.get("by_object", {})})
    if len(objects) > 1:
        lines += ["", "pick success by target object: rate (n, graspable scenes)",
                  f"{'object':<24}" + "".join(f"{name:<18}" for name in methods)]
        for t in objects:
            cells = [(m.get("by_object") or {}).get(t) for m in methods.values()]
            lines.append(f"{t:<24}" + "".join(
                "-".ljust(18) if c is None else
                f"{c['pick_success']:.2f} ({c['n']}, {c['graspable']})".ljust(18)
                for c in cells))
    return "\n".join(line.rstrip() for line in lines)


def stored_settings(out_dir: str | os.PathLike) -> dict[str, Any]:
    """The ``settings`` of ``DIR/config.json`` ({} without one), checked: ``workers`` and
    ``episodes`` positive integers, ``methods`` a list of names (InputError naming the file)."""
    path = Path(out_dir) / CONFIG_NAME
    if not path.is_file():
        return {}
    settings = load_config(out_dir).get("settings", {})
    for key in ("workers", "episodes"):
        value = settings.get(key, 1)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError(f"{path}: settings.{key} must be a positive integer, got {value!r}")
    methods = settings.get("methods", [])
    if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        raise InputError(f"{path}: settings.methods must be a list of names, got {methods!r}")
    for key in ("episode_fn", "split", "scenes"):
        value = settings.get(key)
        if value is not None and not isinstance(value, str):
            raise InputError(f"{path}: settings.{key} must be a string, got {value!r}")
    return settings


TASKS = (("clear", "station.tasks.clear:"), ("retrieve", "station.tasks.retrieve:"),
         ("single", "station.tasks.single:"))


TASK_NAMES = {"single": "single-target episodes", "retrieve": "retrieve episodes",
              "clear": "clear-the-table rounds"}


def batch_task(records: Sequence[Mapping[str, Any]], settings: Mapping[str, Any],
               where: Path) -> str:
    """The task of a batch (``single``, ``retrieve``, ``clear``): what its ``episode_fn``
    runs, and what its finished records say (``task``; a record without one is ``single``).
    InputError naming ``where`` when the records mix tasks or contradict ``config.json``."""
    fn = settings.get("episode_fn") or ""
    by_config = next((task for task, prefix in TASKS if fn.startswith(prefix)), None)
    by_records = sorted({str(r.get("task") or "single") for r in records
                         if r.get("status") == "ok"})
    if len(by_records) > 1:
        raise InputError(f"{where / EPISODES_NAME} mixes tasks ({', '.join(by_records)})")
    if by_config and by_records and by_records != [by_config]:
        raise InputError(f"{where / CONFIG_NAME} runs {by_config} ({fn}) but "
                         f"{where / EPISODES_NAME} holds {by_records[0]} records: not one batch")
    return by_config or (by_records[0] if by_records else "single")


def in_batch(records: Iterable[Mapping[str, Any]],
             settings: Mapping[str, Any]) -> tuple[list[Mapping[str, Any]], int]:
    """(records of the batch ``settings`` describe, number left out): a batch rerun with
    fewer ``episodes`` or ``methods`` keeps the other records in the log but not in its
    summary. Without settings every record counts."""
    records = list(records)
    if "episodes" not in settings or "methods" not in settings:
        return records, 0
    methods, episodes = set(settings["methods"]), settings["episodes"]
    kept = [r for r in records if r.get("method") in methods and int(r["index"]) < episodes]
    return kept, len(latest_by_key(records)) - len(latest_by_key(kept))


def _batch(out: Path) -> tuple[list[Mapping[str, Any]], int, dict[str, Any]]:
    """(the batch's records of evaluation directory ``out``, how many are left out, its
    settings); InputError when it is none or holds no finished episode."""
    path = out / EPISODES_NAME
    if not path.is_file():
        raise InputError(f"{path} not found: not an evaluation directory")
    settings = stored_settings(out)
    every = read_records(path)
    dups = duplicate_keys(every)
    if dups:
        keys = ", ".join(f"({m}, {i})" for m, i in dups[:5])
        raise InputError(f"{path} holds {len(dups)} episode(s) twice: (method, index) {keys}"
                         f"{' ...' if len(dups) > 5 else ''}; two runs wrote into one folder "
                         "(keep one line per episode, or rerun into a new --out)")
    records, left_out = in_batch(every, settings)
    if not records:
        raise InputError(f"{path} holds no finished episodes")
    batch_task(records, settings, out)
    return records, left_out, settings


def write_report(out_dir: str | os.PathLike, *, plots: bool = True,
                 echo: bool = True) -> dict[str, Any]:
    """Read ``DIR/episodes.jsonl``, write ``summary.json`` (and plots), print the table.

    Only the episodes of the batch in ``config.json`` are summarised (``in_batch``)."""
    out = Path(out_dir)
    records, left_out, settings = _batch(out)
    note = (f"({left_out} episodes in {out / EPISODES_NAME} lie outside this batch's "
            f"--episodes/--methods ({CONFIG_NAME}) and are not summarised; they are reused if "
            "it grows again)") if left_out else ""
    return _write(out, records, settings, plots, echo, note)


def write_combined_report(dirs: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *,
                          plots: bool = True, echo: bool = True,
                          mixed_splits: bool = False) -> dict[str, Any]:
    """One summary of several evaluation directories' batches (the same methods on ``pile``
    and ``packed`` scenes, an ``oracle`` run apart, ...) in ``out_dir``: ``summary.json``, the
    plots and ``COMBINED_NAME`` (the directories, in order). Each directory's episodes are
    renumbered after the previous ones', so a method run in two of them counts both batches;
    ``episodes_per_min`` uses the first directory's worker count. ``out_dir`` is new, empty
    or an earlier combined report's (never an evaluation directory: its summary would be
    overwritten). InputError when a directory is none, or clear-the-table rounds are mixed
    with single-target episodes. A directory given twice (or through a symlink) is refused,
    so are batches of different tasks (single, retrieve, clear), and batches of the test and
    the dev split unless ``mixed_splits``. Everything is read and checked before anything is
    written; the files are made in a staging folder swapped in at the end."""
    out = Path(out_dir)
    seen: dict[Path, str] = {}
    for d in dirs:
        real = resolved(d, "DIR")
        if real in seen:
            how = f" (as {seen[real]}, through a symlink)" if str(d) != seen[real] else ""
            raise InputError(f"DIR {d} is given twice{how}: each batch counts once")
        seen[real] = str(d)
    refuse_overwriting_inputs([("--out", out)], [], [("DIR", d) for d in dirs])
    if (out / EPISODES_NAME).exists():
        raise InputError(f"{out} holds {EPISODES_NAME}: combine into a folder of its own "
                         "(--out), not into an evaluation directory")
    if out.is_dir() and any(out.iterdir()) and not (out / COMBINED_NAME).is_file():
        raise InputError(f"{out} holds other files: combine into a new folder or one a "
                         "combined report wrote")
    refuse_other_kind(out, "--out", "a combined report")
    records: list[Mapping[str, Any]] = []
    methods: list[str] = []
    tasks: dict[str, list[str]] = {}
    splits: dict[str, list[str]] = {}
    first, offset = None, 0
    for d in dirs:
        batch, _, settings = _batch(Path(d))
        tasks.setdefault(batch_task(batch, settings, Path(d)), []).append(str(d))
        splits.setdefault(str(settings.get("split") or "unknown"), []).append(str(d))
        first = settings if first is None else first
        methods += [m for m in settings.get("methods", ()) if m not in methods]
        records += [{**r, "index": offset + int(r["index"])} for r in batch]
        offset += 1 + max(int(r["index"]) for r in batch)
    if len(tasks) > 1:
        raise InputError("cannot combine batches of different tasks: " + "; ".join(
            f"{TASK_NAMES[task]}: {', '.join(ds)}" for task, ds in tasks.items()))
    if len(splits) > 1 and not mixed_splits:
        raise InputError("cannot combine batches of different seed splits (tuning seeds "
                         "would pass for held-out ones): " + "; ".join(
                             f"{split}: {', '.join(ds)}" for split, ds in splits.items())
                         + "; pass --mixed-splits to combine them anyway")
    settings = {**first, "methods": methods}
    if len(splits) > 1:
        settings["split"] = "mixed"
    with atomic_folder(out) as staging:
        summary = _write(staging, records, settings, plots, False, "")
        atomic_write_json(staging / COMBINED_NAME, {"sources": [str(d) for d in dirs],
                                                    "splits": sorted(splits)}, indent=2)
    if echo:
        _echo(summary, records, settings, "")
    return summary


def _write(out: Path, records: list[Mapping[str, Any]], settings: Mapping[str, Any],
           plots: bool, echo: bool, note: str) -> dict[str, Any]:
    """Summarise ``records`` into ``out``: ``summary.json``, the plots, the printed table."""
    from station.evaluation import clear_summary

    clear = clear_summary.is_clear(records, settings.get("episode_fn"))
    if clear:
        summary = clear_summary.summarize_clear(records, settings.get("methods", ()))
    else:
        summary = summarize(records, workers=int(settings.get("workers", 1)),
                            methods=settings.get("methods", ()))
    atomic_write_json(out / SUMMARY_NAME, summary, indent=2)
    if plots and clear:
        clear_summary.plot_clear(summary, out / clear_summary.CLEAR_PLOT)
    elif plots:
        from station.evaluation.plots import write_plots

        write_plots(summary, out)
    if echo:
        _echo(summary, records, settings, note)
    return summary


def _echo(summary: Mapping[str, Any], records: Sequence[Mapping[str, Any]],
          settings: Mapping[str, Any], note: str) -> None:
    from station.evaluation import clear_summary

    clear = clear_summary.is_clear(records, settings.get("episode_fn"))
    table = clear_summary.format_clear_table if clear else format_table
    print(table(summary), file=sys.stdout)
    if note:
        print(note)
