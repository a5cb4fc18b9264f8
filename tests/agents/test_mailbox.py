"""The mailbox between the bus's threads and the asyncio loop."""

from __future__ import annotations

import asyncio
import threading

import pytest

from agents.mailbox import Mailbox


@pytest.mark.asyncio
async def test_a_put_from_the_loops_own_thread_or_another_wakes_the_waiting_consumer() -> None:
    loop = asyncio.get_running_loop()
    box: Mailbox[int] = Mailbox(loop, maxlen=3)
    waiting = asyncio.ensure_future(box.get_all(5.0))
    await asyncio.sleep(0)
    box.put(1)  # the loop's thread (an inline subscription): no wake-up through the selector
    box.put(2)
    assert await asyncio.wait_for(waiting, 1.0) == [1, 2]
    waiting = asyncio.ensure_future(box.get_all(5.0))
    await asyncio.sleep(0)
    t = threading.Thread(target=lambda: [box.put(i) for i in range(3, 8)])
    t.start()
    t.join()
    assert await asyncio.wait_for(waiting, 1.0) == [5, 6, 7]  # bounded: the oldest dropped
    assert (box.received, box.dropped, box.high_water) == (7, 2, 3)
    assert await box.get_all(0) == []
