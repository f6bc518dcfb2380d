"""The shipped grasp-network weights on small fixed held-out sets (fast).

``models/weights/fcgn_small.pt`` is the ``small`` FCGN fine-tuned (issue 12) on real Cornell
images (``cornell_folder01`` pcd0100-0154) and domain-randomized synthetic renders (all but
the held-out objects), selected on the fixed real validation set (``cornell_samples`` +
pcd0155-0169); commands and accuracies in ``models/weights/fcgn_small.json``.
``tests/data/synth_heldout`` holds 15 station renders of a DIFFERENT seed (12345), one per
catalog object (see its README.md). Measured when shipped (``occgrasp eval-cornell --data
tests/data/synth_heldout --all --weights models/weights/fcgn_small.pt``): 15/15 top-1; on
the 12 real ``cornell_samples`` (``occgrasp eval-cornell --data
../shared/data/cornell_samples --all --weights models/weights/fcgn_small.pt``): 9/12 = 0.75.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from perception.cornell import CornellDataset
from perception.evaluation import evaluate_dataset
from perception.network import GraspNet

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "models" / "weights" / "fcgn_small.pt"
RECORD = WEIGHTS.with_suffix(".json")
HELDOUT = ROOT / "tests" / "data" / "synth_heldout"
CORNELL = ROOT.parent / "shared" / "data" / "cornell_samples"
REAL_FLOOR = 0.74  # just under the 0.75 (9/12) measured when shipped

torch.set_num_threads(1)  # 1 thread beats 2 on a shared 2-core machine


@pytest.fixture(scope="module")
def net() -> GraspNet:
    return GraspNet.load_weights(WEIGHTS)


def test_weights_are_small_and_documented(net: GraspNet) -> None:
    assert WEIGHTS.stat().st_size < 30 * 2**20
    record = json.loads(RECORD.read_text())
    assert record["backbone"] == net.config.backbone == "small"
    assert record["sha256"] == hashlib.sha256(WEIGHTS.read_bytes()).hexdigest()
    assert set(record["accuracy"]) >= {"real_validation", "real_cornell",
                                       "synthetic_image_wise", "synthetic_object_wise"}
    assert "optimizer" not in torch.load(WEIGHTS, map_location="cpu", weights_only=False)


def test_heldout_set_reads_back() -> None:
    ds = CornellDataset(HELDOUT)
    assert len(ds) >= 10
    s = ds.load(ds.ids[0])
    assert s.depth is not None and s.depth.dtype == np.float32
    assert s.depth.shape == s.rgb.shape[:2] and np.nanmax(s.depth) > 0.3
    assert s.positives and len(set(ds.objects.values())) >= 10


def test_shipped_weights_score_on_heldout(net: GraspNet) -> None:
    result = evaluate_dataset(net, HELDOUT, use_all=True, progress=False)
    assert result["images"] >= 10
    assert result["top1"] >= 0.9, result


@pytest.mark.skipif(not CORNELL.is_dir(), reason="real Cornell samples not staged")
def test_shipped_weights_score_on_real_cornell_samples(net: GraspNet) -> None:
    result = evaluate_dataset(net, CORNELL, use_all=True, progress=False)
    assert result["images"] == 12
    assert result["top1"] >= REAL_FLOOR, result
