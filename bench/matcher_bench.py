"""Real-photo matcher check: the Oxford boat pairs 1->2 .. 1->6 against their ground truth.

``python -m bench.matcher_bench [--scale S] [--repeats N] [--out FILE]`` matches img1 (the
template, its features computed once with ``extract_template`` as a template library would:
xfeat's turned copies) to each img{k} with every matcher of ``perception.matching.MATCHERS``
(``sift``, ``paper``, ``ours``, and ``xfeat``, ``xfeat+lg`` when the ``learned`` extra is
installed), and prints the mean corner error (px, at the images' full 850x680 size unless
``--scale``) of each estimated homography, plus the time per scene on one thread
(``torch.set_num_threads(1)``, ``cv2.setNumThreads(1)``): scene feature extraction + matching,
best of ``--repeats``, and its ratio to ``sift`` measured in the same run. A failed match
counts as no corner error (``null`` in the JSON, ``-`` in the table). Writes FILE (default
``out/bench/matcher.json``) atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_json, check_output_file
from core.errors import InputError
from perception.matching import MATCHERS

BOAT = Path(__file__).resolve().parents[2] / "shared" / "data" / "homography" / "boat"
METHODS = tuple(MATCHERS)
PAIRS = (2, 3, 4, 5, 6)


def _single_thread() -> None:
    import cv2

    cv2.setNumThreads(1)
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


def _image(k: int, scale: float) -> np.ndarray:
    import cv2

    path = BOAT / f"img{k}.pgm"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"cannot read the boat image {path} (see shared/data/SOURCES.md)")
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return img


def run(scale: float = 1.0, repeats: int = 3, methods=METHODS, pairs=PAIRS) -> dict:
    """{"methods": {name: {corner_error_px, inliers, extract_ms, match_ms, total_ms,
    total_over_sift, match_over_sift}}, "skipped": {name: why}, settings...}."""
    from perception.matching import MissingExtraError, corner_error, make_matcher

    _single_thread()
    S = np.diag([scale, scale, 1.0])
    template = _image(1, scale)
    scenes = {k: _image(k, scale) for k in pairs}
    truth = {k: S @ np.loadtxt(BOAT / f"H1to{k}p") @ np.linalg.inv(S) for k in pairs}
    report: dict = {"data": "Oxford boat (shared/data/homography/boat)", "scale": scale,
                    "image_size": [int(template.shape[1]), int(template.shape[0])],
                    "repeats": repeats, "threads": 1, "methods": {}, "skipped": {}}
    for name in methods:
        try:
            matcher = make_matcher(name)
        except MissingExtraError as err:
            report["skipped"][name] = str(err)
            continue
        ft = matcher.extract_template(template)  # xfeat: its turned copies
        matcher.match(ft, matcher.extract(scenes[pairs[0]]))  # warm-up (lazy model loads)
        row: dict = {"template_features": len(ft), "corner_error_px": {}, "inliers": {},
                     "extract_ms": {}, "match_ms": {}}
        for k in pairs:
            best_e = best_m = float("inf")
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                fs = matcher.extract(scenes[k])
                t1 = time.perf_counter()
                result = matcher.match(ft, fs)
                t2 = time.perf_counter()
                best_e, best_m = min(best_e, t1 - t0), min(best_m, t2 - t1)
            err = corner_error(result.M, truth[k], template.shape)
            key = f"1to{k}"
            row["corner_error_px"][key] = None if not np.isfinite(err) else round(err, 3)
            row["inliers"][key] = result.n_inliers
            row["extract_ms"][key] = round(1e3 * best_e, 2)
            row["match_ms"][key] = round(1e3 * best_m, 2)
        row["mean_extract_ms"] = float(np.mean(list(row["extract_ms"].values())))
        row["mean_match_ms"] = float(np.mean(list(row["match_ms"].values())))
        row["mean_total_ms"] = row["mean_extract_ms"] + row["mean_match_ms"]
        report["methods"][name] = row
    sift = report["methods"].get("sift")
    for row in report["methods"].values():
        if sift:
            row["total_over_sift"] = row["mean_total_ms"] / sift["mean_total_ms"]
            row["match_over_sift"] = row["mean_match_ms"] / sift["mean_match_ms"]
    return report


def table(report: dict) -> str:
    """The report as a fixed-width text table (corner errors px, then times)."""
    pairs = next(iter(report["methods"].values()))["corner_error_px"] if report["methods"] else {}
    head = (f"{'method':9s}" + "".join(f"{'err ' + p:>10s}" for p in pairs)
            + f"{'extract ms':>11s}{'match ms':>10s}{'total ms':>10s}{'x sift':>8s}")
    lines = [head]
    for name, row in report["methods"].items():
        errs = "".join(f"{'-' if v is None else f'{v:.2f}':>10s}"
                       for v in row["corner_error_px"].values())
        ratio = row.get("total_over_sift", float("nan"))
        lines.append(f"{name:9s}{errs}{row['mean_extract_ms']:11.1f}{row['mean_match_ms']:10.1f}"
                     f"{row['mean_total_ms']:10.1f}{ratio:8.2f}")
    lines += [f"{name}: skipped ({why})" for name, why in report["skipped"].items()]
    return "\n".join(lines)


def bench_matchers() -> dict:
    """Flat figures for ``python -m bench``: corner error per method and pair, time per
    scene and its ratio to sift (one thread, half-size images to keep ``bench`` short)."""
    report = run(scale=0.5, repeats=2)
    out: dict = {}
    for name, row in report["methods"].items():
        for pair, err in row["corner_error_px"].items():
            out[f"{name}_corner_px_{pair}"] = err
        out[f"{name}_ms_per_scene"] = row["mean_total_ms"]
        out[f"{name}_over_sift"] = row.get("total_over_sift")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.matcher_bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scale", type=float, default=1.0, help="image scale (default 1)")
    parser.add_argument("--repeats", type=int, default=3, help="timing: best of N (default 3)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--out", type=Path, default=Path("out/bench/matcher.json"))
    args = parser.parse_args(argv)
    try:
        if not 0.1 <= args.scale <= 2.0 or args.repeats < 1:
            raise InputError("--scale must be in 0.1..2 and --repeats at least 1")
        check_output_file(args.out)
        report = run(args.scale, args.repeats, tuple(args.methods))
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table(report))
    atomic_write_json(args.out, report, indent=2, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
