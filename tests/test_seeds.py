"""Development vs held-out seeds: the two splits never share a seed."""

from __future__ import annotations

import pytest

from core.errors import InputError
from station.evaluation.seeds import SPLITS, episode_seed, job_list, split_of, split_seed


def test_dev_and_test_never_share_a_seed():
    dev = {split_seed("dev", k) for k in range(SPLITS["dev"][1])}
    test = {split_seed("test", k) for k in range(100_000)}
    assert dev == set(range(10_000)) and min(test) == 1_000_000
    assert dev.isdisjoint(test)
    for batch in range(3):  # batch-evaluation seeds fold into their split
        folded = {s: {episode_seed(batch, i, s) for i in range(2000)} for s in ("dev", "test")}
        assert all(split_of(v) == s for s, values in folded.items() for v in values)
        assert folded["dev"].isdisjoint(folded["test"])
    assert split_seed("test", SPLITS["test"][1] - 1) > max(dev)


def test_split_seed_rejects_bad_input():
    with pytest.raises(InputError, match="split"):
        split_seed("train", 0)
    with pytest.raises(InputError, match="outside"):
        split_seed("dev", 10_000)
    assert split_of(5_000) == "dev" and split_of(50_000) is None


def test_jobs_default_to_held_out_seeds_and_carry_the_scene_family():
    jobs = job_list(1, 3, ("ours",), (0.3, 1.0), scenes="pile")
    assert all(split_of(j.seed) == "test" and j.scene_family == "pile" for j in jobs)
    raw = job_list(1, 3, ("ours",), (0.3, 1.0), split=None)
    assert [j.seed % 2**31 + 1_000_000 for j in raw] == [j.seed for j in jobs]


def test_evaluation_refuses_to_resume_with_another_split(tmp_path):
    from station.evaluation.config import EvaluationConfig, check_directory, prepare_directory

    config = EvaluationConfig(episodes=2, methods=("ours",), split="dev")
    prepare_directory(config, tmp_path, {}, command=["pytest"])
    assert "--split dev" in config.command_line(tmp_path)
    with pytest.raises(InputError, match="split"):
        check_directory(EvaluationConfig(episodes=2, methods=("ours",)), tmp_path)
    with pytest.raises(InputError, match="split"):
        EvaluationConfig(episodes=2, methods=("ours",), split="train")
