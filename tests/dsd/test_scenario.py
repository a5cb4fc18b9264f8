from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from dsd import ScenarioError, build_environment, load_scenario, start_cells
from tests.conftest import SCENARIOS

BASE = {
    "name": "t",
    "units": "cells",
    "map": {"image": "room.png", "resolution": 0.05},
    "density": {"kind": "gaussian", "amplitude": 2, "center": [5, 5], "variance": 4},
    "robots": {"radius": 0.1, "positions": [[3, 3], [6, 6]]},
}


@pytest.fixture
def scen(tmp_path: Path, png):  # type: ignore[no-untyped-def]
    import numpy as np

    free = np.zeros((100, 120), bool)
    free[2:98, 2:118] = True
    png(free, "room.png")

    def write(doc: object, text: str | None = None) -> Path:
        p = tmp_path / "s.yaml"
        p.write_text(text if text is not None else yaml.safe_dump(doc))
        return p

    return write


def deep(d: dict, path: str, value: object) -> dict:
    import copy

    out = copy.deepcopy(d)
    cur = out
    keys = path.split(".")
    for k in keys[:-1]:
        cur = cur[k]
    if value is ...:
        del cur[keys[-1]]
    else:
        cur[keys[-1]] = value
    return out


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load_and_build(path: Path) -> None:
    sc = load_scenario(path)
    env = build_environment(sc)
    cells = start_cells(sc, env)
    assert len(cells) == sc.n_robots
    assert env.vgvd.any() and env.free.sum() > env.vgvd.sum()


def test_paper_scenarios_match_the_paper_setup() -> None:
    room = load_scenario(SCENARIOS / "paper_simple_room.yaml")
    env = build_environment(room)
    assert env.occupancy is not None and env.occupancy.shape == (582, 728)
    assert env.shape == (59, 73)  # 72.8 x 58.2 cells, partial cells padded
    assert room.n_robots == 5
    g = room.density.density
    assert (g.amplitude, g.x0, g.y0) == (7, 67, 54)  # type: ignore[union-attr]
    assert g.sigma_x == pytest.approx(30**0.5)  # type: ignore[union-attr]
    office = load_scenario(SCENARIOS / "paper_office.yaml")
    eo = build_environment(office)
    assert eo.shape == (120, 80) and eo.cell_size == pytest.approx(0.5)
    cells = start_cells(office, eo)
    assert len(cells) == 6 and not all(eo.vgvd[c] for c in cells)


def test_good_minimal_scenario(scen) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario(scen(BASE))
    assert sc.map.path.name == "room.png" and sc.map.path.is_absolute()
    assert sc.run.max_iterations == 500 and sc.metric.w1 == 10.0


@pytest.mark.parametrize(
    ("path", "value", "key", "match"),
    [
        ("robots.radius", "big", "robots.radius", "must be a number"),
        ("robots.radius", -1, "robots.radius", "must be >"),
        ("robots.radius", float("nan"), "robots.radius", "finite"),
        ("robots.radius", 1e300, "robots.radius", "out of range"),
        ("robots.radius", True, "robots.radius", "must be a number"),
        ("map.image", "nope.png", "map.image", "does not exist"),
        ("map.resolution", ..., "map.resolution", "missing required key"),
        ("units", "feet", "units", "one of"),
        ("density.kind", "gausian", "density.kind", "did you mean 'gaussian'"),
        ("density.center", [1], "density.center", "pair"),
        ("robots.positions", [], "robots.positions", "non-empty"),
        ("robots.positions", [[1, "a"]], "robots.positions[0][1]", "number"),
        ("metric", {"w1": 1, "w2": 2}, "metric.w1", "at least w2"),
        ("run", {"max_iteration": 5}, "run.max_iteration", "did you mean 'max_iterations'"),
        ("grid", {"cell_px": 2.5}, "grid.cell_px", "whole number"),
        ("robots.margin", -0.1, "robots.margin", ">="),
        ("map", [1, 2], "map", "mapping"),
    ],
)
def test_bad_values_name_file_and_key(
    scen,
    path: str,
    value: object,
    key: str,  # type: ignore[no-untyped-def]
    match: str,
) -> None:
    p = scen(deep(BASE, path, value))
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(p)
    assert err.value.key == key
    assert str(p) in str(err.value) and f"key '{key}'" in str(err.value)


def test_unknown_top_level_key_suggests(scen) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ScenarioError, match="did you mean 'robots'") as err:
        load_scenario(scen({**BASE, "robot": {}}))
    assert err.value.key == "robot"


def test_duplicate_key_and_bad_yaml(scen) -> None:  # type: ignore[no-untyped-def]
    text = yaml.safe_dump(BASE) + "units: m\n"
    with pytest.raises(ScenarioError, match="duplicate key 'units'"):
        load_scenario(scen(None, text))
    with pytest.raises(ScenarioError, match="invalid YAML"):
        load_scenario(scen(None, "map: [1, 2\n"))
    with pytest.raises(ScenarioError, match="must be a mapping"):
        load_scenario(scen(None, "- 1\n- 2\n"))


def test_missing_file() -> None:
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario("/nonexistent/scenario.yaml")


def test_robot_inside_an_obstacle_names_its_key(scen) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario(scen(deep(BASE, "robots.positions", [[3, 3], [0.1, 0.1]])))
    env = build_environment(sc)
    with pytest.raises(ScenarioError, match="not free") as err:
        start_cells(sc, env)
    assert err.value.key == "robots.positions[1]"


def test_overlapping_robots_rejected(scen) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario(scen(deep(BASE, "robots.positions", [[3, 3], [3.2, 3.3]])))
    with pytest.raises(ScenarioError, match="overlaps"):
        start_cells(sc, build_environment(sc))


def test_robot_too_big_for_the_map(scen) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario(scen(deep(BASE, "robots.radius", 5.0)))
    with pytest.raises(ScenarioError, match="can hold a robot") as err:
        build_environment(sc)
    assert err.value.key == "robots.radius"


def test_zero_density_rejected(scen) -> None:  # type: ignore[no-untyped-def]
    sc = load_scenario(scen(deep(BASE, "density", {"kind": "uniform", "value": 0})))
    with pytest.raises(ScenarioError, match="zero on every free cell"):
        build_environment(sc)


def test_a_density_with_no_mass_on_the_map_is_refused(tmp_path: Path) -> None:
    # issue 16, item 6: a centre at (-50, -50) cells used to run, with H* about 1e-22
    from tests.agents.helpers import variant

    sc = variant(
        tmp_path,
        "paper_simple_room",
        density={"kind": "gaussian", "amplitude": 7, "center": [-50, -50], "variance": 30},
    )
    with pytest.raises(ScenarioError, match=r"key 'density'.*no mass on the map"):
        build_environment(sc)


def test_declared_sections_have_one_default_and_one_range(tmp_path: Path) -> None:
    # issue 11: a default was written in the dataclass and again in the reader; now the
    # reader takes the dataclass's, and the JSON Schema comes from the same declaration
    from dsd.scenario import GridSpec, GvdSpec, MetricSpec, RunSpec, RuntimeSpec
    from dsd.schema import Section, read_spec, spec_schema

    for cls in (GridSpec, GvdSpec, MetricSpec, RunSpec, RuntimeSpec):
        assert read_spec(Section({}, None, "x"), cls) == cls()
        schema = spec_schema(cls)
        for name, prop in schema["properties"].items():
            assert prop["default"] == getattr(cls(), name)
            bad = prop.get("maximum", prop.get("anyOf", [{}])[0].get("maximum"))
            if bad is not None:  # one past the declared range is refused by the reader
                with pytest.raises(ScenarioError, match=f"x.{name}"):
                    read_spec(Section({name: bad * 2 + 1}, None, "x"), cls)


@pytest.mark.parametrize("value", [True, 1, 0, False])
def test_scenario_and_sweep_read_booleans_alike(tmp_path: Path, value: object) -> None:
    # issue 11: the sweep loader refused 0 and 1, the scenario loader took them
    from dsd.sweep import load_sweep

    (tmp_path / "s.yaml").write_text(
        (SCENARIOS / "maze.yaml").read_text().replace("maps/", f"{SCENARIOS / 'maps'}/")
        + f"faults: {{line_of_sight: {json.dumps(value)}}}\n"
    )
    assert load_scenario(tmp_path / "s.yaml").faults.line_of_sight is bool(value)
    (tmp_path / "w.yaml").write_text(f"base: s.yaml\nbaseline: {json.dumps(value)}\n")
    assert load_sweep(tmp_path / "w.yaml").baseline is bool(value)
