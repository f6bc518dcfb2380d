"""Bad input never loses data nor prints a traceback (issue 11): the real CLI on each case.

Every row of ``CASES`` runs ``occgrasp ARGV`` (in-process, or as a subprocess where marked) in a
fresh workspace and checks the exit code, that the message names the file or flag, that no
traceback is printed, and that the workspace (template library, a dataset, an evaluation folder
and files beside the library) is byte-identical afterwards. A new case is one line.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
import pytest

from perception.atomic_io import atomic_folder, atomic_output, atomic_write_text
from station.cli import main

ROOT = Path(__file__).resolve().parents[1]
TEMPLATES = ROOT / "models" / "templates"
WEIGHTS = ROOT / "models" / "weights" / "fcgn_small.pt"
EPISODES = ROOT / "tests" / "data" / "episodes_fixture.jsonl"
FN = "episode_fixtures:deterministic"


class Case(NamedTuple):
    """One bad input: ``argv`` (``{in}``: inputs, ``{ws}``: the guarded workspace, ``{out}``:
    a scratch folder), the exit code, a regex the output must match, and a path that must
    not exist afterwards."""

    id: str
    argv: str
    code: int
    match: str
    absent: str | None = None
    subprocess: bool = False


ADD = "templates add --library {ws}/lib --image {in}/t.png"
ADD_G = ADD + " --grasps {in}/g.txt --name mug"
DETECT = "detect --library {ws}/lib --target jello_box --scene {in}/scene.png"
SYNTH = "dataset synth --images 1 --no-progress"
EVAL = f"evaluate --episodes 1 --methods ours --no-progress --episode-fn {FN}"
EVAL_CORNELL = "eval-cornell --all --data {in}/nodepth"
TRAIN = "train --all --data {ws}/data --out {out}/x.pt"
DETECT_WS = "detect --library {ws}/lib --target jello_box --scene {ws}/scene.png"

CASES = [
    # data loss (issue items 1-3): the workspace must stay byte-identical
    Case("name-dotdot", ADD + " --grasps {in}/g.txt --name ..", 2, "bad template name", None, True),
    Case("name-dot", ADD + " --grasps {in}/g.txt --name .", 2, "bad template name"),
    Case("name-newline", ADD + " --grasps {in}/g.txt --name mug\n", 2, "bad template name"),
    Case("name-slash", ADD + " --grasps {in}/g.txt --name lib/x", 2, "bad template name"),
    Case("name-hidden", ADD + " --grasps {in}/g.txt --name .mug", 2, "bad template name"),
    Case("exists-no-overwrite", ADD + " --grasps {in}/g.txt --name jello_box", 2, "--overwrite"),
    Case("overwrite-textureless", "templates add --library {ws}/lib --image {in}/flat.png "
         "--grasps {in}/g.txt --name soda_can --overwrite", 2, "no features"),
    Case("overwrite-bad-mask", ADD + " --grasps {in}/g.txt --name soda_can --overwrite "
         "--mask {in}/small.png", 2, "mask shape"),
    Case("synth-nonempty", SYNTH + " --out {ws}/data", 2, "not empty.*--overwrite.*--append"),
    # accepted bad input (items 4-10)
    Case("grasp-zero-size", ADD + " --grasps {in}/g_zero.txt --name mug", 2, "g_zero.txt.*size"),
    Case("grasp-far-off", ADD + " --grasps {in}/g_far.txt --name mug", 2, "g_far.txt.*outside"),
    Case("grasp-huge", ADD + " --grasps {in}/g_huge.txt --name mug", 2, "g_huge.txt"),
    Case("fx-zero", ADD_G + " --intrinsics {in}/k_fx0.json", 2, "k_fx0.json.*fx"),
    Case("fy-negative", ADD_G + " --intrinsics {in}/k_fyneg.json", 2, "k_fyneg.json.*fy"),
    Case("k-nan", ADD_G + " --intrinsics {in}/k_nan.json", 2, "k_nan.json.*finite"),
    Case("depth-mm-no-scale", DETECT + " --depth {in}/scene_mm.png", 2, "--depth-scale"),
    Case("add-depth-mm", ADD_G + " --depth {in}/t_mm.png", 2, "t_mm.png.*--depth-scale"),
    Case("depth-scale-0", DETECT + " --depth {in}/scene_mm.png --depth-scale 0", 2,
         "--depth-scale must be"),
    Case("depth-scale-neg", DETECT + " --depth {in}/scene_mm.png --depth-scale -1", 2,
         "--depth-scale must be"),
    Case("cornell-no-depth", EVAL_CORNELL + f" --weights {WEIGHTS}", 2, "pcd0000.*--rgb-only"),
    Case("visible-0-0", EVAL + " --out {out}/e --visible 0:0", 2, "visible", "{out}/e/config.json"),
    Case("episode-fn-missing", "evaluate --episodes 1 --methods ours --no-progress --out {out}/e "
         "--episode-fn nosuch_module_xyz:fn", 2, "nosuch_module_xyz", "{out}/e/config.json"),
    Case("objects-comma", SYNTH + " --out {out}/d --objects ,", 2, "--objects", "{out}/d"),
    # tracebacks that must become exit 2 with a message
    Case("npz-zero-byte", DETECT.replace("jello_box", "zero"), 2, "zero/features.npz", None, True),
    Case("npz-truncated", DETECT.replace("jello_box", "trunc"), 2, "trunc/features.npz"),
    Case("npz-crc", DETECT.replace("jello_box", "crc"), 2, "crc/features.npz"),
    Case("bench-npz", "bench occlusion --scenes 1 --methods ours --library {ws}/lib "
         "--out {out}/b --no-progress", 2, "features.npz"),
    Case("npy-truncated", DETECT + " --depth {in}/trunc.npy", 2, "trunc.npy"),
    Case("npy-strings", DETECT + " --depth {in}/text.npy", 2, "text.npy"),
    Case("add-npy-truncated", ADD_G + " --depth {in}/trunc.npy", 2, "trunc.npy"),
    Case("out-parent-file", DETECT + " --out {in}/t.png/fig.png", 2, "t.png is a file"),
    Case("out-is-dir", DETECT + " --out {in}", 2, "is a folder"),
    Case("out-no-writer", DETECT + " --out {out}/fig.xyz", 2, "no image writer", "{out}/fig.xyz"),
    Case("json-is-dir", DETECT + " --json {in}", 2, "is a folder"),
    Case("json-parent-file", DETECT + " --json {in}/t.png/r.json", 2, "t.png is a file"),
    Case("demo-out-file", "demo --headless --out {in}/t.png", 2, "--out.*not a folder"),
    Case("synth-out-file", SYNTH + " --out {in}/t.png", 2, "--out.*not a folder"),
    Case("bench-out-file", "bench occlusion --scenes 1 --out {in}/t.png", 2, "--out.*not a folder"),
    Case("demo-seed-neg", "demo --headless --seed -1 --out {out}/demo", 2, "--seed", "{out}/demo"),
    Case("synth-seed-neg", SYNTH + " --seed -1 --out {out}/d", 2, "--seed", "{out}/d"),
    Case("build-seed-neg", "templates build --seed -1 --out {out}/lib", 2, "--seed", "{out}/lib"),
    Case("demo-yaml-broken", "demo --headless --scenario {in}/broken.yaml --out {out}/demo", 2,
         "broken.yaml", "{out}/demo"),
    Case("demo-yaml-nonmap", "demo --headless --scenario {in}/nonmap.yaml --out {out}/demo", 2,
         "nonmap.yaml", "{out}/demo"),
    Case("demo-visible-bad", "demo --headless --visible 2 --out {out}/demo", 2, "visible",
         "{out}/demo"),
    Case("weights-tensor", EVAL_CORNELL + " --rgb-only --weights {in}/tensor.pt", 2,
         "tensor.pt.*Tensor"),
    Case("weights-truncated", EVAL_CORNELL + " --rgb-only --weights {in}/trunc.pt", 2, "trunc.pt"),
    Case("report-config-list", "report {ws}/eval_list --no-plots", 2, "eval_list/config.json",
         None, True),
    Case("report-workers-text", "report {ws}/eval_workers --no-plots", 2, "settings.workers"),
    Case("evaluate-config-list", EVAL + " --out {ws}/eval_list", 2, "eval_list/config.json"),
    Case("evaluate-workers-text", EVAL + " --out {ws}/eval_workers", 2, "eval_workers"),
    Case("library-missing", DETECT.replace("{ws}/lib", "{out}/nolib"), 2, "nolib"),
    # round two (issue 34): an output that resolves to an input, or into an input's folder
    Case("out-is-scene", DETECT_WS + " --out {ws}/scene.png", 2, "is the --scene input"),
    Case("out-links-to-scene", DETECT_WS + " --out {ws}/link.png", 2, "is the --scene input"),
    Case("json-in-library", DETECT_WS + " --json {ws}/lib/soda_can/template.json", 2,
         "inside the --library"),
    Case("json-is-weights", "eval-cornell --all --rgb-only --data {ws}/data --weights {ws}/w.pt "
         "--json {ws}/w.pt", 2, "is the --weights input"),
    Case("evaluate-into-combined", EVAL + " --out {ws}/combined", 2, "holds a combined report"),
    Case("report-into-input", "report {ws}/eval_workers {ws}/eval_list --out {ws}/eval_list/m",
         2, "inside the DIR", "{ws}/eval_list/m"),
    Case("train-out-is-init", "train --all --data {ws}/data --init {ws}/w.pt --out {ws}/w.pt", 2,
         "is the --init input"),
    Case("train-out-in-data", "train --all --data {ws}/data --out {ws}/data/w.pt", 2,
         "inside the --data input"),
    Case("add-into-dataset", ADD_G.replace("{ws}/lib", "{ws}/data"), 2, "holds a Cornell dataset"),
    Case("synth-into-library", SYNTH + " --out {ws}/lib --overwrite", 2,
         "holds a template library"),
    Case("bench-into-batch", "bench occlusion --scenes 1 --out {ws}/eval_list", 2,
         "holds an evaluation batch"),
    Case("demo-into-dataset", "demo --headless --out {ws}/data", 2, "holds a Cornell dataset"),
    # reports that double-count or mix batches (issue 34): exit 2, the --out never made
    Case("report-same-twice", "report {ws}/good {ws}/good --out {out}/m", 2, "given twice",
         "{out}/m"),
    Case("report-symlink-twice", "report {ws}/good {ws}/good_link --out {out}/m", 2,
         "through a symlink", "{out}/m"),
    Case("report-dup-keys", "report {ws}/dups --no-plots", 2, r"twice.*\(ours, 3\)"),
    Case("report-tasks-mixed", "report {ws}/good {ws}/retrieve --out {out}/m", 2,
         "different tasks.*retrieve", "{out}/m"),
    Case("report-splits-mixed", "report {ws}/good {ws}/dev --out {out}/m", 2, "--mixed-splits",
         "{out}/m"),
    Case("report-config-other-task", "report {ws}/clear_config --no-plots", 2,
         "runs clear.*single records"),
    Case("report-fn-number", "report {ws}/fn_number --no-plots", 2, "settings.episode_fn"),
    Case("evaluate-fn-number", EVAL + " --out {ws}/fn_number", 2, "fn_number"),
    Case("report-visible-text", "report {ws}/visible_text --no-plots", 2,
         "episodes.jsonl:1:.*visible_fraction"),
    Case("report-wall-text", "report {ws}/wall_text --no-plots", 2, "wall_seconds"),
    Case("report-no-status", "report {ws}/no_status --no-plots", 2, "'status'"),
    Case("report-attempts-text", "report {ws}/attempts_text --no-plots", 2, "'attempts'"),
    Case("report-objects-text", "report {ws}/objects_text --no-plots", 2, "'n_objects'"),
    Case("report-bad-no-half-out", "report {ws}/good {ws}/wall_text --out {out}/m", 2,
         "wall_seconds", "{out}/m"),
    Case("evaluate-out-loop", EVAL + " --out {out}/loop", 2, "symlink loop"),
    Case("evaluate-out-under-loop", EVAL + " --out {out}/loop/e", 2, "symlink loop"),
    Case("report-out-loop", "report {ws}/good {ws}/dev --mixed-splits --out {out}/loop", 2,
         "symlink loop"),
    # training and evaluation flags that cannot work (issue 34)
    Case("train-backbone-vs-init", TRAIN + " --backbone resnet18 --init {ws}/w.pt", 2,
         "--backbone resnet18.*--init weights.*small", "{out}/x.pt"),
    Case("train-backbone-vs-resume", "train --all --data {ws}/data --out {ws}/w.pt --resume "
         "--backbone resnet50", 2, "--resume checkpoint.*small"),
    Case("train-folds-1", "train --data {ws}/data --folds 1 --epochs 1 --out {out}/x.pt", 2,
         "--folds must be >= 2", "{out}/x.pt"),
    Case("train-no-depth", "train --all --epochs 1 --data {in}/nodepth --out {out}/x.pt", 2,
         "no depth.*--rgb-only", "{out}/x.pt"),
    Case("train-epochs-nan", TRAIN + " --epochs nan", 2, "--epochs must be a finite"),
    Case("train-epochs-inf", TRAIN + " --epochs inf", 2, "--epochs must be a finite"),
    Case("train-epochs-neg", TRAIN + " --epochs -1", 2, "--epochs must be a finite"),
    Case("train-lr-nan", TRAIN + " --lr nan", 2, "--lr must be a finite"),
    Case("train-lr-neg", TRAIN + " --lr -0.1", 2, "--lr must be a finite"),
    Case("train-checkpoint-0", TRAIN + " --checkpoint-every 0", 2, "--checkpoint-every"),
    Case("train-minutes-neg", TRAIN + " --minutes -1", 2, "--minutes must be"),
    Case("train-val-every-0", TRAIN + " --val real --val-every 0", 2, "--val-every"),
    Case("cornell-empty-fold", "eval-cornell --rgb-only --data {in}/nodepth --folds 5 --fold 4 "
         f"--weights {WEIGHTS} --json {{out}}/r.json", 2, "fold 4 of 5.*holds no image",
         "{out}/r.json"),
    Case("cornell-folds-0", f"eval-cornell --data {{in}}/nodepth --folds 0 --weights {WEIGHTS}", 2,
         "--folds must be >= 2"),
    Case("weights-config-mismatch", EVAL_CORNELL + " --rgb-only --weights {in}/mismatch.pt", 2,
         r"mismatch.pt: its config .*disagrees with its weights \(\d+ mismatched"),
    Case("bench-cached-only-empty", "bench occlusion --scenes 1 --cached-only --out {out}/b "
         "--no-progress", 2, "--cached-only: the scene cache .* missing or empty", "{out}/b"),
    # flags that would do nothing, values that cannot be (issue 34)
    Case("objects-without-clear", EVAL + " --objects 5 --out {out}/e", 2,
         "--objects needs --task clear", "{out}/e"),
    Case("rounds-empty", "evaluate --task clear --methods ours --rounds  --out {out}/e", 2,
         "--rounds must be", "{out}/e"),
    Case("rounds-and-episodes", "evaluate --task clear --methods ours --rounds 1 --episodes 7 "
         "--out {out}/e", 2, "--rounds or --episodes, not both", "{out}/e"),
    Case("timeout-inf", EVAL + " --timeout inf --out {out}/e", 2, "timeout must be a finite",
         "{out}/e"),
    Case("cx-huge", ADD_G + " --intrinsics {in}/k_cx.json", 2, "k_cx.json.*principal point"),
    Case("fx-true", ADD_G + " --intrinsics {in}/k_true.json", 2, "k_true.json.*fx must be"),
    Case("mask-empty", ADD_G + " --mask {in}/zero_mask.png", 2, "empty mask"),
    Case("objects-no-mapping", "eval-cornell --rgb-only --data {in}/nodepth@objects=mug "
         f"--weights {WEIGHTS}", 2, "nodepth has no z.txt"),
    Case("demo-target-cannot-be-occluded", "demo --headless --method oracle --target tuna_can "
         "--visible 0.3 --out {out}/demo", 2, "cannot be reached.*tuna_can", "{out}/demo"),
    Case("huge-scene", DETECT.replace("scene.png", "huge.png") + " --json {out}/d.json", 1,
         "shrunk to"),
]


def _grasp_file(path: Path, corners: np.ndarray) -> None:
    points = np.reshape(corners, (-1, 2))
    path.write_text("".join(f"{float(x)!r} {float(y)!r}\n" for x, y in points))


def _break_library(lib: Path) -> None:
    """Copies of jello_box whose features.npz is empty, truncated or has a bad CRC."""
    data = (lib / "jello_box" / "features.npz").read_bytes()
    half = len(data) // 2  # inside the descriptors' compressed bytes
    broken = {"zero": b"", "trunc": data[:half],
              "crc": data[:half] + bytes([data[half] ^ 0xFF]) + data[half + 1:]}
    for name, content in broken.items():
        shutil.copytree(lib / "jello_box", lib / name)
        man = json.loads((lib / name / "template.json").read_text())
        (lib / name / "template.json").write_text(json.dumps({**man, "name": name}))
        (lib / name / "features.npz").write_bytes(content)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """The bad (and a few good) input files, made once."""
    d = tmp_path_factory.mktemp("inputs")
    t = cv2.imread(str(TEMPLATES / "jello_box" / "image.png"))
    h, w = t.shape[:2]
    cv2.imwrite(str(d / "t.png"), t)
    cv2.imwrite(str(d / "flat.png"), np.full_like(t, 128))
    cv2.imwrite(str(d / "small.png"), np.full((h // 2, w // 2), 255, np.uint8))
    box = np.array([[30, 40], [70, 40], [70, 60], [30, 60]], float)
    _grasp_file(d / "g.txt", box)
    _grasp_file(d / "g_zero.txt", np.repeat(box[:1], 4, axis=0))
    _grasp_file(d / "g_far.txt", box + 5000)
    _grasp_file(d / "g_huge.txt", box * 1e306)
    for name, k in (("fx0", {"fx": 0, "fy": 500}), ("fyneg", {"fx": 500, "fy": -5}),
                    ("nan", {"fx": float("nan"), "fy": 500})):
        (d / f"k_{name}.json").write_text(json.dumps({**k, "cx": w / 2, "cy": h / 2}))
    (d / "k_cx.json").write_text(json.dumps({"fx": 500, "fy": 500, "cx": 1e9, "cy": h / 2}))
    (d / "k_true.json").write_text(json.dumps({"fx": True, "fy": 500, "cx": w / 2, "cy": h / 2}))
    cv2.imwrite(str(d / "zero_mask.png"), np.zeros((h, w), np.uint8))
    scene = np.full((240, 320, 3), 90, np.uint8)
    scene[60:60 + h, 80:80 + w] = t
    cv2.imwrite(str(d / "scene.png"), scene)
    cv2.imwrite(str(d / "scene_mm.png"), np.full((240, 320), 650, np.uint16))
    cv2.imwrite(str(d / "t_mm.png"), np.full((h, w), 650, np.uint16))
    np.save(d / "full.npy", np.full((240, 320), 0.6, np.float32))
    (d / "trunc.npy").write_bytes((d / "full.npy").read_bytes()[:1000])
    np.save(d / "text.npy", np.array([["a", "b"], ["c", "d"]]))
    (d / "broken.yaml").write_text("scene: [1, 2\n  foo: {")
    (d / "nonmap.yaml").write_text("scene: 5\n")
    (d / "nodepth").mkdir()
    cv2.imwrite(str(d / "nodepth" / "pcd0000r.png"), scene)
    _grasp_file(d / "nodepth" / "pcd0000cpos.txt", box + 100)
    import torch

    torch.save(torch.zeros(3), d / "tensor.pt")
    (d / "trunc.pt").write_bytes(WEIGHTS.read_bytes()[:5000])
    ckpt = torch.load(WEIGHTS, weights_only=False)
    torch.save({**ckpt, "config": {**ckpt["config"], "rpn_channels": 64}}, d / "mismatch.pt")
    cv2.imwrite(str(d / "huge.png"), np.full((1300, 1700, 3), 90, np.uint8))  # > 2 MP
    return d


@pytest.fixture
def workspace(tmp_path, inputs) -> dict[str, str]:
    """A fresh guarded workspace: a library (jello_box, soda_can with views, broken copies),
    files beside it that a path escape would hit, a dataset and evaluation folders."""
    ws = tmp_path / "ws"
    for name in ("jello_box", "soda_can"):
        shutil.copytree(TEMPLATES / name, ws / "lib" / name)
    _break_library(ws / "lib")
    (ws / "views").mkdir()
    (ws / "views" / "keep.txt").write_text("mine")
    for name in ("depth.png", "mask.png", "image.png"):
        shutil.copy(inputs / "t.png", ws / name)
    (ws / "data").mkdir()
    for i in range(3):
        shutil.copy(inputs / "t.png", ws / "data" / f"pcd{i:04d}r.png")
    (ws / "data" / "z.txt").write_text("".join(f"{i:04d} jello_box\n" for i in range(3)))
    for name, config in (("eval_list", [1, 2]),
                         ("eval_workers", {"settings": {"workers": "two"}, "identity": {}})):
        (ws / name).mkdir()
        shutil.copy(EPISODES, ws / name / "episodes.jsonl")
        (ws / name / "config.json").write_text(json.dumps(config))
    shutil.copy(inputs / "scene.png", ws / "scene.png")
    (ws / "link.png").symlink_to(ws / "scene.png")
    shutil.copy(WEIGHTS, ws / "w.pt")
    (ws / "combined").mkdir()
    (ws / "combined" / "combined_from.json").write_text('{"sources": []}')
    (ws / "combined" / "summary.json").write_text('{"methods": {}}')
    _batches(ws)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "loop").symlink_to(tmp_path / "out" / "loop")
    return {"in": str(inputs), "ws": str(ws), "out": str(tmp_path / "out")}


def _batch(folder: Path, edit=None, **settings) -> None:
    """An evaluation folder: the fixture's records (``edit(records)`` changes them) and a
    config.json of ``settings`` over the fixture's own."""
    records = [json.loads(line) for line in EPISODES.read_text().splitlines()]
    if edit is not None:
        edit(records)
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    base = {"episodes": 10, "methods": ["ours", "sift"], "workers": 1, "split": "test",
            "episode_fn": FN}
    (folder / "config.json").write_text(json.dumps({"settings": {**base, **settings},
                                                    "identity": {}}))


def _set(field, value, clear=False):
    def edit(records):
        records[0][field] = value
        if clear:
            for r in records:
                r["task"] = "clear"
    return edit


def _batches(ws: Path) -> None:
    _batch(ws / "good")
    (ws / "good_link").symlink_to(ws / "good")
    _batch(ws / "dev", split="dev")
    _batch(ws / "dups", lambda rs: rs.append(dict(rs[3])))
    _batch(ws / "retrieve", lambda rs: [r.update(task="retrieve") for r in rs],
           episode_fn="station.tasks.retrieve:retrieve_4")
    _batch(ws / "clear_config", episode_fn="station.tasks.clear:round_5")
    _batch(ws / "fn_number", episode_fn=5)
    _batch(ws / "visible_text", _set("visible_fraction", "0.5"))
    _batch(ws / "wall_text", _set("wall_seconds", "2.0"))
    _batch(ws / "no_status", lambda rs: rs[0].pop("status"))
    _batch(ws / "attempts_text", _set("attempts", "two", clear=True),
           episode_fn="station.tasks.clear:round_5")
    _batch(ws / "objects_text", _set("n_objects", "five", clear=True),
           episode_fn="station.tasks.clear:round_5")


def tree_digest(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root`` (and the empty folders) by relative path."""
    digest = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        digest[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return digest


def run_cli(argv: list[str], capsys, as_subprocess: bool) -> tuple[int, str]:
    """(exit code, stdout + stderr) of ``occgrasp argv``."""
    if as_subprocess:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
        proc = subprocess.run([sys.executable, "-c", "from station.cli import main; main()", *argv],
                              capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
        return proc.returncode, proc.stdout + proc.stderr
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse rejected a flag
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out + captured.err


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, workspace, capsys):
    before = tree_digest(Path(workspace["ws"]))
    argv = [a.format(**workspace) for a in case.argv.split(" ")]
    code, output = run_cli(argv, capsys, case.subprocess)
    assert code == case.code, output
    assert "Traceback" not in output
    assert re.search(case.match, output, re.S), output
    assert tree_digest(Path(workspace["ws"])) == before
    if case.absent:
        assert not Path(case.absent.format(**workspace)).exists()


def test_atomic_writes_keep_the_old_file_on_error(tmp_path):
    target = tmp_path / "a.json"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer died")
    with pytest.raises(RuntimeError), atomic_folder(tmp_path / "lib") as staging:
        (staging / "x").write_text("new")
        raise RuntimeError("validation failed")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.json"]


def test_synth_overwrite_and_append_touch_only_the_dataset(tmp_path):
    from perception.cornell import read_mapping
    from station.datagen.synthetic_dataset import commit_staged, prepare_output

    data = tmp_path / "data"
    data.mkdir()
    for name in ("pcd0000r.png", "pcd0001r.png", "pcd0001cpos.txt", "notes.md"):
        (data / name).write_text(name)
    (data / "z.txt").write_text("0000 a\n0001 b\n")
    out, start, kept = prepare_output(data, "append")
    assert (start, kept) == (2, {0: "a", 1: "b"})
    staging = data / ".synth-staging-x"
    staging.mkdir()
    (staging / "pcd0002r.png").write_text("new")
    commit_staged(staging, out, {**kept, 2: "c"}, replace=False)
    assert read_mapping(data / "z.txt") == {0: "a", 1: "b", 2: "c"}
    out, start, kept = prepare_output(data, "overwrite")
    staging.mkdir()
    (staging / "pcd0000r.png").write_text("fresh")
    commit_staged(staging, out, {0: "d"}, replace=True)
    assert sorted(os.listdir(data)) == ["notes.md", "pcd0000r.png", "z.txt"]
    assert (data / "pcd0000r.png").read_text() == "fresh"


def test_evaluate_with_fewer_episodes_summarises_the_batch(tmp_path, capsys):
    argv = ["evaluate", "--methods", "ours", "--workers", "1", "--no-progress", "--no-plots",
            "--out", str(tmp_path), "--episode-fn", FN, "--episodes"]
    assert main([*argv, "2"]) in (0, 1)
    assert main([*argv, "1"]) in (0, 1)
    summary = json.loads((tmp_path / "summary.json").read_text())
    config = json.loads((tmp_path / "config.json").read_text())
    assert summary["methods"]["ours"]["episodes"] == config["settings"]["episodes"] == 1
    assert "not summarised" in capsys.readouterr().out


@pytest.mark.parametrize("field, value", [("status", None), ("visible_fraction", "0.5"),
                                          ("wall_seconds", "1 s"), ("index", "0")])
def test_evaluate_refuses_a_hand_edited_log_before_running(tmp_path, capsys, field, value):
    """A resumed batch whose episodes.jsonl was edited by hand: exit 2 naming the line and
    the field, before any episode runs (nothing appended)."""
    argv = ["evaluate", "--methods", "ours", "--no-progress", "--no-plots", "--out",
            str(tmp_path), "--episode-fn", FN, "--episodes"]
    assert main([*argv, "2"]) in (0, 1)
    log = tmp_path / "episodes.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()]
    if value is None:
        records[0].pop(field)
    else:
        records[0][field] = value
    log.write_text("".join(json.dumps(r) + "\n" for r in records))
    before = log.read_bytes()
    capsys.readouterr()
    assert main([*argv, "3"]) == 2
    err = capsys.readouterr().err
    assert "episodes.jsonl:1:" in err and f"'{field}'" in err and "Traceback" not in err
    assert log.read_bytes() == before


def test_errored_episodes_are_errors_not_failed_picks(tmp_path, capsys):
    """A batch whose only episode raised: no pick rate and no episode rate of 0.000 / 15000
    from a record that is no pick; the table says it raised."""
    argv = ["evaluate", "--episodes", "1", "--methods", "ours", "--no-progress", "--no-plots",
            "--out", str(tmp_path), "--episode-fn", "episode_fixtures:raising"]
    assert main(argv) == 1
    ours = json.loads((tmp_path / "summary.json").read_text())["methods"]["ours"]
    assert (ours["errors"], ours["episodes"], ours["pick_success"]) == (1, 0, None)
    assert ours["episodes_per_min"] is None
    out = capsys.readouterr().out
    assert "1 episodes raised an error" in out and "0.000" not in out


def test_report_mixed_splits_when_asked(tmp_path, workspace, capsys):
    ws = Path(workspace["ws"])
    out = tmp_path / "m"
    assert main(["report", str(ws / "good"), str(ws / "dev"), "--mixed-splits", "--no-plots",
                 "--out", str(out)]) == 0
    assert json.loads((out / "combined_from.json").read_text())["splits"] == ["dev", "test"]
    assert json.loads((out / "summary.json").read_text())["methods"]["ours"]["episodes"] == 20


def test_perception_figure_caption_is_drawn_once_on_its_own_strip(workspace, capsys):
    """The figure's caption sits on a white strip above the scene, written once in black
    (no second, offset copy of it over the image)."""
    ws = Path(workspace["ws"])
    fig = Path(workspace["out"]) / "fig.png"
    assert main(["detect", "--library", str(ws / "lib"), "--target", "jello_box", "--scene",
                 str(ws / "scene.png"), "--out", str(fig)]) in (0, 1)
    image = cv2.imread(str(fig))
    template_h = cv2.imread(str(TEMPLATES / "jello_box" / "image.png")).shape[0]
    strip = image[max(template_h, 240):max(template_h, 240) + 28]
    assert strip.shape[0] == 28
    gray = strip.min(axis=2)
    assert (strip[:3] == 255).all() and (gray < 80).any()  # a white strip; the text on it
    assert (np.ptp(strip.astype(int), axis=2) < 30).all()  # black on white only: no colour
