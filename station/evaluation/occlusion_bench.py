"""The image-level occlusion benchmark (``occgrasp bench occlusion``).

For each visible fraction, N scenes of a scene family (default ``lean``) from the seeds of a
split (``test``: ``1_000_000, 1_000_001, ...``, held out; ``dev``: ``0, 1, ...``, the seeds
the parameters were tuned on; ``station.evaluation.seeds``) are cached
(``station.scenes.bench_scenes``); the targets are the library's objects that are not look-alikes
(or the scenario's ``targets``: ``--targets``), in turn,
and a seed whose scene cannot be generated is replaced by the next one after the
range. Every method scores each scene: each matcher of ``perception.matching.MATCHERS``
(``sift``, ``paper``, ``ours``, ``xfeat``, ...: template matching + transfer,
``perception.detection``) and ``network`` (the grasp network on the whole scene).
Per level and method: Cornell success of the best grasp and of the top 3 against the visible
ground truth (scenes without any visible ground-truth grasp are not scored), median
homography corner error of the template outline against the true homography (from the known
template and scene poses), mean matched / inlier counts, the fraction of scenes with a
homography, and the mean time per scene (the scene's feature extraction included: SIFT's
for sift/paper/ours, XFeat's for xfeat; each kind is extracted once per scene). Each level
also reports how many scenes the oracle could not grasp collision-free (``ungraspable``,
counted, still scored) and the mean scene generation time.
"""

from __future__ import annotations

import logging
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from core.atomic_io import atomic_output, atomic_write_json, output_folder
from perception.detection import detect_candidates
from perception.features import SceneFeatureCache
from perception.matching import MATCHERS as MATCHER_CLASSES
from perception.matching import corner_error, make_matcher
from perception.metric import is_correct, topk_correct
from perception.templates import Template, TemplateLibrary
from station.scenes.bench_scenes import BenchScene, get_scene

log = logging.getLogger(__name__)
LEVELS = (1.0, 0.8, 0.6, 0.5, 0.4, 0.3)
MATCHERS = tuple(MATCHER_CLASSES)  # every matcher is a method
METHODS = (*MATCHERS, "network")
MAX_EXTRA_SEEDS = 20  # seeds beyond N tried when some scenes cannot be generated
LEVEL_PROBE_SEEDS = 5  # a level whose first seeds all have no scene is skipped (unreachable)


def _top_face(template: Template) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X_WO of the template render, plane normal n_O and point p_O of the object's top face
    in the object frame): the face whose normal points most nearly up in the render."""
    from station.sim.catalog import get_object

    X_WO = np.asarray(template.meta["X_WO"], float)
    ext = get_object(template.name).extents()
    up_O = X_WO[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    i = int(np.argmax(np.abs(up_O)))
    n_O = np.zeros(3)
    n_O[i] = math.copysign(1.0, up_O[i])
    return X_WO, n_O, 0.5 * ext[i] * n_O


def true_homography(template: Template, X_WO_scene: np.ndarray, K: np.ndarray,
                    X_WC: np.ndarray) -> np.ndarray | None:
    """Template pixels -> scene pixels through the object's top face (a plane): template ray
    -> top face at the render pose -> object frame -> scene pose -> scene camera.
    None for templates without station render poses (``meta``)."""
    from perception.labeler import project

    if not {"X_WO", "X_WC"} <= set(template.meta) or template.K is None:
        return None
    X_WO_t, n_O, p_O = _top_face(template)
    X_WC_t = np.asarray(template.meta["X_WC"], float)
    h, w = template.image.shape[:2]
    uv = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [w / 2, h / 2]], float)
    rays = X_WC_t[:3, :3] @ (np.linalg.inv(template.K) @ np.c_[uv, np.ones(5)].T)
    n_W, p_W = X_WO_t[:3, :3] @ n_O, X_WO_t[:3, :3] @ p_O + X_WO_t[:3, 3]
    s = (n_W @ (p_W - X_WC_t[:3, 3])) / (n_W @ rays)
    P_W = X_WC_t[:3, 3] + (rays * s).T
    P_O = (P_W - X_WO_t[:3, 3]) @ X_WO_t[:3, :3]
    P_S = P_O @ np.asarray(X_WO_scene)[:3, :3].T + np.asarray(X_WO_scene)[:3, 3]
    M, _ = cv2.findHomography(uv, project(P_S, K, X_WC), 0)
    return None if M is None else M / M[2, 2]


def bench_templates(lib: TemplateLibrary, target: str, n: int) -> list[Template]:
    """The target's template first, then ``n - 1`` other library templates (by name)."""
    others = [t for t in lib.names() if t != target][: max(0, n - 1)]
    return [lib.get(target)] + [lib.get(t) for t in others]


def score_matcher(scene: BenchScene, templates: Sequence[Template], matcher,
                  extract_s: float, scene_features) -> dict:
    """One scene, one matcher: success, top-3, corner error, counts, time (ms: its scene
    feature extraction, ``extract_s``, included)."""
    t0 = time.perf_counter()
    dets = [detect_candidates(t, scene.color, scene.depth, scene.K, scene.X_WC, matcher,
                              scene_features) for t in templates]
    elapsed = extract_s + time.perf_counter() - t0
    det, diag = dets[0], dets[0].diagnostics or {}
    grasps = [c.image_grasp for c in det.candidates]
    M = diag.get("homography")
    view = templates[0].all_views[int(diag.get("view") or 0)]
    M_true = true_homography(view, scene.target_pose(), scene.K, scene.X_WC)
    err = (corner_error(np.asarray(M), M_true, view.image.shape)
           if M is not None and M_true is not None else None)
    return {"success": bool(grasps) and is_correct(grasps[0], scene.ground_truth),
            "top3": topk_correct(grasps, scene.ground_truth, 3), "corner_err_px": err,
            "found": M is not None, "matches": int(diag.get("matches", 0)),
            "inliers": int(diag.get("inliers", 0)), "time_ms": 1e3 * elapsed,
            "view": diag.get("view"), "reason": det.reason}


def score_network(scene: BenchScene, net) -> dict:
    """The grasp network on the whole scene, its best grasps scored like the matchers'."""
    t0 = time.perf_counter()
    grasps = net.predict(scene.color, scene.depth)
    elapsed = time.perf_counter() - t0
    return {"success": bool(grasps) and is_correct(grasps[0], scene.ground_truth),
            "top3": topk_correct(grasps, scene.ground_truth, 3), "corner_err_px": None,
            "found": None, "matches": None, "inliers": None, "time_ms": 1e3 * elapsed,
            "reason": None if grasps else "no_grasp"}


def score_scene(scene: BenchScene, lib: TemplateLibrary, methods: Sequence[str],
                n_templates: int, net=None, matchers: dict | None = None) -> dict[str, dict]:
    """Every method on one scene (one shared scene extraction per feature kind for the
    matchers; ``matchers``: built ones by name, else each is made here)."""
    scene_fs = SceneFeatureCache(scene.color)
    templates = bench_templates(lib, scene.target, n_templates)
    out = {}
    for name in methods:
        if name in MATCHERS:
            m = (matchers or {}).get(name) or make_matcher(name)
            fs = scene_fs.get(m)
            out[name] = score_matcher(scene, templates, m, scene_fs.seconds(m), fs)
    if "network" in methods and net is not None:
        out["network"] = score_network(scene, net)
    return out


def _mean(values) -> float | None:
    v = [float(x) for x in values if x is not None]
    return float(np.mean(v)) if v else None


def aggregate(rows: list[dict]) -> dict:
    """Per-level summary of one method's per-scene rows (``rows[i]["gt"]``: scored?)."""
    scored = [r for r in rows if r["gt"]]
    errs = [r["corner_err_px"] for r in rows
            if r["corner_err_px"] is not None and math.isfinite(r["corner_err_px"])]
    return {"success": _mean(r["success"] for r in scored),
            "top3": _mean(r["top3"] for r in scored),
            "corner_err_px": float(np.median(errs)) if errs else None,
            "time_ms": _mean(r["time_ms"] for r in rows),
            "matches": _mean(r["matches"] for r in rows),
            "inliers": _mean(r["inliers"] for r in rows),
            "found": _mean(r["found"] for r in rows),
            "scored": len(scored), "scenes": len(rows),
            "ungraspable": sum(1 for r in rows if r.get("graspable") is False)}


def warm_matchers(lib: TemplateLibrary, methods: Sequence[str]) -> dict:
    """The matchers among ``methods``, built once, with every library view's features of
    their kinds made (XFeat's are computed once and cached in the library, like the stored
    SIFT), so a scene's time is its own work."""
    matchers = {m: make_matcher(m) for m in methods if m in MATCHERS}
    for m in matchers.values():
        for name in lib.names():
            for view in lib.get(name).all_views:
                view.features_for(m)
    return matchers


def load_network(weights: str | Path | None):
    """The grasp network, or None (with the note why) when its weights file is missing."""
    if weights is None or not Path(weights).is_file():
        return None, f"network skipped: no weights file at {weights}"
    from perception.network import GraspNet

    return GraspNet.load_weights(weights), None


def run_occlusion_bench(out_dir: str | Path, scenes: int = 30,
                        levels: Sequence[float] = LEVELS, methods: Sequence[str] = METHODS,
                        n_templates: int = 1, library: str | Path | None = None,
                        weights: str | Path | None = None, scenario=None,
                        progress: bool = True, cache: str | Path | None = None,
                        split: str = "test", family: str = "lean",
                        cached_only: bool = False, workers: int = 1) -> dict:
    """Run the benchmark; writes ``occlusion.json``, ``occlusion.png`` and
    ``occlusion_details.json`` (per-scene rows, notes) under ``out_dir``; returns the JSON.
    Scenes are cached under ``cache`` (default ``out_dir/scenes``); ``cached_only`` scores
    only the scenes already there (a missing one is skipped and noted). With ``workers`` > 1
    each level's uncached scenes are first generated in that many processes
    (``station.scenes.prefetch``; the same scenes as a serial run)."""
    from tqdm import tqdm

    from station.evaluation.seeds import check_split, split_seed
    from station.scenes import get_family
    from station.sim.catalog import base_objects
    from station.sim.object_sets import scenario_objects
    from station.sim.paths import DEFAULT_LIBRARY, DEFAULT_WEIGHTS
    from station.sim.scenario import load_scenario

    out = output_folder(out_dir, "--out")
    cache = Path(cache) if cache is not None else out / "scenes"
    scenario = scenario or load_scenario()
    lib = TemplateLibrary.load(library or DEFAULT_LIBRARY)
    check_split(split)
    get_family(family)
    pool = base_objects(list(scenario_objects(scenario).names))
    if scenario.scene.targets:  # --targets: those, in turn
        pool = [n for n in pool if n in scenario.scene.targets]
    names = [n for n in lib.names() if n in pool] or lib.names()
    notes = [f"{n_templates} template(s) matched per scene; library {lib.root}; "
             f"split {split}, family {family}"]
    matchers = warm_matchers(lib, methods)  # MissingExtraError before any scene is made
    net = None
    if "network" in methods:
        net, note = load_network(weights or DEFAULT_WEIGHTS)
        if note:
            notes.append(note)
            log.warning(note)
    rows: dict[str, dict[str, list]] = {m: {} for m in methods if m != "network" or net}
    details: list[dict] = []
    report: dict = {}
    bar = tqdm(total=scenes * len(levels), desc="occlusion", unit="scene",
               disable=not progress)
    if workers > 1 and not cached_only:
        _prefetch(scenario, cache, levels, scenes, names, family, split, workers, progress,
                  notes)
    for level in levels:
        key = str(float(level))
        done, index = 0, -1
        while done < scenes and index < scenes + MAX_EXTRA_SEEDS:
            index += 1
            seed = split_seed(split, index)
            scene = get_scene(scenario, cache, level, seed, names[index % len(names)],
                              family=family, generate=not cached_only)
            if scene is None:
                notes.append(f"level {key} seed {seed}: " + (
                    "not in the cache (--cached-only)" if cached_only else
                    "no scene could be generated; the next seed after the range replaces it"))
                if done == 0 and index + 1 >= LEVEL_PROBE_SEEDS and not cached_only:
                    skip = (f"level {key} skipped: none of its first {index + 1} seeds has a "
                            f"scene (family {family} may not reach a visible fraction of "
                            f"{key}; see the notes)")
                    notes.append(skip)
                    bar.write(skip, file=sys.stderr)
                    break
                continue
            done += 1
            bar.update(1)
            result = score_scene(scene, lib, list(rows), n_templates, net, matchers)
            for m, r in result.items():
                r["gt"] = bool(scene.ground_truth)
                r["graspable"] = scene.spec.graspable
                rows[m].setdefault(key, []).append(r)
            details.append({"level": key, "seed": seed, "scene_seed": scene.spec.seed,
                            "target": scene.target, "visible": scene.spec.visible_fraction,
                            "ground_truth": len(scene.ground_truth),
                            "graspable": scene.spec.graspable,
                            "generation_s": scene.generation_s, "methods": result})
            bar.set_postfix_str(_postfix(rows, key))
        report = _write_report(out, rows, details, notes, n_templates, scenes, split, family,
                               levels)  # after every level: a stopped run keeps its levels
    bar.close()
    return report


def _prefetch(scenario, cache: Path, levels: Sequence[float], scenes: int, names: list[str],
              family: str, split: str, workers: int, progress: bool, notes: list) -> None:
    """Generate every level's first ``scenes`` seeds in one pool of ``workers`` processes;
    notes the wall time per generated scene (the throughput, worker start-up included; each
    scene's own time is its ``generation_s``)."""
    from station.evaluation.seeds import split_seed
    from station.scenes.prefetch import prefetch_scenes

    jobs = [(float(level), split_seed(split, i), names[i % len(names)])
            for level in levels for i in range(scenes)]
    start = time.perf_counter()
    made = prefetch_scenes(scenario, cache, jobs, family, workers, progress)
    if made:
        wall = time.perf_counter() - start
        notes.append(f"{made} scenes generated by {workers} workers in {wall:.1f} s wall "
                     f"({wall / made:.2f} s per scene)")


def _write_report(out: Path, rows: dict, details: list, notes: list, n_templates: int,
                  scenes: int, split: str, family: str, levels: Sequence[float]) -> dict:
    """Write ``occlusion.json``, ``occlusion_details.json`` and the plot; returns the report."""
    keys = [str(float(level)) for level in levels]
    report = {"methods": {m: {k: aggregate(v) for k, v in per.items()}
                          for m, per in rows.items()}, "scenes_per_level": scenes,
              "split": split, "family": family,
              "command": shlex.join(["occgrasp", *sys.argv[1:]]),
              "generation_s": {k: _mean(d["generation_s"] for d in details if d["level"] == k)
                               for k in keys}}
    atomic_write_json(out / "occlusion.json", report)
    atomic_write_json(out / "occlusion_details.json",
                      {"notes": notes, "templates": n_templates, "scenes": details},
                      default=float)
    plot_success(report, out / "occlusion.png")
    return report


def _postfix(rows: dict, key: str) -> str:
    parts = []
    for m, per in rows.items():
        s = aggregate(per.get(key, []))["success"]
        parts.append(f"{m} {s:.2f}" if s is not None else f"{m} -")
    return " ".join(parts)


def plot_success(report: dict, path: Path) -> None:
    """Success vs visible fraction, one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for m, per in report["methods"].items():
        pts = sorted((float(k), v["success"]) for k, v in per.items()
                     if v["success"] is not None)
        if pts:
            ax.plot(*zip(*pts, strict=True), marker="o", label=m)
    ax.set_xlabel("visible fraction of the target")
    ax.set_ylabel("grasp success (Cornell, best grasp)")
    ax.set_ylim(0, 1.02)
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no level scored (all skipped): no legend
        ax.legend()
    ax.set_title(f"Occlusion benchmark ({report['scenes_per_level']} scenes per level, "
                 f"{report.get('split', 'dev')} seeds, {report.get('family', 'lean')})")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def format_table(report: dict) -> str:
    """A plain-text table: success / top-3 / corner error / time per level and method."""
    lines = [f"{'method':8s} {'level':>5s} {'succ':>5s} {'top3':>5s} {'err px':>7s} "
             f"{'inl':>6s} {'ms':>7s} {'n':>3s}"]

    def f(v, fmt):
        return format(v, fmt) if v is not None else "-".rjust(int(fmt.split(".")[0]))

    for m, per in report["methods"].items():
        for k, v in per.items():
            lines.append(f"{m:8s} {k:>5s} {f(v['success'], '5.2f')} {f(v['top3'], '5.2f')} "
                         f"{f(v['corner_err_px'], '7.1f')} {f(v['inliers'], '6.1f')} "
                         f"{f(v['time_ms'], '7.1f')} {v['scored']:3d}")
    first = next(iter(report["methods"].values()), {})
    lines.append(f"split {report.get('split', '?')}, family {report.get('family', '?')}; "
                 "ungraspable (oracle, no collision-free grasp) / scene generation s per level: "
                 + ", ".join(f"{k} {v.get('ungraspable', 0)}/{f(gen, '4.1f').strip()}"
                             for k, v in first.items()
                             for gen in [report.get("generation_s", {}).get(k)]))
    return "\n".join(lines)
