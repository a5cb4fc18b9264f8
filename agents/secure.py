"""``dsd secure``: Zenoh configurations for a run with user/password authentication and
access control, so that the network itself enforces who may say what.

It writes, into one folder:

- ``credentials.txt`` (mode 0600): one ``user:password`` line per robot and the observer;
- ``world.json5``: the world's router checks every client's credentials against it and
  applies an access-control list that denies everything not listed;
- ``robot_<i>.json5``: robot ``i``'s user and password; the list lets robot ``i`` publish
  only on ``dsd/*/up/<i>``, hold only the token ``dsd/*/alive/<i>``, subscribe only to
  ``dsd/*/down/<i>``, query the map and watch the world's token — so an agent cannot
  publish as another robot or as the world, and a peer without credentials cannot connect;
- ``observer.json5``: a ``dsd watch`` that may only read ``state``, the map and the world's
  token.

Pass them with ``--zenoh-config`` to ``dsd world`` / ``dsd agent`` / ``dsd watch``. For TLS,
add the ``transport/link/tls`` section of the Zenoh documentation to the same files.
This sits under the per-robot message keys of :mod:`agents.auth`, which hold even on an
open network; the two together keep a stranger from even reaching the run.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import Any

from . import keys
from .auth import write_private

__all__ = ["write_secure_configs"]

_PUB = ["put", "delete"]
A = keys.ANY_RUN  # the rules hold for every run


def _rule(rid: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    }


def _robot_rules(i: int) -> list[dict[str, Any]]:
    return [
        _rule(f"r{i}_out", _PUB, "ingress", [keys.up(A, i)]),
        _rule(f"r{i}_token", ["liveliness_token"], "ingress", [keys.alive(A, i)]),
        _rule(f"r{i}_sub", ["declare_subscriber"], "ingress", [keys.down(A, i)]),
        _rule(f"r{i}_query", ["query"], "ingress", [keys.env(A)]),
        _rule(
            f"r{i}_watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [keys.world_alive(A)],
        ),
        _rule(f"r{i}_in", ["put"], "egress", [keys.down(A, i)]),
        # the world's subscription to up/* must reach the agent, or its session would see
        # no subscriber for up/<i> and drop its own puts (writer-side filtering)
        _rule(f"r{i}_upsub", ["declare_subscriber"], "egress", [keys.up_all(A)]),
        _rule(f"r{i}_reply", ["reply"], "egress", [keys.env(A)]),
        _rule(f"r{i}_world", ["liveliness_token"], "egress", [keys.world_alive(A)]),
    ]


def _observer_rules() -> list[dict[str, Any]]:
    return [
        _rule("obs_sub", ["declare_subscriber"], "ingress", [keys.state(A)]),
        _rule("obs_query", ["query"], "ingress", [keys.env(A)]),
        _rule(
            "obs_watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [keys.world_alive(A)],
        ),
        _rule("obs_state", ["put"], "egress", [keys.state(A)]),
        _rule("obs_reply", ["reply"], "egress", [keys.env(A)]),
        _rule("obs_world", ["liveliness_token"], "egress", [keys.world_alive(A)]),
    ]


def write_secure_configs(out: Path, n_robots: int) -> dict[str, Path]:
    """Write the files described in the module docstring; returns them by name."""
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    users = {"world": secrets.token_urlsafe(18), "observer": secrets.token_urlsafe(18)}
    users.update({f"robot{i}": secrets.token_urlsafe(18) for i in range(n_robots)})
    creds = write_private(out / "credentials.txt", "".join(f"{u}:{p}\n" for u, p in users.items()))
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for i in range(n_robots):
        rr = _robot_rules(i)
        rules += rr
        subjects.append({"id": f"robot{i}", "usernames": [f"robot{i}"]})
        policies.append(
            {"id": f"p_robot{i}", "rules": [r["id"] for r in rr], "subjects": [f"robot{i}"]}
        )
    ob = _observer_rules()
    rules += ob
    subjects.append({"id": "observer", "usernames": ["observer"]})
    policies.append({"id": "p_observer", "rules": [r["id"] for r in ob], "subjects": ["observer"]})
    world = {
        "transport": {
            "auth": {
                "usrpwd": {
                    "user": "world",
                    "password": users["world"],
                    "dictionary_file": str(creds.resolve()),
                }
            }
        },
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        },
    }
    files = {
        "credentials": creds,
        "world": write_private(out / "world.json5", json.dumps(world, indent=2)),
    }
    for user, pw in users.items():
        if user == "world":
            continue
        name = f"robot_{user[5:]}" if user.startswith("robot") else user
        cfg = {"transport": {"auth": {"usrpwd": {"user": user, "password": pw}}}}
        files[name] = write_private(out / f"{name}.json5", json.dumps(cfg, indent=2))
    return files
