"""Progress while something long runs: in place on a terminal, silent in a log unless asked."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from dsd.progress import Progress
from tests.conftest import SCENARIOS


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_line_is_rewritten_in_place_and_cleared_at_the_end(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("DSD_PROGRESS", raising=False)
    term = _Terminal()
    bar = Progress("dsd: running", stream=term)
    bar.every = 0.0  # every update shows, for the test
    bar.update("iteration 10, H* 5.1e+05")
    bar.update("iteration 9")
    bar.done()
    got = term.getvalue()
    assert got.startswith("\rdsd: running: iteration 10, H* 5.1e+05\rdsd: running: iteration 9")
    assert "\n" not in got  # nothing scrolls
    # the shorter line padded over the longer one, then cleared
    short = "dsd: running: iteration 9"
    pad = " " * (len("dsd: running: iteration 10, H* 5.1e+05") - len(short))
    assert got.endswith(short + pad + "\r" + " " * len(short) + "\r")


def test_in_a_log_nothing_unless_asked_then_a_line_at_a_time(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    log = io.StringIO()
    monkeypatch.delenv("DSD_PROGRESS", raising=False)
    Progress("dsd: running", stream=log).update("iteration 1")
    assert log.getvalue() == ""
    monkeypatch.setenv("DSD_PROGRESS", "lines")
    bar = Progress("dsd: running", stream=log)
    bar._next = 0.0
    bar.update("iteration 2")
    bar.update("iteration 3")  # within 10 s of the last: not written
    assert log.getvalue() == "dsd: running: iteration 2\n"
    monkeypatch.setenv("DSD_PROGRESS", "0")
    assert not Progress("x", stream=_Terminal()).on


def test_a_comparison_says_which_method_runs_and_how_each_ended(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 38, item 5: dsd compare ran its three methods (minutes) without a word
    from dsd.cli import main

    sc = str(SCENARIOS / "paper_simple_room.yaml")
    assert main(["compare", sc, "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    for i, m in enumerate(("gvd", "geodesic", "euclidean"), 1):
        assert f"dsd: {m} ({i} of 3) ..." in out
        assert f"dsd: {m}: converged" in out, out
