"""Regenerate docs/results.md and docs/figures/: the paper's figures and the method comparison.

    .venv/bin/python tools/make_results.py

For both paper scenarios: H* against iteration (the paper's Figs. 3a and 4c), the
tessellation at the first and last iteration (Figs. 3b, 3c, 4a) and the trajectories
(Fig. 4b), from the reference engine. For every shipped scenario: the convergence measures
under both gradient forms and both dead-band rules, and the three methods side by side
(``dsd compare``). Takes about two minutes on two cores.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsd import load_scenario, run_scenario_reference  # noqa: E402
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
            for db in ("descent", "none"):
                sets = [f"run.gradient={grad}", f"run.deadband={db}"]
                s, _run, _env = run_scenario_reference(
                    load_scenario(ROOT / "scenarios" / f"{name}.yaml", sets), None
                )
                c = s.extra["convergence"]
                end = float(s.H[-1]) if db == "descent" else sum(s.H[-TAIL:]) / len(s.H[-TAIL:])
                ends[(grad, db)] = end
                rows.append((grad, db, s, c, end))
        for grad, db, s, c, end in rows:
            vs = end / ends[(grad, "none")]
            lines.append(
                f"| {name} | {grad} | {db} | "
                f"{_num(c['to_rest']) if s.converged else 'never (' + s.outcome + ')'} | "
                f"{end:.4g}{'' if db == 'descent' else f' (mean of the last {TAIL})'} | "
                f"{vs:.3f} | {_num(c['to_1pct'])} | {_num(c['to_0.1pct'])} | "
                f"{c['lower_bound_steps']} | {_num(c['ratio'])} |"
            )
    return lines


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
        "Reference engine, every shipped scenario. `descent` is the default dead-band (a "
        "robot moves only if the step lowers its own cell's cost); `none` is the paper's rule, "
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
