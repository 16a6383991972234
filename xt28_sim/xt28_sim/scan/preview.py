"""PNG preview of a DEM: hillshaded colour-by-height, far nodes greyed, slope statistics in the title."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from xt28_sim.dem import Dem
from xt28_sim.files import write_atomically
from xt28_sim.scan.patches import patch_stats


def write_preview(dem: Dem, path: str | Path, title: str = "", max_pixels: int = 1000) -> Path:
    """Write a PNG of ``dem`` to ``path`` (atomically: no partial file on failure).

    The grid is strided down to at most ``max_pixels`` a side.  The title holds
    ``title``, the mean/p90 slope [deg], roughness, relief [m] and far-node share.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LightSource

    path = Path(path)
    stats = dem.stats or patch_stats(dem)
    step = max(1, int(np.ceil(max(dem.heights.shape) / max_pixels)))
    h = dem.heights[::step, ::step]
    res = dem.resolution_m * step
    rgb = LightSource(azdeg=315, altdeg=45).shade(
        h, cmap=plt.get_cmap("terrain"), vert_exag=1.0, dx=res, dy=res, blend_mode="soft"
    )
    if dem.far_mask is not None:
        far = np.asarray(dem.far_mask)[::step, ::step]
        rgb[far, :3] = 0.55 * rgb[far, :3] + 0.45 * 0.5
    rows, cols = dem.heights.shape
    x0, y0 = 0.0, 0.0
    extent = (x0, x0 + (cols - 1) * dem.resolution_m, y0, y0 + (rows - 1) * dem.resolution_m)
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * rows / max(cols, 1) + 0.6), dpi=110)
    try:
        ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest")
        sm = plt.cm.ScalarMappable(cmap="terrain", norm=plt.Normalize(h.min(), h.max()))
        fig.colorbar(sm, ax=ax, shrink=0.8, label="height [m]")
        ax.set_xlabel("x from the DEM origin [m] (east)")
        ax.set_ylabel("y [m] (north)")
        head = f"{title}\n" if title else ""
        ax.set_title(
            f"{head}slope mean {stats['slope_mean_deg']:.1f}°, p90 {stats['slope_p90_deg']:.1f}°; "
            f"roughness {stats['roughness_m']:.2f} m; relief {stats['relief_m']:.1f} m; "
            f"far {100 * stats['far_fraction']:.1f} %",
            fontsize=8,
        )
        write_atomically(path, lambda f: fig.savefig(f, format="png", bbox_inches="tight"))
    finally:
        plt.close(fig)
    return path
