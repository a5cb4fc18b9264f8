"""The Zenoh adapter on real loopback sessions."""

from __future__ import annotations

import time

from agents.transport import open_bus


def _until(cond, timeout: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_heard_follows_the_subscribers_anywhere_on_the_network() -> None:
    router = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    try:
        client = open_bus(mode="client", connect=router.locators())
        try:
            key = "dsd/t1/state"
            assert not router.heard(key)  # nobody listens: a publication can be skipped
            got: list[bytes] = []
            sub = client.subscribe("dsd/*/state", lambda k, b: got.append(b))
            assert _until(lambda: router.heard(key))  # a remote subscriber counts
            assert not router.heard("dsd/t1/other")
            router.publish(key, b"x")
            assert _until(lambda: got == [b"x"])
            sub.undeclare()
            assert _until(lambda: not router.heard(key))
        finally:
            client.close()
    finally:
        router.close()


def test_an_inline_subscription_takes_this_sessions_publications_on_the_publishers_thread() -> None:
    """Agents as tasks share the world's session: what one publishes is handed to the
    other's callback in the publishing thread, in order (no thread hop per message), and a
    publication from another session still arrives, on one of Zenoh's threads."""
    import threading

    router = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    try:
        got: list[tuple[bytes, int]] = []
        router.subscribe(
            "dsd/t2/up/*", lambda k, b: got.append((b, threading.get_ident())), inline=True
        )
        for i in range(50):
            router.publish("dsd/t2/up/1", bytes([i]))
        me = threading.get_ident()
        assert got == [(bytes([i]), me) for i in range(50)]  # delivered before put returned
        client = open_bus(mode="client", connect=router.locators())
        try:
            assert _until(lambda: client.heard("dsd/t2/up/2"))
            client.publish("dsd/t2/up/2", b"far")
            assert _until(lambda: len(got) == 51)
            assert got[-1][0] == b"far" and got[-1][1] != me
        finally:
            client.close()
    finally:
        router.close()
