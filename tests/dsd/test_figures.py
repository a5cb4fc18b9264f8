"""What the figures draw: colours that cannot be mistaken for the map's own marks."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_rgb

from dsd.plotting import _palette

GVD_RED = (0.85, 0.05, 0.05)  # dsd.plotting._background
DENSITY_ORANGE = to_rgb("darkorange")


def test_no_robot_is_drawn_in_the_gvds_red_or_the_densitys_orange() -> None:
    # issue 38, item 4: robot 3 was tab10's red, the GVD's colour
    for n in (1, 4, 8, 9, 16, 40):
        pal = _palette(n)[:, :3]
        assert len(pal) == n
        for mark in (GVD_RED, DENSITY_ORANGE):
            assert np.linalg.norm(pal - np.array(mark), axis=1).min() > 0.25, (n, mark)
