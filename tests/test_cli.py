"""The command line: bad flags, unwritable folders, previous runs, warnings."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from dsd import Environment, build_environment, load_scenario
from dsd.build import start_cells, start_warnings
from tests.conftest import ROOT, SCENARIOS

MAZE = str(SCENARIOS / "maze.yaml")


def test_bad_flags_exit_2_with_usage(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["run"], ["run", MAZE, "--clock", "sometimes"], ["fly"], ["run", MAZE, "--x"]):
        with pytest.raises(SystemExit) as ei:
            main(argv)
        assert ei.value.code == 2
        assert "usage: dsd" in capsys.readouterr().err


def test_a_bad_cpu_list_is_one_clear_line_and_nothing_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    for bad, words in (("two", "--cpus must be"), ("4096", "--cpus 4096: this process may use")):
        code = main(["run", MAZE, "--cpus", bad, "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, err
        assert not (out / "summary.json").exists()


def test_a_bad_agent_host_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DSD_AGENT_KEYS", raising=False)
    (tmp_path / "robot_0.key").write_text("00" * 32 + "\n")
    base = ["agent", "--connect", "tcp/127.0.0.1:9", "--run", "r1"]
    for extra, words in (
        ([], "give --robot I (one agent) or --robots LIST"),
        (["--robot", "0", "--robots", "0-3"], "give --robot I (one agent) or --robots LIST"),
        (["--robots", "3-1"], "--robots must be robot numbers"),
        (["--robots", "0-3"], "--keys: required for robots 0, 1, 2, 3"),
        (
            ["--robots", "0-1", "--keys", str(tmp_path)],
            f"--keys {tmp_path}: robot_1.key: no such file",
        ),
        (["--robots", "0-1", "--key-file", "k"], "with --robots give --keys FOLDER"),
    ):
        code = main(base + extra)
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, (extra, err)
        assert len(err.strip().splitlines()) == 1, err


def test_unwritable_output_folder_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    code = main(["run", MAZE, "--engine", "reference", "--out", str(blocker / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "a-file" in err and "Traceback" not in err


@pytest.mark.slow
def test_a_previous_run_is_never_overwritten_silently(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["run", MAZE, "--engine", "reference", "--out", str(out)]) == 0
    before = (out / "summary.json").read_bytes()
    code = main(["run", MAZE, "--engine", "reference", "--out", str(out)])
    assert code == 2 and "holds a previous run" in capsys.readouterr().err
    assert (out / "summary.json").read_bytes() == before
    assert main(["run", MAZE, "--engine", "reference", "--out", str(out), "--force"]) == 0


def test_empty_map_file_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "empty.png").write_bytes(b"")
    doc = (SCENARIOS / "maze.yaml").read_text().replace("maps/maze.png", "empty.png")
    (tmp_path / "s.yaml").write_text(doc)
    code = main(["run", str(tmp_path / "s.yaml"), "--engine", "reference", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "empty.png" in err and "Traceback" not in err


def test_robot_in_a_component_without_gvd_is_a_warning_and_stays() -> None:
    free = np.zeros((12, 30), bool)
    free[1:11, 1:15] = True  # a room with a roadmap
    free[4:8, 20:24] = True  # a closet, not connected, no roadmap
    vgvd = np.zeros_like(free)
    vgvd[6, 2:14] = True
    env = Environment.from_arrays(free, vgvd, np.ones(free.shape), w1=10, w2=1, cell_size=0.5)
    w = start_warnings(env, [(2, 2), (5, 21)])
    assert len(w) == 1 and "robot 1" in w[0] and "no GVD" in w[0]
    w = start_warnings(env, [(2, 2), (3, 3)])
    assert len(w) == 1 and "hold no robot" in w[0]


def test_warnings_are_logged_and_recorded(
    tmp_path: Path, png, caplog: pytest.LogCaptureFixture
) -> None:  # type: ignore[no-untyped-def]
    free = np.zeros((200, 300), bool)
    free[10:190, 10:200] = True
    free[90:110, 230:250] = True  # a closet nobody starts in
    png(free, "map.png")
    doc = {
        "name": "closet",
        "units": "m",
        "map": {"image": "map.png", "resolution": 0.05},
        "grid": {"cell_px": 5},
        "density": {"kind": "uniform"},
        "robots": {"radius": 0.1, "positions": [[5.0, 5.0], [7.0, 5.0]]},
    }
    (tmp_path / "s.yaml").write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING):
        code = main(
            ["run", str(tmp_path / "s.yaml"), "--engine", "reference", "--out", str(tmp_path / "o")]
        )
    assert code == 0 and "hold no robot" in caplog.text
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert len(summary["warnings"]) == 1


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["run", MAZE, "--seed", "-1"], "argument --seed: must be a whole number"),
        (["run", MAZE, "--engine", "reference", "--seed", "x"], "argument --seed"),
        (["run", MAZE, "--listen", "garbage"], "argument --listen: not a Zenoh endpoint"),
        (["world", MAZE, "--listen", "garbage"], "argument --listen: not a Zenoh endpoint"),
        (
            ["agent", "--connect", "garbage", "--run", "r", "--robot", "0"],
            "argument --connect: not a Zenoh endpoint",
        ),
        (
            [
                *("agent", "--connect", "tcp/127.0.0.1:9", "--run", "r", "--robot", "0"),
                *("--key-file", "/nonexistent/robot_0.key"),
            ],
            "--key-file /nonexistent/robot_0.key: no such file",
        ),
        (
            # item 6: without a key an agent took a stranger's map and then waited for ever
            ["agent", "--connect", "tcp/127.0.0.1:9", "--run", "r", "--robot", "0"],
            "--key-file: required",
        ),
    ],
)
def test_bad_arguments_are_one_line_exit_2_and_nothing_written(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    words: str,
) -> None:
    monkeypatch.delenv("DSD_AGENT_KEY", raising=False)
    # issue 16, item 5: these used to end in a traceback (a ValueError from numpy, a Zenoh
    # error with Rust source paths, a FileNotFoundError)
    out = tmp_path / "out"
    args = argv + (["--out", str(out)] if argv[0] in ("run", "world") else [])
    try:
        code = main(args)
    except SystemExit as e:  # argparse
        code = e.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    assert code == 2, err
    assert words in err and "Traceback" not in err and ".rs:" not in err, err
    assert not out.exists()


@pytest.mark.slow
def test_a_world_whose_agents_never_come_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.agents.helpers import variant

    sc = variant(tmp_path, "maze", runtime={"join_timeout": 1})
    code = main(
        ["world", str(sc.file), "--listen", "tcp/127.0.0.1:0", "--out", str(tmp_path / "w")]
    )
    err = capsys.readouterr().err
    words = "only 0 of 4 agents joined within 1 s (runtime.join_timeout): 0, 1, 2, 3 never asked"
    assert code == 2 and words in err, err
    assert "Traceback" not in err and "ExceptionGroup" not in err


@pytest.mark.slow
def test_a_join_that_fails_in_the_agents_warm_up_says_why_and_what_to_change(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 38, item 1: on a busy machine the agents' warm-up outlasted the join timeout,
    and the error named neither the cause nor the fix. Here the warm-up takes 4 s, the join
    timeout 2 s."""
    import time

    import agents.robot
    from tests.agents.helpers import variant

    monkeypatch.setattr(agents.robot, "warm_up", lambda *args: time.sleep(4))
    sc = variant(tmp_path, "maze", runtime={"join_timeout": 2})
    code = main(["run", str(sc.file), "--out", str(tmp_path / "w")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "0, 1, 2, 3 got the map but had not said hello" in err, err
    assert "--set runtime.join_timeout=300" in err, err
    assert "Traceback" not in err, err


def test_a_map_image_that_is_a_folder_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 16, item 6: it said "does not exist"
    (tmp_path / "maps").mkdir()
    doc = {
        "name": "folder",
        "units": "m",
        "map": {"image": "maps", "resolution": 0.05},
        "robots": {"radius": 0.1, "positions": [[1.0, 1.0]]},
    }
    (tmp_path / "s.yaml").write_text(json.dumps(doc))
    code = main(["inspect", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "key 'map.image'" in err and "is a folder, not a file" in err, err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_the_readme_lists_every_command_and_option() -> None:
    # issue 11: the command list was written by hand in three places and had drifted (the
    # CLI's docstring named 5 of the 8 commands); now the parser is built from one list
    import argparse

    from agents.cli import COMMANDS

    text = (ROOT / "README.md").read_text()
    block = text[text.index("### Commands") :]
    block = block[: block.index("```", block.index("```") + 3)]
    for c in COMMANDS:
        assert f"dsd {c.name} " in block, c.name
        p = argparse.ArgumentParser()
        c.add(p)
        for opt in (o for a in p._actions for o in a.option_strings if o.startswith("--")):
            if opt != "--help":
                assert opt in block, (c.name, opt)


def test_watch_before_any_world_waits_then_says_what_it_waited_for(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # issue 15, item 3: it failed after about 30 s with a Rust source path in the error
    code = main(["watch", "--connect", "tcp/127.0.0.1:9", "--wait", "2"])
    out, err = capsys.readouterr()
    assert code == 2
    assert "waiting up to 2 s for a run on tcp/127.0.0.1:9" in out
    assert "no world listening on tcp/127.0.0.1:9 within 2 s" in err
    assert ".rs:" not in err and "Traceback" not in err


@pytest.mark.slow
def test_dsd_run_prints_the_endpoint_it_bound_and_its_run_id(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 15, item 3: with port 0 an observer had to guess the port and the run id
    import re

    out = tmp_path / "o"
    argv = ["run", MAZE, "--listen", "tcp/127.0.0.1:0", "--run-id", "seeme", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    m = re.search(r"world of run seeme listening on tcp/127\.0\.0\.1:(\d+) ", text)
    assert m is not None and int(m.group(1)) > 0, text
    assert f"dsd watch --connect tcp/127.0.0.1:{m.group(1)} --run seeme" in text
    # issue 38, item 9: where the wall time went, by part, the parts within the whole
    m = re.search(r"dsd: ([\d.]+) s in all: (.*)", text)
    assert m is not None, text
    parts = [float(x) for x in re.findall(r"([\d.]+) s [a-z]", m.group(2))]
    names = ("to start", "the map and world", "loading kernels", "the run", "figures", "the rest")
    assert all(n in m.group(2) for n in names), m.group(2)
    assert len(parts) == len(names) and sum(parts) <= float(m.group(1)) + 0.1 * len(parts)


def test_the_timing_line_names_each_part_and_what_came_before() -> None:
    from dsd.cli import process_age, timing_line

    age = process_age()
    assert age is not None and 0 < age < 24 * 3600  # this test's process started before it
    line = timing_line([("figures", 1.25)], started=0.5)
    assert line.startswith("dsd: ") and "0.5 s to start, 1.2 s figures" in line, line
    assert timing_line([("figures", 1.25)], started=None) == "dsd: wall time: 1.2 s figures"


def test_set_changes_a_key_through_the_strict_loader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 15, item 2: no way to change a parameter from the command line
    out = tmp_path / "o"
    base = ["run", MAZE, "--engine", "reference", "--out", str(out)]
    assert main([*base, "--set", "run.max_iterations=3", "--set", "metric.w1=20"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iterations"] == 3 and summary["outcome"] == "max_iterations"
    capsys.readouterr()
    for bad, words in (
        ("faults.los=0.1", "with --set faults.los: key 'faults.los': unknown key (did you mean"),
        ("metric.w1=-1", "with --set metric.w1: key 'metric.w1': must be > 0"),
        ("nothing", "--set 'nothing': give KEY=VALUE"),
        ("robots.radius=[1", "--set robots.radius: the value '[1' is not YAML"),
    ):
        code = main([*base, "--force", "--set", bad])
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, (bad, err)


def test_set_on_a_sweep_changes_every_run(tmp_path: Path) -> None:
    from dsd.sweep import load_sweep

    (tmp_path / "w.yaml").write_text(f"base: {MAZE}\naxes: {{faults.loss: [0.0, 0.1]}}\n")
    sw = load_sweep(tmp_path / "w.yaml", ["run.max_iterations=7"])
    assert [r.doc["run"]["max_iterations"] for r in sw.runs] == [7, 7]


def test_dsd_new_writes_a_scenario_that_runs_as_is(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 15, item 2: no template to start a scenario from
    assert main(["new", "demo", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "demo.yaml").read_text()
    assert text.count("#") > 20 and (tmp_path / "demo_map.png").exists()
    out = tmp_path / "run"
    assert (
        main(["run", str(tmp_path / "demo.yaml"), "--engine", "reference", "--out", str(out)]) == 0
    )
    assert json.loads((out / "summary.json").read_text())["outcome"] == "converged"
    ros = SCENARIOS / "maps" / "aws_small_warehouse.yaml"
    assert main(["new", "wh", "--map", str(ros), "--robots", "6", "--out", str(tmp_path)]) == 0
    sc = load_scenario(tmp_path / "wh.yaml")
    assert sc.n_robots == 6 and sc.map.ros
    capsys.readouterr()
    img = SCENARIOS / "maps" / "maze.png"
    for argv, words in (
        (["new", "m", "--map", str(img)], "--resolution: required for an image map"),
        (["new", "demo"], "demo.yaml: exists"),
    ):
        assert main([*argv, "--out", str(tmp_path)]) == 2
        assert words in capsys.readouterr().err


def test_dsd_new_puts_the_coverage_where_the_robots_can_go(tmp_path: Path) -> None:
    # a map with a small room no robot is placed in, at the frame's top left, and a large
    # one on the right: the density's peak used to sit at a fixed point of the frame (a
    # quarter in from the left, a quarter down), in the empty room
    from PIL import Image

    free = np.zeros((200, 400), np.uint8)
    free[10:190, 10:110] = 254  # the small room, 5 x 9 m
    free[10:190, 130:390] = 254  # the large one, 13 x 9 m
    Image.fromarray(free).save(tmp_path / "two.png")
    args = ["--resolution", "0.05", "--robots", "5", "--out", str(tmp_path)]
    assert main(["new", "two", "--map", str(tmp_path / "two.png"), *args]) == 0
    sc = load_scenario(tmp_path / "two.yaml")
    env = build_environment(sc)
    starts = env.centres(start_cells(sc, env))
    assert (starts[:, 0] > 6.5).all()  # every robot in the large room
    peak = np.unravel_index(int(np.argmax(env.density)), env.shape)
    assert env.free[peak] and (peak[1] + 0.5) * env.cell_size > 6.5  # and the peak too


@pytest.mark.slow
def test_a_fresh_install_runs_agents_as_processes(tmp_path: Path) -> None:
    """On an empty numba cache (a fresh install) the launcher compiles the kernels once
    before it starts the agent processes, which then load them. When each of the office's
    six agent processes compiled them itself, on 2 CPUs none had joined within the world's
    60 s join timeout and the run failed."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    cmd = [sys.executable, "-m", "agents.cli", "run", str(SCENARIOS / "paper_office.yaml")]
    got = subprocess.run(
        [*cmd, "--agents", "processes", "--out", str(tmp_path / "out")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert got.returncode == 0, got.stdout + got.stderr
    assert "outcome: converged" in got.stdout
    # the newcomer is told once, by the launcher; the agents found the kernels cached
    assert got.stderr.count("compiling the search kernels") == 1, got.stderr


def test_force_removes_what_the_previous_run_wrote_and_nothing_else(tmp_path: Path) -> None:
    # issue 38, item 5: --force left the previous run's PNGs and GIF beside a new summary
    from dsd.cli import prepare_out
    from dsd.results import RUN_FIGURES

    out = tmp_path / "out"
    out.mkdir()
    old = ["summary.json", "trajectories.csv", "final_poses.yaml", "deployment.gif"]
    for name in [*old, *RUN_FIGURES, "my_notes.txt"]:
        (out / name).write_text("x")
    prepare_out(out, force=True)
    assert sorted(p.name for p in out.iterdir()) == ["my_notes.txt"]


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_first_command_succeeds_on_a_fresh_install_of_a_busy_machine(tmp_path: Path) -> None:
    """Issue 38, item 1: the README's first command (``dsd run`` of the simple room, agents as
    tasks) on an empty numba cache, with four CPU-bound processes beside it on this 2-core
    machine, failed after 3 min: the agents compiled the kernels while the world's join
    timeout ran. Measured with the fix: 3 min 3 s, 71.6 s of CPU, exit 0."""
    import os
    import subprocess
    import sys

    from tests.test_readme import readme_commands

    first = readme_commands()[0].split("&&")[-1].split()
    assert first[0].endswith("dsd") and first[1] == "run"
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(4)]
    try:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
        got = subprocess.run(
            [sys.executable, "-m", "agents.cli", *first[1:-3], "--out", str(tmp_path / "out")],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=1100, check=False,
        )  # fmt: skip
    finally:
        for p in busy:
            p.kill()
            p.wait()
    assert got.returncode == 0, got.stdout + got.stderr
    assert "outcome: converged" in got.stdout


def test_figures_for_a_paper_as_pdf_and_svg(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 38, item 4: PNG only
    out = tmp_path / "o"
    argv = ["run", MAZE, "--engine", "reference", "--out", str(out), "--figures", "png,pdf,svg"]
    assert main(argv) == 0
    for stem in ("cost", "tessellation_initial", "tessellation_final", "trajectories"):
        assert (out / f"{stem}.png").stat().st_size > 0
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
        assert b"<svg" in (out / f"{stem}.svg").read_bytes()[:2000]
    with pytest.raises(SystemExit):
        main(["run", MAZE, "--figures", "tiff"])
    assert "formats are png, pdf, svg" in capsys.readouterr().err
