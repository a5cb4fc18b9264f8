"""Message tags (agents.auth): the documented construction, byte for byte."""

from __future__ import annotations

import hashlib
import hmac

from agents.auth import TAG_BYTES, robot_key, seal, unseal


def test_keys_and_tags_are_the_documented_functions() -> None:
    secret = bytes(range(32))
    key = robot_key(secret, 3)
    assert key == hmac.new(secret, b"dsd-robot-3", hashlib.sha256).digest()
    topic, body = "dsd/r1/up/3", b"\x82\xa1v\x01\xa1t\xa5hello"
    sealed = seal(key, topic, body)
    want = hashlib.blake2b(topic.encode() + b"\0" + body, key=key, digest_size=16).digest()
    assert sealed == body + want and TAG_BYTES == 16
    # a known answer, for implementations in other languages (libsodium crypto_generichash)
    assert sealed[-16:].hex() == "2cda82efb12a548eda494c78cc22b67c"
    assert unseal(key, topic, sealed) == body
    assert unseal(key, "dsd/r1/up/4", sealed) is None  # bound to its key expression
    assert unseal(robot_key(secret, 4), topic, sealed) is None
    assert unseal(key, topic, sealed[:-1] + bytes([sealed[-1] ^ 1])) is None
