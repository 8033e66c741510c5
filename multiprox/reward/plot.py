"""Picture of the proxemic cost for one robot (like the paper's Figure 2): the social cost map
M, the normalised robot kernel K over the FOV Omega, and their product K*M whose sum is C.

Uses ``matplotlib.figure.Figure`` directly (no pyplot), so it works headless (Agg).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["fov_boundary", "plot_costmap"]


def fov_boundary(fov_range: float, fov_angle: float, n: int = 256) -> np.ndarray:
    """(P, 2) polyline of the FOV border: an arc of radius fov_range over the aperture
    (centred on +x), closed through the robot when the aperture is below 360 deg."""
    if fov_angle >= 2 * math.pi - 1e-12:
        th = np.linspace(-math.pi, math.pi, n)
        return np.stack([fov_range * np.cos(th), fov_range * np.sin(th)], 1)
    th = np.linspace(-fov_angle / 2, fov_angle / 2, n)
    arc = np.stack([fov_range * np.cos(th), fov_range * np.sin(th)], 1)
    return np.vstack([[0.0, 0.0], arc, [0.0, 0.0]])


def _draw(ax, maps, img, title, cmap, human_xy, mask, label, edge="white"):
    x = maps["x"]
    h = x[1] - x[0] if len(x) > 1 else 1.0
    ext = (x[0] - h / 2, x[-1] + h / 2, x[0] - h / 2, x[-1] + h / 2)
    im = ax.imshow(img, origin="lower", extent=ext, cmap=cmap, interpolation="nearest")
    b = fov_boundary(maps["fov_range"], maps["fov_angle"])
    ax.plot(b[:, 0], b[:, 1], color=edge, lw=1.2, ls="--", label="FOV boundary")
    ax.plot([0], [0], marker=(3, 0, -90), color="red", ms=10, ls="none", label="robot (+x)")
    if human_xy is not None:
        hx = np.asarray(human_xy, dtype=float).reshape(-1, 2)
        m = np.ones(len(hx), bool) if mask is None else np.asarray(mask, bool).reshape(-1)
        if m.any():
            ax.scatter(hx[m, 0], hx[m, 1], s=25, c="cyan", edgecolors="k", label="detected")
        if (~m).any():
            ax.scatter(hx[~m, 0], hx[~m, 1], s=25, c="none", edgecolors="cyan",
                       label="not detected")  # fmt: skip
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel("x (m, robot frame)")
    ax.set_ylabel("y (m)")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label=label)


def plot_costmap(maps: dict, ax=None, human_xy=None, mask=None):
    """Draw the maps returned by :func:`multiprox.reward.proxemic.proxemic_maps`.

    With ``ax=None`` a new 3-panel figure is made (M, K, K*M) and returned; with an axes
    given, M is drawn there with K as contour lines and the FOV boundary (an overlay), and
    that axes' figure is returned.  ``human_xy`` (H, 2) / ``mask`` (H,) mark the humans.
    """
    M, K = maps["M"], maps["K"]
    C = maps["C"]
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(15, 4.6), layout="constrained")
        axes = fig.subplots(1, 3)
        _draw(axes[0], maps, M, "social cost map M = 1 - exp(-sum phi_j)", "viridis",
              human_xy, mask, "M")  # fmt: skip
        Kimg = np.where(maps["omega"], K, np.nan)
        _draw(axes[1], maps, Kimg, "robot kernel K on the FOV (sum = 1)", "magma",
              human_xy, mask, "K", edge="black")  # fmt: skip
        _draw(axes[2], maps, np.where(maps["omega"], K * M, np.nan),
              f"K * M  (C = sum = {C:.4f})", "inferno", human_xy, mask, "K*M",
              edge="black")  # fmt: skip
        axes[0].legend(loc="lower left", fontsize=7, framealpha=0.6)
        return fig
    _draw(ax, maps, M, f"M with kernel K contours (C = {C:.4f})", "viridis", human_xy, mask, "M")
    x = maps["x"]
    Kimg = np.where(maps["omega"], K, np.nan)
    if np.isfinite(Kimg).any():
        ax.contour(x, x, Kimg, levels=5, colors="orange", linewidths=0.8)
    return ax.figure
