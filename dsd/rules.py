"""A deployment rule of one's own, in one file, named in a scenario (issue 37, item 2).

A rule is a function from what one robot knows to the cell it wants next::

    # my_rule.py
    from dsd.rules import RuleView, register_rule

    def densest(view: RuleView):
        here = view.env.density[view.me.cell]
        best = max(view.env.neighbours(view.me.cell), key=lambda c: view.env.density[c])
        return best if view.env.density[best] > here else None

    register_rule("densest", densest, summary="climb the density")

and runs with ``method: densest`` in a scenario and ``DSD_RULES=my_rule.py`` in the
environment (several files: separated by ``os.pathsep``; :func:`dsd.methods.load_rules`),
unchanged in the reference engine, over Zenoh under every clock (agents started by the
launcher inherit ``DSD_RULES``; an agent on another machine needs it set there too), in
sweeps and in the stress battery.

**What a rule sees** (:class:`RuleView`): the environment the method decides on (free cells,
roadmap, density, weights, ``neighbours(cell)``, ``centre(cell)``), the robot itself and
every robot it knows (:class:`~dsd.decision.RobotView`: id, cell, position, and how far it
may have moved since it was heard from), and the decision rule's parameters (radius, margin,
deadband). **What it returns**: one of ``env.neighbours(me.cell)`` to step to, or None to
stay. **What the engines guarantee**: the step goes through the collision rule and the right
of way of :mod:`dsd.decision` (safety never rests on the rule: a step that could bring two
discs closer than ``2 r`` is held back, mode ``blocked``) and the robot gives way as any
robot does; the answer is re-used while no cell the rule was given changes (decide from
cells; a position read is as of the last cell change); a rule's robots are not asked to rest
on the VGVD (``roadmap=True`` asks it) and H* is measured with the paper's metric. A rule
must be a pure function of what it is given (the same view, the same cell): lockstep then
equals the reference byte for byte. It reads every robot it is given, so under scoped
delivery its robots hear every robot.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .decision import STEPS, DecisionRule, RobotView, _Plan
from .environment import Environment
from .errors import GraphError
from .methods import MethodSpec, register_method

__all__ = ["RuleView", "StepRule", "register_rule"]


@dataclass(frozen=True)
class RuleView:
    """What a rule is given for one robot's decision (module docstring)."""

    env: Environment
    me: RobotView
    others: Sequence[RobotView]
    rule: DecisionRule


#: a rule: the cell to step to (a neighbour of the robot's cell), or None to stay
StepRule = Callable[[RuleView], "tuple[int, int] | None"]


def register_rule(
    name: str,
    rule: StepRule,
    *,
    summary: str,
    roadmap: bool = False,
    decision_env: Callable[[Environment], Environment] | None = None,
) -> MethodSpec:
    """Make ``rule`` the method ``name`` (``method: name`` in a scenario).

    ``roadmap``: its robots come to rest on the VGVD (what "converged" then asks of them);
    ``decision_env``: the environment its robots decide on, from the true one (default: the
    true one)."""

    def plan(
        env: Environment, me: RobotView, others: Sequence[RobotView], dr: DecisionRule
    ) -> _Plan:
        step = rule(RuleView(env, me, tuple(others), dr))
        if step is None:
            return _Plan(None, "rest", None, None, 0)
        try:
            cell = (int(step[0]), int(step[1]))
        except (TypeError, ValueError, IndexError):
            raise GraphError(f"rule {name!r} returned {step!r}, not a cell or None") from None
        if cell not in env.neighbours(me.cell):
            raise GraphError(
                f"rule {name!r} asked robot {me.id} to step from {me.cell} to {cell}, which is "
                "not one of its free neighbouring cells (env.neighbours)"
            )
        return _Plan(cell, "gradient", cell, None, 0)

    if name in STEPS or name == "roadmap":
        raise ValueError(f"a step rule named {name!r} is already registered")
    spec = register_method(
        MethodSpec(
            name,
            summary,
            decision_env or (lambda env: env),
            step=name,
            roadmap=roadmap,
            cells_label=f"each robot's cell on the GVD metric ({name})",
        )
    )
    STEPS[name] = plan
    return spec
