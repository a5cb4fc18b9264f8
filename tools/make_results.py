"""Regenerate docs/results.md and docs/figures/: the paper's figures and the method comparison.

    .venv/bin/python tools/make_results.py

For both paper scenarios: H* against iteration (the paper's Figs. 3a and 4c), the
tessellation at the first and last iteration (Figs. 3b, 3c, 4a) and the trajectories
(Fig. 4b), from the reference engine. For every shipped scenario: the convergence measures
under both gradient forms and the three dead-band rules, and the three methods side by side
(``dsd compare``); the paper's two scenarios from starts drawn as the paper describes them.
Takes about five minutes on two cores.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsd import load_scenario, run_scenario_reference, tessellate  # noqa: E402
from dsd.build import build_environment, check_starts, start_cells  # noqa: E402
from dsd.cli import reference_runner  # noqa: E402
from dsd.compare import compare_methods, write_compare  # noqa: E402

SCENARIOS = [
    "paper_simple_room",
    "paper_office",
    "depot",
    "maze",
    "narrow_corridor",
    "aws_small_warehouse",
    "playpen",
]
PAPER = {"paper_simple_room": (65, "3"), "paper_office": (50, "4")}
FIGS = ("cost.png", "tessellation_initial.png", "tessellation_final.png", "trajectories.png")
TAIL = 50  # the paper's rule never rests: its H* is the mean of its last TAIL iterations


def _num(v: object) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def convergence_table() -> list[str]:
    """Per scenario, gradient and dead-band: where the run ends and how fast it gets there."""
    head = (
        "| scenario | gradient | dead-band | at rest after (iterations) | H* at the end "
        "| vs the paper's rule | within 1 % from | within 0.1 % from | lower bound "
        "| rest / bound |"
    )
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in SCENARIOS:
        ends: dict[tuple[str, str], float] = {}
        rows = []
        for grad in ("line17", "eq12"):
            for db in ("repartition", "descent", "none"):
                sets = [f"run.gradient={grad}", f"run.deadband={db}"]
                s, _run, _env = run_scenario_reference(
                    load_scenario(ROOT / "scenarios" / f"{name}.yaml", sets), None
                )
                c = s.extra["convergence"]
                end = float(s.H[-1]) if db != "none" else sum(s.H[-TAIL:]) / len(s.H[-TAIL:])
                ends[(grad, db)] = end
                rows.append((grad, db, s, c, end))
        for grad, db, s, c, end in rows:
            vs = end / ends[(grad, "none")]
            lines.append(
                f"| {name} | {grad} | {db} | "
                f"{_num(c['to_rest']) if s.converged else 'never (' + s.outcome + ')'} | "
                f"{end:.4g}{'' if db != 'none' else f' (mean of the last {TAIL})'} | "
                f"{vs:.3f} | {_num(c['to_1pct'])} | {_num(c['to_0.1pct'])} | "
                f"{c['lower_bound_steps']} | {_num(c['ratio'])} |"
            )
    return lines


VARIANTS = 8  # paper-like start placements per paper scenario


def _positions(env, cells: list[tuple[int, int]]) -> list[list[float]]:
    """``robots.positions`` in cells (origin lower-left) of the centres of ``cells``."""
    R = env.shape[0]
    return [[c + 0.5, R - 1 - r + 0.5] for r, c in cells]


def _free_near(env, rng, centre: tuple[int, int], lo: float, hi: float) -> tuple[int, int] | None:
    """A random free cell between ``lo`` and ``hi`` cells from ``centre``."""
    free = np.argwhere(env.free)
    d = np.hypot(free[:, 0] - centre[0], free[:, 1] - centre[1])
    ok = free[(d >= lo) & (d <= hi)]
    if not len(ok):
        return None
    r, c = ok[rng.integers(len(ok))]
    return int(r), int(c)


def office_like(env, rng) -> list[tuple[int, int]] | None:
    """The paper's office start (Sect. 6): "three groups with two robots in each one. They
    start their movement from three different parts of the map"; "some of the robots are on
    the GVD and others are not". Parts: the three thirds of the map's long side; in each a
    random free cell, and its partner 2-4 cells from it; kept when at least one robot is on
    the VGVD and one is off it."""
    R = env.shape[0]
    cells: list[tuple[int, int]] = []
    for third in range(3):
        band = np.argwhere(env.free[third * R // 3 : (third + 1) * R // 3])
        r, c = band[rng.integers(len(band))]
        first = (int(r) + third * R // 3, int(c))
        partner = _free_near(env, rng, first, 2.0, 4.0)
        if partner is None:
            return None
        cells += [first, partner]
    on = [bool(env.vgvd[c]) for c in cells]
    return cells if any(on) and not all(on) else None


def room_like(env, rng) -> list[tuple[int, int]] | None:
    """The paper's simple-room start (Sect. 6, Fig. 3b): "at the beginning, two robots have
    a large Voronoi region when other robots do not have it". Three robots within 6 cells of
    a random free cell, two more anywhere; kept when, in the first tessellation, the two
    largest cells hold at least 80 % of the free cells and none of the other three 10 %."""
    centre = _free_near(env, rng, (env.shape[0] // 2, env.shape[1] // 2), 0.0, 1e9)
    if centre is None:
        return None
    cells = [centre]
    while len(cells) < 3:
        c = _free_near(env, rng, centre, 2.0, 6.0)
        if c is None:
            return None
        cells.append(c)
    while len(cells) < 5:
        c = _free_near(env, rng, centre, 15.0, 1e9)
        if c is None:
            return None
        cells.append(c)
    owner = tessellate(env, cells).owner
    sizes = np.sort(np.bincount(owner[owner >= 0], minlength=5))[::-1] / int(env.free.sum())
    return cells if sizes[:2].sum() >= 0.8 and sizes[2] < 0.1 else None


PAPER_LIKE = {"paper_office": office_like, "paper_simple_room": room_like}


def paper_like_table() -> list[str]:
    """The paper's two scenarios from start placements drawn as the paper describes them."""
    head = (
        "| scenario | variant | H* at the end | vs the paper's rule | at rest after "
        "| within 1 % from | within 0.1 % from | lower bound | the paper |"
    )
    lines = [head, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    commands = []
    for name, draw in PAPER_LIKE.items():
        base = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        env = build_environment(base)
        rng = np.random.default_rng(2026)
        found: list[list[tuple[int, int]]] = []
        while len(found) < VARIANTS:
            cells = draw(env, rng)
            if cells is None or len(set(cells)) < len(cells):
                continue
            starts = tuple(("cell", (float(r), float(c))) for r, c in cells)
            sc = dataclasses.replace(base, robots=dataclasses.replace(base.robots, starts=starts))
            if check_starts(sc, env)[1]:
                continue  # discs overlap
            found.append(cells)
            pos = _positions(env, cells)
            again = load_scenario(ROOT / "scenarios" / f"{name}.yaml", [f"robots.positions={pos}"])
            assert start_cells(again, env) == cells, "the printed positions must give the cells"
            s, _run, _env = run_scenario_reference(sc, None)
            paper = dataclasses.replace(sc, run=dataclasses.replace(sc.run, deadband="none"))
            p, _run, _env = run_scenario_reference(paper, None)
            c = s.extra["convergence"]
            rest = _num(c["to_rest"]) if s.converged else f"never ({s.outcome})"
            vs = s.H[-1] / (sum(p.H[-TAIL:]) / len(p.H[-TAIL:]))
            lines.append(
                f"| {name} | {len(found)} | {s.H[-1]:.4g} | {vs:.3f} | {rest} | "
                f"{_num(c['to_1pct'])} | {_num(c['to_0.1pct'])} | {c['lower_bound_steps']} | "
                f"{PAPER[name][0]} |"
            )
            commands.append(
                f"dsd run scenarios/{name}.yaml --set 'robots.positions={pos}'  # {name} "
                f"variant {len(found)}"
            )
    return [*lines, "", "```", *commands, "```"]


def main() -> int:
    docs = ROOT / "docs"
    figs = docs / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    parts = [
        "# Results",
        "",
        "Regenerate with `.venv/bin/python tools/make_results.py` (reference engine, "
        "synchronous rounds with perfect information; the Zenoh runtime's lockstep clock "
        "reproduces these runs exactly).",
        "",
        "## The paper's experiments",
        "",
    ]
    tables = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as td:
        for name in SCENARIOS:
            sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
            out = Path(td) / name
            rows = compare_methods(sc, out, reference_runner(True))
            table = write_compare(out, sc, rows, "iterations")
            gvd = next(r for r in rows if r["method"] == "gvd")
            others = [r for r in rows if r["method"] != "gvd"]
            best_other = max(r["min_clearance_m"] for r in others)
            cost = gvd["H_final_geodesic"] / min(r["H_final_geodesic"] for r in others)
            rel = "ties with" if gvd["min_clearance_m"] == best_other else "against at most"
            note = (
                " Every method must cross the 0.75 m single-file corridor, and half its width "
                "bounds their min clearance; gvd's mean clearance is the largest."
                if name == "narrow_corridor"
                else ""
            )
            tables.append(
                f"### `{name}`\n\n{table}\n\n"
                f"gvd's min clearance {gvd['min_clearance_m']:.3g} m {rel} "
                f"{best_other:.3g} m for the others; its H* ratio under the common geodesic "
                f"metric is {cost:.2f} against the best other method (lower is better: the "
                f"price of its clearance in coverage).{note}\n"
            )
            if name in PAPER:
                paper_iters, fig = PAPER[name]
                for f in FIGS:
                    shutil.copy(out / "gvd" / f, figs / f"{name}_{f}")
                parts += [
                    f"### `{name}` (the paper's Fig. {fig})",
                    "",
                    f"At rest after **{gvd['time_to_converge']} iterations** (the paper: "
                    f"{paper_iters}). The paper gives neither its maps nor W1, W2, the robot "
                    "radius or the start positions, so the counts cannot be matched one to one.",
                    "",
                    f"![H* against iteration](figures/{name}_cost.png)",
                    "",
                    f"![first tessellation](figures/{name}_tessellation_initial.png)"
                    f" ![last tessellation](figures/{name}_tessellation_final.png)",
                    "",
                    f"![trajectories](figures/{name}_trajectories.png)",
                    "",
                ]
            print(f"{name}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    parts += [
        "## Convergence: the dead-band, the paper's rule and the two gradients",
        "",
        "Reference engine, every shipped scenario. `repartition` is the default dead-band (a "
        "robot rests once its line-25 step lowers neither its own cell's cost nor, the cells "
        "re-drawn, H*; README, item 7); `descent` rests once the step does not lower its own "
        "cell's cost; `none` is the paper's rule, "
        f"which never rests (its H* here is the mean of its last {TAIL} iterations, and the "
        "measures are for its whole run). `line17` and `eq12` are the two gradients the paper "
        "gives (README, item 6). *vs the paper's rule*: H* at the end over the paper's rule's, "
        "same gradient (below 1: better coverage). *within 1 % from*: the first iteration "
        "from which H* stays within 1 % of its end value (what a plot of H* shows as "
        "converged); *lower bound*: the longest start-to-end walk of a robot in grid steps "
        "(no run can rest sooner); *rest / bound*: how far from that the run is. The paper "
        "read 65 (simple room) and 50 (office) iterations off its plots of H*.",
        "",
        *convergence_table(),
        "",
        "## The paper's two experiments from starts like the paper's",
        "",
        'The paper gives no start positions, only words. *Office*: "three groups with two '
        "robots in each one. They start their movement from three different parts of the "
        'map" and "some of the robots are on the GVD and others are not": here, in each '
        "third of the map's long side a random free cell and a partner 2-4 cells from it, kept "
        'when at least one robot is on the VGVD and one off it. *Simple room*: "at the '
        'beginning, two robots have a large Voronoi region when other robots do not have it": '
        "here three robots within 6 cells of a random free cell and two more at least 15 cells "
        "from it, kept when the two largest first cells hold at least 80 % of the free cells "
        f"and the third less than 10 %. {VARIANTS} placements each (numpy seed 2026, "
        "`tools/make_results.py`), the default rule and gradient; *vs the paper's rule* is "
        f"against the mean H* of the paper's rule over its last {TAIL} iterations from the "
        "same start. The paper's 65 and 50 iterations are read off its plots of H*, which is "
        "what *within 1 % from* measures. Each line of the block below runs one variant.",
        "",
        *paper_like_table(),
        "",
        "## What safety buys: the three methods",
        "",
        "`gvd` is the paper's method; `geodesic` is geodesic Voronoi coverage without the GVD "
        "(W1 = W2, no roadmap); `euclidean` is Lloyd's method with Euclidean distance, robots "
        "kept in free cells. Clearance is from a robot's centre to the nearest obstacle. "
        "H (geodesic) scores every method's final positions with plain shortest paths in "
        "metres, so the H* values are comparable (lower is better). `dsd compare SCENARIO` makes "
        "one of these tables.",
        "",
        *tables,
    ]
    (docs / "results.md").write_text("\n".join(parts) + "\n", encoding="utf-8")
    print(f"wrote {docs / 'results.md'} and {figs}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
