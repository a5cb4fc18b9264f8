"""``import dsd`` offers what the public API's table documents, and nothing else."""

from __future__ import annotations

import inspect
import re

import dsd
from tests.conftest import ROOT


def _documented() -> set[str]:
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    table = text[text.index("Everything `import dsd` offers") :].split("\n\n")[1]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    return {n for row in rows[1:] for n in re.findall(r"`(\w+)`", row.split("|")[2])}


def test_the_namespace_is_the_documented_one() -> None:
    # issue 37, item 1: dsd/__init__.py exports only what the public API documents
    assert set(dsd.__all__) == _documented()
    assert len(dsd.__all__) == len(set(dsd.__all__))
    public = {n for n in vars(dsd) if not n.startswith("_") and not inspect.ismodule(vars(dsd)[n])}
    assert public - {"annotations"} == set(dsd.__all__)  # nothing else at the top


def test_every_public_name_says_what_it_is() -> None:
    for name in dsd.__all__:
        doc = inspect.getdoc(getattr(dsd, name))
        assert doc and len(doc.split()) >= 3, name
