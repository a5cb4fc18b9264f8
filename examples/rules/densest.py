"""An example deployment rule of one's own (``dsd.rules``): climb the density, keeping clear.

Each robot steps to the neighbouring free cell of highest density whose centre keeps
``2 r + margin`` plus a step from every robot it knows, if that density is higher than its
own cell's; else it stays. Every step raises its robot's density, so each robot moves
finitely often and the run comes to rest. It is a baseline, not a coverage method: robots
gather on the density's peaks as close as the clearance lets them.

Run it (the whole registration is the last line of this file)::

    DSD_RULES=examples/rules/densest.py dsd run scenarios/paper_office.yaml --set method=densest
"""

from __future__ import annotations

import math

from dsd.rules import RuleView, register_rule


def densest(view: RuleView) -> tuple[int, int] | None:
    env, me = view.env, view.me
    clear = 2.0 * view.rule.radius + view.rule.margin + math.sqrt(2.0) * env.cell_size

    def free_of_others(cell: tuple[int, int]) -> bool:
        x, y = env.centre(cell)
        return all(
            math.hypot(x - px, y - py) >= clear + nb.uncertainty
            for nb in view.others
            for px, py in [nb.position or tuple(env.centre(nb.cell))]
        )

    here = float(env.density[me.cell])
    options = [c for c in env.neighbours(me.cell) if free_of_others(c)]
    if not options:
        return None
    best = max(options, key=lambda c: (float(env.density[c]), c))
    return best if float(env.density[best]) > here else None


register_rule("densest", densest, summary="example: climb the density, keeping clear of others")
