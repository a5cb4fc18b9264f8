"""Bad input never hangs, never eats memory, never ends in a traceback (issue 34, item 6).

Each case is something a user (or a stranger handing a user a file) can give: a FIFO or a
link to ``/dev/zero`` where a file is read, an image whose header claims more pixels than
memory holds, a map that would need gigabytes of cells, a resolution that overflows, robot
counts in the billions, a numba cache nobody can write. Each must end in one line naming the
file, key or flag, exit 2, and nothing written.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml

from agents.cli import main
from dsd.limits import MAX_CELLS, MAX_MAP_PIXELS, MAX_ROBOTS
from tests.conftest import ROOT, SCENARIOS

ROOM = SCENARIOS / "paper_simple_room.yaml"
AGENT = ["agent", "--connect", "tcp/127.0.0.1:9", "--run", "r1"]


def _one_line(argv: list[str], capsys: pytest.CaptureFixture[str], words: str) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    assert words in err and "Traceback" not in err, (argv, err)
    assert len(err.strip().splitlines()) == 1, err


def _scenario(tmp: Path, **changes: object) -> Path:
    """The simple room with ``map`` keys changed, its image path made absolute."""
    doc = yaml.safe_load(ROOM.read_text())
    doc["map"]["image"] = str((SCENARIOS / doc["map"]["image"]).resolve())
    for k, v in changes.items():
        section, key = k.split("__")
        doc.setdefault(section, {})[key] = v
    p = tmp / "scenario.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    p = tmp_path / "pipe"
    os.mkfifo(p)
    return p


@pytest.fixture
def zero(tmp_path: Path) -> Path:
    p = tmp_path / "zero"
    p.symlink_to("/dev/zero")
    return p


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["fifo", "zero"])
def test_a_fifo_or_dev_zero_where_a_file_is_read_is_refused_unread(
    kind: str, request: pytest.FixtureRequest, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad: Path = request.getfixturevalue(kind)
    what = "FIFO" if kind == "fifo" else "device"
    out = tmp_path / "out"
    _one_line(["run", str(bad), "--out", str(out)], capsys, f"{bad}: is a {what}")
    _one_line(["inspect", str(bad), "--out", str(out)], capsys, f"{bad}: is a {what}")
    _one_line([*AGENT, "--robot", "0", "--key-file", str(bad)], capsys, f"--key-file {bad}: is")
    keys = tmp_path / "keys"
    keys.mkdir()
    (keys / "robot_0.key").write_text("00" * 32)
    (keys / "robot_1.key").symlink_to(bad)
    _one_line([*AGENT, "--robots", "0-1", "--keys", str(keys)], capsys, "robot_1.key: is")
    _one_line(
        ["run", str(ROOM), "--zenoh-config", str(bad), "--out", str(out)],
        capsys,
        f"--zenoh-config {bad}: is",
    )
    _one_line(
        ["run", str(_scenario(tmp_path, map__image=str(bad))), "--out", str(out)], capsys, "is"
    )
    assert not out.exists()


def _png_header(width: int, height: int) -> bytes:
    """A PNG of one IHDR chunk (and an empty image): what Pillow reads before decoding."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    "name, data",
    [
        ("huge.pgm", b"P5\n100000 100000\n255\n" + bytes(64)),  # claims 10^10 pixels
        ("bomb.png", _png_header(20_000, 20_000)),  # past Pillow's own bomb limit
        ("large.png", _png_header(9_000, 9_000)),  # past ours, below Pillow's
    ],
    ids=["pgm-header", "png-bomb", "png-large"],
)
def test_an_image_claiming_too_many_pixels_is_refused_before_it_is_decoded(
    name: str, data: bytes, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    img = tmp_path / name
    img.write_bytes(data)
    sc = _scenario(tmp_path, map__image=str(img))
    out = tmp_path / "out"
    _one_line(["inspect", str(sc), "--out", str(out)], capsys, f"more than the {MAX_MAP_PIXELS}")
    assert not out.exists()


@pytest.mark.timeout(120)
def test_a_map_that_would_need_too_many_cells_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    img = tmp_path / "big.pgm"
    w, h = 5100, 5000  # 25.5 M pixels, one cell each
    img.write_bytes(b"P5\n%d %d\n255\n" % (w, h) + b"\xfe" * (w * h))
    sc = _scenario(tmp_path, map__image=str(img), grid__cell_px=1)
    _one_line(["inspect", str(sc), "--out", str(tmp_path / "o")], capsys, f"{MAX_CELLS} allowed")


def test_a_resolution_that_overflows_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for res in (1.0e-300, 1e-7):
        sc = _scenario(tmp_path, map__resolution=res)
        _one_line(["inspect", str(sc), "--out", str(tmp_path / "o")], capsys, "map.resolution")


def test_robot_counts_have_an_upper_bound(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _one_line([*AGENT, "--robots", "0-999999999"], capsys, f"below {MAX_ROBOTS}")
    out = tmp_path / "secure"
    _one_line(["secure", "--robots", "1000000", "--out", str(out)], capsys, f"{MAX_ROBOTS}")
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("unshare"), reason="needs root for a mount namespace"
)
def test_an_unwritable_numba_cache_is_one_line_and_dsd_still_runs(tmp_path: Path) -> None:
    """numba used to raise at import ("cannot cache function ...: no locator available")
    for a user who could write neither beside the installed package nor in a cache folder.
    In a mount namespace of its own (nothing outside changes), the package's folder is made
    read-only, which binds root too, and the cache folders point at nothing writable."""
    pkg = ROOT / "dsd"
    script = (
        "import dsd; sc = dsd.load_scenario('scenarios/maze.yaml'); "
        "print('cells', int(dsd.build_environment(sc).free.sum()))"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(HOME="/proc/none", XDG_CACHE_HOME="/proc/none")
    res = subprocess.run(
        [
            *("unshare", "--mount", "--propagation", "private", "sh", "-c"),
            f'mount --bind "{pkg}" "{pkg}" && mount -o remount,bind,ro "{pkg}" && '
            f'exec "{sys.executable}" -c "{script}"',
        ],
        capture_output=True,
        text=True,
        timeout=280,
        cwd=ROOT,
        env=env,
    )
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert "numba cannot write its cache" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert res.stdout.startswith("cells "), res.stdout


@pytest.mark.timeout(30)
def test_a_sweep_folder_whose_summary_is_a_fifo_is_a_run_to_do_again(
    tmp_path: Path, fifo: Path
) -> None:
    """A sweep resumes from its folder: what it reads there is bounded like any input."""
    from agents.experiment import _finished

    run = tmp_path / "runs" / "r0"
    run.mkdir(parents=True)
    (run / "summary.json").symlink_to(fifo)
    assert _finished(run) is None
    (run / "summary.json").unlink()
    (run / "summary.json").write_text('{"finished": true, "H": [1.0]}')
    assert _finished(run) == {"finished": True, "H": [1.0]}
