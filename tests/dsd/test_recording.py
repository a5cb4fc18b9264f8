"""MCAP recordings for Foxglove, read back with the mcap reader."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import pytest

from dsd.recording import TOPICS
from tests.conftest import SCENARIOS

mcap_reader = pytest.importorskip("mcap.reader")
mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder")


class _JsonDecoder:
    """The mcap reader's decoder factory interface, for the JSON channels."""

    def decoder_for(self, message_encoding: str, schema: object) -> object:
        return json.loads if message_encoding == "json" else None


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """Schema name per topic, and every decoded message per topic with its log time."""
    with path.open("rb") as f:
        r = mcap_reader.make_reader(
            f, decoder_factories=[mcap_protobuf.DecoderFactory(), _JsonDecoder()]
        )
        summary = r.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        msgs: dict[str, list[tuple[int, object]]] = {}
        for _schema, channel, message, decoded in r.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return schemas, msgs


def _trajectories(folder: Path) -> dict[tuple[int, int], tuple[float, float]]:
    with (folder / "trajectories.csv").open() as f:
        return {
            (int(r["iteration"]), int(r["robot"])): (float(r["x"]), float(r["y"]))
            for r in csv.DictReader(f)
        }


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "zenoh"])
def test_a_run_recorded_as_mcap_reads_back(tmp_path: Path, engine: str) -> None:
    from agents.cli import main

    out = tmp_path / "run"
    before = time.time()
    argv = ["run", str(SCENARIOS / "maze.yaml"), "--engine", engine, "--out", str(out)]
    assert main([*argv, "--mcap", str(tmp_path / "run.mcap")]) == 0
    schemas, msgs = _read(tmp_path / "run.mcap")
    assert set(schemas) == set(TOPICS)
    assert schemas["/map"] == schemas["/gvd"] == schemas["/tessellation"] == "foxglove.Grid"
    assert schemas["/robots"] == "foxglove.SceneUpdate"
    assert schemas["/robots/poses"] == "foxglove.PosesInFrame"
    assert schemas["/metrics"] == "dsd.Metrics"
    summary = json.loads((out / "summary.json").read_text())
    samples = len(summary["H"])
    assert len(msgs["/map"]) == len(msgs["/gvd"]) == 1
    assert len(msgs["/robots"]) == len(msgs["/robots/poses"]) == len(msgs["/metrics"]) == samples
    assert 1 <= len(msgs["/tessellation"]) <= samples  # only when the cells change
    assert [m["H"] for _, m in msgs["/metrics"]] == summary["H"]
    # iteration k at k seconds after the run started, on the wall clock (issue 38, item 3:
    # the timeline started at 1970-01-01)
    t0 = msgs["/robots/poses"][0][0]
    assert abs(t0 / 1e9 - before) < 300
    assert [t - t0 for t, _ in msgs["/robots/poses"]] == [k * 10**9 for k in range(samples)]
    with (tmp_path / "run.mcap").open("rb") as f:
        records = {m.name: m.metadata for m in mcap_reader.make_reader(f).iter_metadata()}
    meta = records["dsd"]
    assert meta["scenario"] == "maze" and meta["seed"] == str(summary["seed"])
    assert meta["dsd_version"] not in ("", "unknown") and meta["outcome"] == summary["outcome"]
    traj = _trajectories(out)
    k = samples // 2
    _, poses = msgs["/robots/poses"][k]
    for robot, pose in enumerate(poses.poses):  # type: ignore[attr-defined]
        x, y = traj[(k, robot)]
        assert (pose.position.x, pose.position.y) == pytest.approx((x, y), abs=1e-6)
    grid = msgs["/map"][0][1]
    assert [f.name for f in grid.fields] == ["occupied", "vgvd", "density"]  # type: ignore[attr-defined]
    modes = [m["modes"] for _, m in msgs["/decisions"]]
    assert modes and all(len(ms) == 4 for ms in modes) and "gradient" in modes[0]


def test_the_shipped_foxglove_layout_is_made_from_the_topics_it_shows() -> None:
    # issue 38, item 3: no Foxglove layout shipped
    from dsd.recording import LAYOUT_FILE, layout_json

    assert LAYOUT_FILE.read_text() == layout_json(), "regenerate it: see docs/runtime.md"
    doc = json.loads(LAYOUT_FILE.read_text())
    assert doc["version"] == 1
    text = json.dumps(doc)
    shown = {t for t in TOPICS if f'"{t}' in text}  # a topic, or a path into one
    assert shown == set(TOPICS) - {"/robots/poses"}  # the discs show where robots are


def test_a_recording_carries_the_density_as_it_changes(tmp_path: Path) -> None:
    # issue 36: /map again at every change of the world, with the density then in force
    import numpy as np
    import yaml

    from agents.cli import main

    doc = yaml.safe_load((SCENARIOS / "paper_simple_room.yaml").read_text())
    doc["map"]["image"] = str((SCENARIOS / doc["map"]["image"]).resolve())
    still, moved = dict(doc["density"]), {**doc["density"], "center": [10, 10]}
    doc["density"]["schedule"] = [
        {"at": 30, "density": moved},
        {"at": 60, "density": still},
    ]
    p = tmp_path / "room.yaml"
    p.write_text(yaml.safe_dump(doc))
    argv = ["run", str(p), "--engine", "reference", "--out", str(tmp_path / "run")]
    assert main([*argv, "--mcap", str(tmp_path / "run.mcap")]) == 0
    _, msgs = _read(tmp_path / "run.mcap")
    t0 = msgs["/robots/poses"][0][0]
    assert [(t - t0) // 10**9 for t, _ in msgs["/map"]] == [0, 30, 60]
    assert len(msgs["/gvd"]) == 1  # the roadmap did not change

    def peak(grid) -> tuple[int, int]:  # type: ignore[no-untyped-def]
        field = next(f for f in grid.fields if f.name == "density")
        vals = np.frombuffer(grid.data, np.uint8).reshape(-1, grid.cell_stride)
        phi = vals[:, field.offset : field.offset + 4].copy().view(np.float32).ravel()
        k = int(np.argmax(phi))
        return divmod(k, grid.column_count)

    first, second, third = (peak(g) for _, g in msgs["/map"])
    assert first == third != second


def test_a_recording_carries_the_map_as_it_changes(tmp_path: Path) -> None:
    # issue 36: /map and /gvd again when a door closes and when it opens
    import numpy as np

    from agents.cli import main

    out = tmp_path / "run"
    argv = ["run", str(SCENARIOS / "door_closes.yaml"), "--engine", "reference", "--out", str(out)]
    assert main([*argv, "--mcap", str(tmp_path / "run.mcap")]) == 0
    _, msgs = _read(tmp_path / "run.mcap")
    t0 = msgs["/robots/poses"][0][0]
    assert [(t - t0) // 10**9 for t, _ in msgs["/map"]] == [0, 30, 160]
    assert [(t - t0) // 10**9 for t, _ in msgs["/gvd"]] == [0, 30, 160]

    def occupied(grid) -> np.ndarray:  # type: ignore[no-untyped-def]
        field = next(f for f in grid.fields if f.name == "occupied")
        vals = np.frombuffer(grid.data, np.uint8).reshape(-1, grid.cell_stride)
        return vals[:, field.offset].copy()

    before, shut, opened = (occupied(g) for _, g in msgs["/map"])
    assert (shut > before).sum() > 0 and np.array_equal(before, opened)
