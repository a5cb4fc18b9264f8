"""Key expressions are parsed strictly: a key is robot i's only if it is exactly robot i's."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from agents import keys


def test_only_the_canonical_spelling_names_a_robot() -> None:
    run = "r1"
    assert keys.robot_of(keys.alive(run, 3), run=run, kind="alive") == 3
    assert keys.robot_of(keys.up(run, 0), run=run, kind="up") == 0
    for bad in (
        "dsd/r1/alive/03",  # leading zero
        "dsd/r1/alive/٣",  # an Arabic-Indic digit three
        "dsd/r1/alive/+3",
        "dsd/r1/alive/ 3",
        "dsd/r1/alive/3\n",
        "dsd/r1/alive/3/x",  # one segment too many
        "dsd/alive/3",  # one too few
        "dsd/r2/alive/3",  # another run
        "dsd/r1/up/3",  # another kind
        "dsd/r1/alive/1000000000",  # 10 digits
        "xyz/r1/alive/3",
        "",
    ):
        assert keys.robot_of(bad, run=run, kind="alive") is None, bad
    assert keys.parse_robot_id("3") == 3 and keys.parse_robot_id("٣") is None


@settings(max_examples=3000, deadline=None)
@given(
    st.one_of(
        st.text(max_size=40),
        st.builds(
            lambda run, kind, tail: f"dsd/{run}/{kind}/{tail}",
            st.sampled_from(["r1", "r2", "*"]),
            st.sampled_from(["up", "down", "alive", "world", "Up"]),
            st.text(alphabet="0123456789٣０+- /\n", max_size=12),
        ),
    )
)
def test_fuzz_robot_of_accepts_exactly_the_keys_it_builds(key: str) -> None:
    for kind, build in (("up", keys.up), ("down", keys.down), ("alive", keys.alive)):
        rid = keys.robot_of(key, run="r1", kind=kind)
        if rid is not None:
            assert key == build("r1", rid)
        else:
            assert not any(key == build("r1", i) for i in range(12))
