"""lambda C against distance for one detected human: docs/img/rp_cost_vs_distance.png.

    python docs/img/make_rp_distance.py

The paper's setting (360 deg FOV, 5 m range, 0.1 m cells, sigma_r = R / 1.5, lambda = 15), the
default radii (robot 0.3 m, human 0.3 m): one human at surface distance d (centre distance
d + 0.6 m) straight ahead and at a 45 deg bearing; it is detected while d <= 5 m. The numbers
quoted in docs/rewards.md are ``QUOTED``; tests/test_proxemic_variants.py checks them to 0.01.
"""

from __future__ import annotations

import math
import os

import numpy as np

from multiprox.reward.proxemic import ProxemicParams, proxemic_cost

HERE = os.path.dirname(os.path.abspath(__file__))
RADII = 0.3 + 0.3  # robot + human radius (config defaults)
#: surface distance (m) -> lambda C, as quoted in issue 28 and docs/rewards.md
QUOTED = {0.0: 0.89, 0.4: 0.87, 0.9: 0.82, 2.4: 0.61, 4.4: 0.25}


def lam_cost(surface_dist, bearing_deg: float = 0.0, params: ProxemicParams | None = None) -> np.ndarray:
    """lambda C (numba kernel) for one human at each surface distance, at ``bearing_deg`` in the
    robot frame; 0 where the human is beyond the detection range (surface distance > R)."""
    p = ProxemicParams() if params is None else params
    d = np.atleast_1d(np.asarray(surface_dist, dtype=np.float64))
    r = d + RADII
    a = math.radians(bearing_deg)
    xy = np.stack([r * math.cos(a), r * math.sin(a)], axis=-1)[:, None, :]
    det = (d <= p.fov_range)[:, None]
    return p.lam * proxemic_cost(xy, det, p)


def main(path: str | None = None) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = ProxemicParams()
    gamma = 0.99
    d = np.linspace(0.0, 5.5, 441)
    ahead, side = lam_cost(d, 0.0, p), lam_cost(d, 45.0, p)
    fig = Figure(figsize=(7.0, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(d, ahead, lw=2.0, label="straight ahead (0 deg)")
    ax.plot(d, side, lw=1.2, ls="--", label="at 45 deg (the same: isotropic field, 360 deg FOV)")
    for x in QUOTED:
        v = lam_cost(x, 0.0, p)[0]
        ax.plot([x], [v], "o", color="k", ms=4)
        ax.annotate(f"{v:.2f}", (x, v), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.axvline(p.fov_range, color="0.5", lw=0.8, ls=":")
    ax.text(p.fov_range - 0.05, 0.05, "detection range\n(surface 5 m)", ha="right", fontsize=8, color="0.3")
    ax.set_xlabel("surface distance robot-human (m)  [centre distance = surface + 0.6 m]")
    ax.set_ylabel(r"$\lambda C$  ($\lambda$ = 15)")
    ax.set_ylim(0.0, 1.0)
    ax.set_xlim(0.0, 5.5)
    ax.set_title(
        r"R_p cost of one detected human: flat near contact; running cost $(1-\gamma)\lambda C$"
        f" = {(1 - gamma) * ahead[0]:.4f} at contact",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    out = path or os.path.join(HERE, "rp_cost_vs_distance.png")
    fig.savefig(out)
    return out


if __name__ == "__main__":
    print(main())
    for x in QUOTED:
        ahead, side = lam_cost(x)[0], lam_cost(x, 45.0)[0]
        print(f"surface {x:.1f} m: lambda C = {ahead:.4f} (ahead), {side:.4f} (45 deg)")
