"""The reliability campaign's bad scenario files (``benchmarks/reliability.py``, the tables of
test_loader.py and test_limits.py and three more, docs/RELIABILITY.md): each is refused by
``shapeform simulate FILE --json`` with exit 2 and one line that names the file, and the
table and key (the CLI in this process; test_loader.py runs some as real processes)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from benchmarks.reliability import _bad_cases
from shapeform import cli

CASES = _bad_cases()
#: What a message names: a table and key, a whole table, a top-level key, or the file.
NAMES = re.compile(
    r": (\[\w+\] \w+(\[\d+\])?[ :]|\[\w+\][: ]|unknown key '\w+' at top level|not valid TOML"
    r"|no such scenario file)"
)


def test_the_campaign_has_its_57_files() -> None:
    assert len(CASES) == 57


@pytest.mark.parametrize(("label", "text"), CASES, ids=[c[0] for c in CASES])
def test_each_bad_file_is_exit_2_with_one_line_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], label: str, text: str | None
) -> None:
    path = tmp_path / "bad.toml"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    assert cli.main(["simulate", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and "Traceback" not in captured.err
    assert len(lines) == 1 and lines[0].startswith(f"shapeform: error: {path}: "), lines
    assert NAMES.search(lines[0]), lines[0]
