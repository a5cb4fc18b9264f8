"""The README's two commands are what a newcomer types; CI must run the second one."""

from __future__ import annotations

import re

from tests.conftest import ROOT


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```sh\n(.+?)\n```", text, flags=re.S)[:2]


def test_ci_runs_the_readme_test_command_literally() -> None:
    install_run, test = readme_commands()
    assert "dsd run scenarios/paper_simple_room.yaml" in install_run
    assert "pytest" in test
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test in ci


def test_readme_scenario_paths_exist() -> None:
    install_run, _ = readme_commands()
    for path in re.findall(r"scenarios/\S+\.yaml", install_run):
        assert (ROOT / path).is_file()
