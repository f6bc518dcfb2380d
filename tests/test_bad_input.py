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

from core.atomic_io import atomic_folder, atomic_output, atomic_write_text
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
    Case("fit-without-mask", ADD + " --name mug --fit-grasps mask", 2,
         "--fit-grasps mask needs --mask, --depth and --intrinsics"),
    Case("fit-user-grasps", ADD_G + " --fit-grasps mask", 2, "--grasps rectangles"),
    Case("fit-analytic", "templates build --objects soda_can --grasps analytic --fit-grasps "
         "mask --out {ws}/lib2", 2, "fits network grasps"),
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
    (tmp_path / "out").mkdir()
    return {"in": str(inputs), "ws": str(ws), "out": str(tmp_path / "out")}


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


def check_case(case: Case, workspace: dict, capsys) -> None:
    """Run one table row: its exit code, a message matching it, no traceback, and the
    workspace byte for byte as it was (nothing of the user's lost or half-written)."""
    before = tree_digest(Path(workspace["ws"]))
    argv = [a.format(**workspace) for a in case.argv.split(" ")]
    code, output = run_cli(argv, capsys, case.subprocess)
    assert code == case.code, output
    assert "Traceback" not in output
    assert re.search(case.match, output, re.S), output
    assert tree_digest(Path(workspace["ws"])) == before
    if case.absent:
        assert not Path(case.absent.format(**workspace)).exists()


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, workspace, capsys):
    check_case(case, workspace, capsys)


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
