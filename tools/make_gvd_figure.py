"""Draw ``docs/figures/gvd_comb.png``: the GVD of a real map before and after the defaults of
``dsd`` 0.2 (separation = robot diameter, empty cycles filled), on the same crop.

    python tools/make_gvd_figure.py

The map is the Husky playpen (``scenarios/maps/playpen.yaml``), a 0.2 m robot, and a short
pruning length (0.5 m) that lets combs show: before, every step of a slanted wall keeps its
own bisector; after, they are gone and the roadmap follows the middle of the free space.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import ndimage as ndi

from dsd.gvd import compute_gvd
from dsd.gvd_quality import gvd_quality
from dsd.maps import load_ros_map

ROOT = Path(__file__).resolve().parent.parent
CROP = (slice(780, 980), slice(780, 980))  # rows, cols: a 10 x 10 m corner of the arena


def main() -> None:
    occ = load_ros_map(ROOT / "scenarios" / "maps" / "playpen.yaml")
    res = occ.resolution
    r_px = 0.2 / res
    prune = 0.5 / res
    runs = [
        (
            "before: separation = radius (4 px)",
            compute_gvd(
                occ.free,
                robot_radius_px=r_px,
                min_separation_px=r_px,
                prune_px=prune,
                fill_empty_cycles=False,
            ),
        ),
        (
            "after: separation = diameter (8 px), empty cycles filled",
            compute_gvd(occ.free, robot_radius_px=r_px, min_separation_px=2 * r_px, prune_px=prune),
        ),
    ]
    fig, axes = plt.subplots(1, 2, figsize=(12, 6.4))
    free = occ.free[CROP]
    h, w = free.shape
    extent = (0, w * res, 0, h * res)
    for ax, (title, g) in zip(axes, runs, strict=True):
        q = gvd_quality(g.mask[CROP], free, g.safe[CROP], resolution=res)
        ax.imshow(np.where(free, 1.0, 0.25), cmap="gray", vmin=0, vmax=1, extent=extent)
        mask = ndi.binary_dilation(g.mask[CROP], iterations=1)
        ax.imshow(
            np.ma.masked_where(~mask, mask), cmap="autumn", extent=extent, interpolation="nearest"
        )
        gi = g.mask[CROP].astype(int)
        deg = ndi.convolve(gi, np.ones((3, 3), int), mode="constant") - gi
        er, ec = np.nonzero(g.mask[CROP] & (deg == 1))
        ax.plot(
            (ec + 0.5) * res,
            (h - er - 0.5) * res,
            "o",
            ms=5,
            mfc="none",
            mec="blue",
            label=f"end points ({er.size})",
        )
        ax.set_title(
            f"{title}\n{q.spurs} spurs, {q.empty_cycles} empty cycles, GVD {q.length_m:.0f} m",
            fontsize=10,
        )
        ax.set_xlabel("x (m, crop)")
        ax.set_ylabel("y (m, crop)")
        ax.plot([], [], "-", color="red", lw=2, label="GVD")
        ax.plot([], [], "s", color="0.25", label="obstacle or unknown")
        ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    fig.suptitle("GVD of a real map (Husky playpen, 0.05 m/px, 0.2 m robot, 0.5 m pruning)")
    out = ROOT / "docs" / "figures" / "gvd_comb.png"
    fig.savefig(out, dpi=110, bbox_inches="tight")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
