"""The README is a manual that stays true: short, its commands parse, its figures generated."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from station.cli import build_parser
from station.evaluation import markdown

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
RESULTS = REPO / "docs" / "results"


def _bash_commands(text: str) -> list[str]:
    """The ``occgrasp ...`` commands of the README's bash blocks, continuations joined."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip()
            if line.startswith("occgrasp "):
                commands.append(line)
    return commands


def _glob(arg: str) -> list[str]:
    """What the shell makes of ``arg`` in the repository root."""
    if "*" not in arg:
        return [arg]
    return sorted(str(p.relative_to(REPO)) for p in REPO.glob(arg.rstrip("/"))) or [arg]


def test_the_readme_is_a_manual_of_at_most_250_lines():
    assert len(README.read_text().splitlines()) <= 250


def test_every_occgrasp_command_in_the_readme_parses():
    commands = _bash_commands(README.read_text())
    verbs = {shlex.split(c)[1] for c in commands}
    assert {"demo", "dataset", "train", "eval-cornell", "templates", "detect", "bench",
            "evaluate", "report"} <= verbs
    parser = build_parser()
    for command in commands:
        argv = [m for a in shlex.split(command)[1:] for m in _glob(a)]
        try:
            args = parser.parse_args(argv)
        except SystemExit:  # argparse's error: name the command in the failure
            pytest.fail(f"the README's command does not parse: {command}")
        assert getattr(args, "func", None), command


def test_the_headline_table_and_results_page_are_generated_from_the_summaries():
    folders = sorted(p for p in RESULTS.iterdir() if p.is_dir())
    assert folders, "docs/results/ holds no run summaries"
    results = markdown.load_results(folders)
    assert all(r.split in ("test", "dev") for r in results)
    page = (REPO / "docs" / "results.md").read_text()
    assert page == markdown.results_markdown(results), "run `make results`"
    table = markdown.headline_table([r for r in results if r.split == "test"], REPO)
    text = README.read_text()
    assert markdown.replace_headline(text, table) == text, "run `make results`"


def test_replace_headline_refuses_a_readme_without_the_markers():
    from core.errors import InputError

    with pytest.raises(InputError, match="headline block"):
        markdown.replace_headline("# no markers\n", "| a |")


def test_a_folder_that_holds_no_run_summary_is_refused_by_name(tmp_path):
    from core.errors import InputError

    with pytest.raises(InputError, match=str(tmp_path)):
        markdown.load_result(tmp_path)


def test_results_name_the_object_set_or_scenario_they_ran_on():
    results = markdown.load_results(sorted(p for p in RESULTS.iterdir() if p.is_dir()))
    for r in results:
        if "--scenario " in r.command or "--object-set " in r.command:
            assert "scenario `" in r.title or "object set `" in r.title, r.title
