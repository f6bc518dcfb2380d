"""The worked examples of ``docs/testing.md`` run as written (from the repository root)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "testing.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_page_has_its_three_examples():
    assert len(EXAMPLES) == 3


@pytest.mark.parametrize("code", EXAMPLES, ids=["detector_alone", "your_detector",
                                                "your_planner"])
def test_example_runs(code, monkeypatch):
    monkeypatch.chdir(DOC.parents[1])
    exec(compile(code, str(DOC), "exec"), {"__name__": "docs_example"})
