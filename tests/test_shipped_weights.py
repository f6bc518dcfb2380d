"""The shipped grasp-network weights on a small fixed held-out set (fast).

``models/weights/fcgn_small.pt`` is the ``small`` FCGN trained image-wise (fold 0 of 5) on the
synthetic set rendered with seed 1 (command, accuracies and wall time in
``models/weights/fcgn_small.json``). ``tests/data/synth_heldout`` holds 15 images rendered with
a DIFFERENT seed (12345), one per catalog object (see its README.md), so the network never saw
them; depth TIFFs are stored deflate-compressed (lossless float32). Measured when shipped
(``occgrasp eval-cornell --data tests/data/synth_heldout --all --weights
models/weights/fcgn_small.pt``): 15/15 top-1 by the Cornell rectangle metric (``heldout`` in
the JSON); the bar is 90% top-1 as the issue asks.
"""

from __future__ import annotations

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

torch.set_num_threads(1)  # 1 thread beats 2 on a shared 2-core machine


@pytest.fixture(scope="module")
def net() -> GraspNet:
    return GraspNet.load_weights(WEIGHTS)


def test_weights_are_small_and_documented(net: GraspNet) -> None:
    assert WEIGHTS.stat().st_size < 30 * 2**20
    record = json.loads(RECORD.read_text())
    assert record["backbone"] == net.config.backbone == "small"
    assert record["split"] == "image" and record["fold"] == 0
    assert set(record["accuracy"]) >= {"image_wise", "object_wise", "real_cornell"}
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
