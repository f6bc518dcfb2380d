"""Bad input, round two (issue 34): outputs that resolve to inputs, reports that double-count
or mix batches, hand-edited logs, training flags that cannot train, flags that do nothing.

The same harness as ``test_bad_input`` (its inputs, workspace, ``Case`` rows and checks: exit
code, message, no traceback, the guarded workspace byte-identical, a path left unmade), on a
workspace with a few more things to guard: evaluation batches of each kind, a scene and a link
to it, a weights file, a combined report and a symlink loop.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_bad_input import (  # noqa: F401 (inputs and workspace are fixtures)
    ADD_G,
    EPISODES,
    EVAL,
    EVAL_CORNELL,
    FN,
    SYNTH,
    TEMPLATES,
    WEIGHTS,
    Case,
    check_case,
    inputs,
    run_cli,
    tree_digest,
    workspace,
)

from station.cli import main

TRAIN = "train --all --data {ws}/data --out {out}/x.pt"
DETECT_WS = "detect --library {ws}/lib --target jello_box --scene {ws}/scene.png"

CASES = [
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
]


@pytest.fixture
def ws2(workspace, inputs) -> dict[str, str]:  # noqa: F811 (the imported fixtures)
    """``workspace`` and, inside the guarded folder, what round two guards."""
    ws, tmp_path = Path(workspace["ws"]), Path(workspace["out"]).parent
    shutil.copy(inputs / "scene.png", ws / "scene.png")
    (ws / "link.png").symlink_to(ws / "scene.png")
    shutil.copy(WEIGHTS, ws / "w.pt")
    (ws / "combined").mkdir()
    (ws / "combined" / "combined_from.json").write_text('{"sources": []}')
    (ws / "combined" / "summary.json").write_text('{"methods": {}}')
    _batches(ws)
    (tmp_path / "out" / "loop").symlink_to(tmp_path / "out" / "loop")
    return workspace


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



@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_round2(case: Case, ws2, capsys):
    check_case(case, ws2, capsys)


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


def test_report_mixed_splits_when_asked(tmp_path, ws2, capsys):
    ws = Path(ws2["ws"])
    out = tmp_path / "m"
    assert main(["report", str(ws / "good"), str(ws / "dev"), "--mixed-splits", "--no-plots",
                 "--out", str(out)]) == 0
    assert json.loads((out / "combined_from.json").read_text())["splits"] == ["dev", "test"]
    assert json.loads((out / "summary.json").read_text())["methods"]["ours"]["episodes"] == 20


def test_perception_figure_caption_is_drawn_once_on_its_own_strip(ws2, capsys):
    """The figure's caption sits on a white strip above the scene, written once in black
    (no second, offset copy of it over the image)."""
    ws = Path(ws2["ws"])
    fig = Path(ws2["out"]) / "fig.png"
    assert main(["detect", "--library", str(ws / "lib"), "--target", "jello_box", "--scene",
                 str(ws / "scene.png"), "--out", str(fig)]) in (0, 1)
    image = cv2.imread(str(fig))
    template_h = cv2.imread(str(TEMPLATES / "jello_box" / "image.png")).shape[0]
    strip = image[max(template_h, 240):max(template_h, 240) + 28]
    assert strip.shape[0] == 28
    gray = strip.min(axis=2)
    assert (strip[:3] == 255).all() and (gray < 80).any()  # a white strip; the text on it
    assert (np.ptp(strip.astype(int), axis=2) < 30).all()  # black on white only: no colour


def test_demo_warns_off_target_visibility_and_clears_its_old_files(tmp_path, capsys,
                                                                   monkeypatch):
    """A demo whose scene is 0.49 visible for --visible 0.4 says so; a reused --out loses the
    earlier demo's perception.png (not the user's file); result.json says pick_success."""
    import station.tasks.single as single

    def fake_episode(config, seed, meshcat=None, out_dir=None):
        stages = {s: {"wall_s": 0.1} for s in ("perceive", "plan", "execute")}
        return {"method": config.method, "seed": seed, "target": "soda_can",
                "visible_fraction": 0.49, "pick_success": True, "reason": None, "retries": 0,
                "failure": None, "looks": 1,
                "detection_success": True, "stages": stages, "sim_seconds": 1.0,
                "wall_seconds": 1.0}

    monkeypatch.setattr(single, "run_episode", fake_episode)
    out = tmp_path / "demo"
    out.mkdir()
    (out / "perception.png").write_text("an earlier demo's")
    (out / "notes.txt").write_text("mine")
    assert main(["demo", "--headless", "--method", "oracle", "--visible", "0.4",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: the scene's target is 0.49 visible, not 0.4 +-0.05" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "result.json"]
    result = json.loads((out / "result.json").read_text())
    assert result["pick_success"] is True and "success" not in result
