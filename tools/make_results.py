"""Regenerate docs/results.md and docs/figures/: the paper's figures and the method comparison.

    .venv/bin/python tools/make_results.py

For both paper scenarios: H* against iteration (the paper's Figs. 3a and 4c), the
tessellation at the first and last iteration (Figs. 3b, 3c, 4a) and the trajectories
(Fig. 4b), from the reference engine. For every shipped scenario: the three methods side by
side (``dsd compare``). Takes about a minute on two cores.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsd import load_scenario  # noqa: E402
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
