"""The Zenoh adapter: the only module that imports zenoh.

Facts this module is built around (zenoh-python 1.10, measured on this kind of machine):

* callbacks run on Zenoh's threads; they must not block or call Zenoh, so every callback
  here only hands bytes to the caller's function (the runtime passes a Mailbox ``put``);
* a callback subscriber, queryable or liveliness subscriber whose session is never closed
  hangs the interpreter at exit — :meth:`ZenohBus.close` undeclares everything and closes the
  session, and the runtime always calls it;
* a forked process with an open session hangs: agent processes are spawned, never forked;
* multicast scouting is off and nothing listens beyond what the caller asks for (default
  loopback, port chosen by the OS); the actual listening endpoint is read back from the
  session's admin space;
* ``transport/link/tx/lease`` 1000 ms makes a frozen peer's liveliness vanish in about a
  second (a killed one is seen in milliseconds).
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import zenoh

from dsd.errors import DsdError
from dsd.limits import MAX_TEXT_BYTES, regular_file

from .bus import Handle, QueryHandler

__all__ = ["TransportError", "ZenohBus", "open_bus"]

Mode = Literal["peer", "client", "router"]


class TransportError(DsdError):
    """The Zenoh session could not be opened or used."""


_RUST_WHERE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_message(err: BaseException) -> str:
    """Zenoh's error text without the Rust source paths it carries (``at /root/...rs:86``)."""
    return _RUST_WHERE.sub("", str(err)).strip()


def load_config(config_file: Path) -> zenoh.Config:
    """A Zenoh configuration file, checked to be a regular file of at most
    ``MAX_TEXT_BYTES`` before Zenoh reads it (``/dev/zero`` took Zenoh 4.2 GiB)."""
    regular_file(
        config_file,
        max_bytes=MAX_TEXT_BYTES,
        error=TransportError,
        what=f"--zenoh-config {config_file}",
    )
    try:
        return zenoh.Config.from_file(str(config_file))
    except Exception as err:
        raise TransportError(
            f"{config_file}: not a valid Zenoh configuration ({zenoh_message(err)})"
        ) from err


def sets_identity(config_file: Path) -> bool:
    """Whether a Zenoh configuration file gives a user (``transport/auth/usrpwd``) or turns
    on access control: then it is one party's, not to be handed to others."""
    cfg = load_config(config_file)
    user = cfg.get_json("transport/auth/usrpwd/user")
    acl = cfg.get_json("access_control/enabled")
    return user not in (None, "null", '""') or acl == "true"


def endpoint_problem(endpoint: str) -> str | None:
    """What is wrong with a Zenoh endpoint, in one line (no Zenoh internals), or None."""
    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
    except zenoh.ZError:
        return (
            "not a Zenoh endpoint; give <protocol>/<address>, e.g. tcp/127.0.0.1:7447 "
            "(port 0 picks a free one)"
        )
    return None


def _config(
    mode: Mode, listen: list[str], connect: list[str], config_file: Path | None, lease_ms: int
) -> zenoh.Config:
    cfg = load_config(config_file) if config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    for what, endpoints in (("listen", listen), ("connect", connect)):
        for e in endpoints:
            bad = endpoint_problem(e)
            if bad:
                raise TransportError(f"--{what} {e}: {bad}")
        if what == "listen" or endpoints or config_file is None:
            # a file's own connect endpoints stay unless overridden (its listen ones never:
            # every agent would try to bind them)
            cfg.insert_json5(f"{what}/endpoints", json.dumps(endpoints))
    # multicast scouting stays off unless the file turns it on (get_json gives "null" for a
    # key the file does not set)
    if config_file is None or cfg.get_json("scouting/multicast/enabled") in (None, "null"):
        cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/delay", "0")
    cfg.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    cfg.insert_json5("transport/link/tx/keep_alive", "4")
    cfg.insert_json5("adminspace/enabled", "true")
    if mode == "client":
        # keep retrying to reach the world; a run does not start before it is up
        cfg.insert_json5("connect/timeout_ms", "-1" if not connect else "30000")
    return cfg


class _Decl:
    def __init__(self, obj: Any, owner: ZenohBus) -> None:
        self._obj = obj
        self._owner = owner

    def undeclare(self) -> None:
        obj, self._obj = self._obj, None
        if obj is not None:
            self._owner._forget(self)
            try:
                obj.undeclare()
            except Exception:  # already gone with a closed session
                pass


class ZenohBus:
    """A :class:`agents.bus.Bus` over one Zenoh session."""

    def __init__(self, session: zenoh.Session, *, connects: bool = False) -> None:
        self.session = session
        self.connects = connects  # whether it was told to connect to other Zenoh nodes
        self._decls: list[_Decl] = []
        self._lock = threading.Lock()
        self._pubs: dict[str, Any] = {}
        self._heard: dict[str, list[bool]] = {}
        self.closed = False

    # -- bookkeeping --------------------------------------------------------------------
    def _keep(self, obj: Any) -> _Decl:
        d = _Decl(obj, self)
        with self._lock:
            self._decls.append(d)
        return d

    def _forget(self, d: _Decl) -> None:
        with self._lock:
            if d in self._decls:
                self._decls.remove(d)

    # -- Bus ----------------------------------------------------------------------------
    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._pubs[key] = pub
        return pub

    def publish(self, key: str, payload: bytes) -> None:
        self._publisher(key).put(payload)

    def heard(self, key: str) -> bool:
        # Zenoh's matching status (subscribers anywhere the routers know of, not only
        # local), kept up to date by a matching listener: asking Zenoh each time cost
        # 27 us, and the world asks at every sample
        flag = self._heard.get(key)
        if flag is None:
            pub = self._publisher(key)
            flag = [False]

            def changed(status: Any) -> None:  # Zenoh's thread
                flag[0] = bool(status.matching)

            self._keep(pub.declare_matching_listener(changed))  # before the first reading,
            flag[0] = bool(pub.matching_status.matching)  # so that no change falls between
            self._heard[key] = flag
        return flag[0]

    def subscribe(
        self, key: str, on_sample: Callable[[str, bytes], None], *, inline: bool = False
    ) -> Handle:
        def cb(sample: zenoh.Sample) -> None:
            on_sample(str(sample.key_expr), sample.payload.to_bytes())

        if not inline:
            return self._keep(self.session.declare_subscriber(key, cb))
        handler: Any
        try:
            handler = zenoh.handlers.Callback(cb, indirect=False)
        except TypeError:  # a Zenoh without the (unstable) option: its own thread, as before
            handler = cb
        return self._keep(self.session.declare_subscriber(key, handler))

    def serve(self, key: str, on_query: QueryHandler) -> Handle:
        def cb(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else None
            qkey = str(query.key_expr)

            def reply(data: bytes) -> None:
                try:
                    query.reply(qkey, data)
                finally:
                    query.drop()

            on_query(qkey, payload, reply)

        return self._keep(self.session.declare_queryable(key, cb))

    def query(
        self,
        key: str,
        *,
        timeout: float,
        payload: bytes | None = None,
        accept: Callable[[bytes], bool] | None = None,
    ) -> list[bytes]:
        # Every queryable's every reply, unconsolidated: Zenoh's default consolidation keeps
        # one reply per key expression, the latest, so a stranger's queryable answering a
        # little after the world's hid the world's answer from every agent (issue 34)
        out = []
        replies = self.session.get(
            key,
            timeout=timeout,
            payload=payload,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for rep in replies:
            if rep.ok is not None:
                data = rep.ok.payload.to_bytes()
                out.append(data)
                if accept is not None and accept(data):
                    break  # a queryable that never answers cannot hold the caller
        return out

    def token(self, key: str) -> Handle:
        return self._keep(self.session.liveliness().declare_token(key))

    def tokens(self, key: str, *, timeout: float) -> list[str]:
        return [
            str(rep.ok.key_expr)
            for rep in self.session.liveliness().get(key, timeout=timeout)
            if rep.ok is not None
        ]

    def watch_tokens(
        self, key: str, on_join: Callable[[str], None], on_leave: Callable[[str], None]
    ) -> Handle:
        def cb(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                on_join(k)
            else:
                on_leave(k)

        return self._keep(self.session.liveliness().declare_subscriber(key, cb, history=True))

    def close(self) -> None:
        """Undeclare everything, then close the session (idempotent)."""
        if self.closed:
            return
        self.closed = True
        with self._lock:
            decls = list(reversed(self._decls))
        for d in decls:
            d.undeclare()
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        self._pubs.clear()
        self.session.close()

    # -- extras ---------------------------------------------------------------------------
    def locators(self) -> list[str]:
        """Endpoints this session listens on (from its admin space)."""
        zid = str(self.session.zid())
        for sel in (f"@/{zid}/router", f"@/{zid}/peer"):
            for rep in self.session.get(sel, timeout=2.0):
                if rep.ok is not None:
                    info = json.loads(rep.ok.payload.to_bytes())
                    return [str(x) for x in info.get("locators", [])]
        return []

    def zid(self) -> str:
        return str(self.session.zid())

    def wait_linked(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until a session told to connect somewhere has a link
        (``zenoh.open`` may return before); True at once for one that connects nowhere."""
        deadline = time.monotonic() + timeout
        while self.connects:
            info = self.session.info
            if list(info.routers_zid()) or list(info.peers_zid()):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True


def open_bus(
    *,
    mode: Mode,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
    lease_ms: int = 1000,
    connect_timeout_ms: int | None = None,
) -> ZenohBus:
    """Open a Zenoh session (scouting off; loopback unless told otherwise)."""
    cfg = _config(mode, list(listen or []), list(connect or []), config_file, lease_ms)
    if connect_timeout_ms is not None:
        cfg.insert_json5("connect/timeout_ms", str(int(connect_timeout_ms)))
    try:
        connects = cfg.get_json("connect/endpoints") not in ("[]", "null", None)
        return ZenohBus(zenoh.open(cfg), connects=connects)
    except Exception as err:
        where = ", ".join(listen or connect or []) or "no endpoint"
        raise TransportError(
            f"cannot open a Zenoh {mode} session ({where}): {zenoh_message(err)}"
        ) from err
