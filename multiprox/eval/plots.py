"""Figures of the paper from plain arrays: sample trajectories (Fig. 3), episode GIFs, metric
versus parameter curves (crowd size, lambda), FOV heatmaps, and training curves of run folders.

Everything renders with matplotlib's Agg canvas on explicit ``Figure`` objects (no pyplot, no
global backend switch), so it is safe in headless workers and threads. Each function takes arrays
and an output path and/or matplotlib axes, and returns the figure. Files are written atomically
(temporary file in the same folder, then ``os.replace``).

Episode format (a plain dict; only ``robot_xy`` is required)::

    {
      "robot_xy":     (T+1, 2) or (T+1, R, 2) robot centres at steps 0..T,
      "human_xy":     (T+1, H, 2) human centres (H may be 0; NaN = absent at that step),
      "detected":     (T+1, H) bool, human detected by the robot (any robot) at step t;
                      (T+1, R, H) is reduced with "any"; default all False,
      "goal":         (2,) or (R, 2) robot goal(s),
      "robot_radius": float or (R,)        (default 0.3),
      "human_radius": float or (H,)        (default 0.3),
      "outcome":      "success" | "collision" | "timeout"   (optional, shown in titles),
      "walls":        list of (K, 2) polygon vertex arrays   (optional),
      "robot_heading": (T+1,) or (T+1, R) yaw in rad (optional; default: towards the goal at
                      step 0, then the direction of the last velocity faster than 0.05 m/s),
      "dt":           step length in s (default 0.25),
      "label":        panel title, e.g. the reward variant (optional),
    }
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from multiprox.contract import HEADING_SPEED_THRESHOLD, ConfigError, run_group
from multiprox.utils import atomic_output
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon, Wedge

__all__ = [
    "animate_episode",
    "learning_curves",
    "normalise_episode",
    "plot_learning_curves",
    "plot_heatmaps",
    "plot_metric_vs_param",
    "plot_metrics_vs_param",
    "plot_trajectories",
]

ROBOT_COLOR = "#2ca02c"
DETECTED_COLOR = "#f28e2b"
UNDETECTED_COLOR = "white"
GOAL_COLOR = "#d62728"
WALL_COLOR = "#9e9e9e"
_HEADING_SPEED = HEADING_SPEED_THRESHOLD


# ----------------------------------------------------------------------------- helpers
def _new_figure(figsize, layout=None) -> Figure:
    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _atomic(path: str):
    """multiprox.utils.atomic_output with the format extension kept (savefig, PIL infer it)."""
    return atomic_output(path, suffix=".tmp" + os.path.splitext(path)[1])


def _save(fig: Figure, path: str | None, dpi: int) -> None:
    if path is None:
        return
    with _atomic(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")


def _radii(r, n, name):
    a = np.asarray(r if r is not None else 0.3, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a float or shape ({n},), got {a.shape}")
    return a


def normalise_episode(ep: Mapping) -> dict:
    """Validate an episode dict and return it with every field in canonical shape:
    robot_xy (T+1, R, 2), human_xy (T+1, H, 2), detected (T+1, H) bool, goal (R, 2) or None,
    robot_radius (R,), human_radius (H,), robot_heading (T+1, R), walls list, dt, label, outcome.
    """
    robot = np.asarray(ep["robot_xy"], dtype=float)
    if robot.ndim == 2:
        robot = robot[:, None, :]
    if robot.ndim != 3 or robot.shape[-1] != 2:
        raise ValueError(f"robot_xy must be (T+1, 2) or (T+1, R, 2), got {robot.shape}")
    n, n_r = robot.shape[:2]
    hum = ep.get("human_xy")
    hum = np.zeros((n, 0, 2)) if hum is None else np.asarray(hum, dtype=float)
    if hum.size == 0:
        hum = np.zeros((n, 0, 2))
    if hum.ndim != 3 or hum.shape[0] != n or hum.shape[2] != 2:
        raise ValueError(f"human_xy must be (T+1, H, 2) with T+1 = {n}, got {hum.shape}")
    n_h = hum.shape[1]
    det = ep.get("detected")
    if det is None:
        det = np.zeros((n, n_h), dtype=bool)
    else:
        det = np.asarray(det, dtype=bool)
        if det.ndim == 3:
            det = det.any(axis=1)
        if det.shape != (n, n_h):
            raise ValueError(f"detected must be (T+1, H) = {(n, n_h)}, got {det.shape}")
    goal = ep.get("goal")
    if goal is not None:
        goal = np.asarray(goal, dtype=float).reshape(-1, 2)
        if goal.shape[0] != n_r:
            raise ValueError(f"goal must be (2,) or ({n_r}, 2), got {goal.shape}")
    dt = float(ep.get("dt", 0.25))
    heading = ep.get("robot_heading")
    if heading is None:
        heading = _default_heading(robot, goal, dt)
    else:
        heading = np.asarray(heading, dtype=float).reshape(n, -1)
    walls = [np.asarray(w, dtype=float) for w in (ep.get("walls") or [])]
    return {
        "robot_xy": robot,
        "human_xy": hum,
        "detected": det,
        "goal": goal,
        "robot_radius": _radii(ep.get("robot_radius"), n_r, "robot_radius"),
        "human_radius": _radii(ep.get("human_radius"), n_h, "human_radius"),
        "robot_heading": heading,
        "walls": walls,
        "dt": dt,
        "label": ep.get("label"),
        "outcome": ep.get("outcome"),
    }


def _default_heading(robot, goal, dt):
    n, n_r = robot.shape[:2]
    out = np.zeros((n, n_r))
    if goal is not None:
        g = goal - robot[0]
        cur = np.arctan2(g[:, 1], g[:, 0])
    else:
        cur = np.zeros(n_r)
    out[0] = cur
    for t in range(1, n):
        v = (robot[t] - robot[t - 1]) / dt
        moving = np.linalg.norm(v, axis=-1) >= _HEADING_SPEED
        cur = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), cur)
        out[t] = cur
    return out


def _extent(eps, margin=1.0):
    pts = []
    for e in eps:
        pts.append(e["robot_xy"].reshape(-1, 2))
        pts.append(e["human_xy"].reshape(-1, 2))
        if e["goal"] is not None:
            pts.append(e["goal"])
        pts.extend(e["walls"])
    p = np.concatenate(pts)
    p = p[np.all(np.isfinite(p), axis=1)]
    lo, hi = p.min(0) - margin, p.max(0) + margin
    return lo[0], hi[0], lo[1], hi[1]


def _draw_walls(ax, walls):
    for w in walls:
        ax.add_patch(Polygon(w, closed=True, facecolor=WALL_COLOR, edgecolor="#555555", lw=0.8, zorder=1))


# ----------------------------------------------------------------------------- trajectories
def plot_trajectories(
    episodes,
    path: str | None = None,
    *,
    titles: Sequence[str] | None = None,
    ncols: int | None = None,
    stride: int = 8,
    extent=None,
    panel_size: float = 3.4,
    cmap: str = "viridis",
    time_labels: bool = True,
    dpi: int = 110,
    axes=None,
) -> Figure:
    """Sample trajectories, one panel per episode (e.g. per reward variant), like Fig. 3.

    The robot path is a line coloured by time (shared colour bar). Every ``stride`` steps (and
    at the last step) robot discs (green) and human discs are drawn, fainter for earlier steps,
    with the time in seconds next to the robot disc; a human disc is orange when the human was
    detected at that step and white when not. Thin grey lines are the human paths; square =
    robot start, star = goal; walls are grey polygons.

    Args:
        episodes: list of episode dicts, or a mapping ``{panel title: episode}``.
        path: output image (PNG/PDF...) or None.
        titles: panel titles (default: mapping keys, ``label`` fields, or "episode i").
        extent: ``(xmin, xmax, ymin, ymax)`` for every panel, ``"shared"`` (one box fitting
            all episodes) or None (each panel fits its own episode).
        axes: optional sequence of axes to draw into (one per episode); then ``path`` saves
            their figure.
    """
    if isinstance(episodes, Mapping):
        titles = list(episodes.keys()) if titles is None else titles
        episodes = list(episodes.values())
    eps = [normalise_episode(e) for e in episodes]
    if not eps:
        raise ValueError("no episodes to plot")
    n = len(eps)
    if titles is None:
        titles = [e["label"] if e["label"] else f"episode {i}" for i, e in enumerate(eps)]
    if axes is None:
        ncols = ncols or min(n, 4)
        nrows = math.ceil(n / ncols)
        fig = _new_figure((panel_size * ncols + 0.8, panel_size * nrows + 0.5), "constrained")
        grid = fig.subplots(nrows, ncols, squeeze=False)
        axes = list(grid.ravel())
        for ax in axes[n:]:
            ax.set_visible(False)
        own = True
    else:
        axes = list(np.ravel(axes))
        fig = axes[0].figure
        own = False
    if isinstance(extent, str):
        if extent != "shared":
            raise ValueError(f"extent must be a 4-tuple, 'shared' or None, got {extent!r}")
        extent = _extent(eps)
    t_max = max((e["robot_xy"].shape[0] - 1) * e["dt"] for e in eps) or 1.0
    cm = colormaps[cmap]
    lc = None
    for ax, e, title in zip(axes, eps, titles):
        lc = _draw_episode_static(ax, e, stride, cm, t_max, time_labels)
        x0, x1, y0, y1 = extent if extent is not None else _extent([e], margin=0.8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        t_end = (e["robot_xy"].shape[0] - 1) * e["dt"]
        sub = f"{e['outcome']}, {t_end:.2f} s" if e["outcome"] else f"{t_end:.2f} s"
        ax.set_title(f"{title} ({sub})", fontsize=9)
    if lc is not None:
        cb = fig.colorbar(lc, ax=axes[:n], shrink=0.8, aspect=30, pad=0.01)
        cb.set_label("robot time (s)", fontsize=8)
        cb.ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], marker="o", ls="", mfc=ROBOT_COLOR, mec="k", ms=8, label="robot"),
        Line2D([], [], marker="o", ls="", mfc=DETECTED_COLOR, mec="k", ms=8, label="human (detected)"),
        Line2D(
            [],
            [],
            marker="o",
            ls="",
            mfc=UNDETECTED_COLOR,
            mec="k",
            ms=8,
            label="human (undetected)",
        ),
        Line2D([], [], marker="s", ls="", mfc="none", mec="k", ms=7, label="start"),
        Line2D([], [], marker="*", ls="", mfc=GOAL_COLOR, mec=GOAL_COLOR, ms=11, label="goal"),
    ]
    fig.legend(
        handles=handles,
        loc="outside lower center" if own else "lower center",
        ncol=5,
        fontsize=8,
        frameon=False,
    )
    _save(fig, path, dpi)
    return fig


def _alpha_ramp(k, n):
    return 0.3 + 0.7 * (k / max(n - 1, 1))


def _draw_episode_static(ax, e, stride, cm, t_max, time_labels=True):
    robot, hum, det = e["robot_xy"], e["human_xy"], e["detected"]
    n, n_r = robot.shape[:2]
    dt = e["dt"]
    _draw_walls(ax, e["walls"])
    steps = list(range(0, n, max(int(stride), 1)))
    if steps[-1] != n - 1:
        steps.append(n - 1)
    # human paths and sampled discs
    for j in range(hum.shape[1]):
        ax.plot(hum[:, j, 0], hum[:, j, 1], color="#8c8c8c", lw=0.7, alpha=0.6, zorder=2)
    for k, t in enumerate(steps):
        a = _alpha_ramp(k, len(steps))
        for j in range(hum.shape[1]):
            p = hum[t, j]
            if not np.all(np.isfinite(p)):
                continue
            fc = DETECTED_COLOR if det[t, j] else UNDETECTED_COLOR
            ax.add_patch(
                Circle(p, e["human_radius"][j], facecolor=fc, edgecolor="k", lw=0.5, alpha=a, zorder=3)
            )
    # robot(s): discs under a time-coloured path
    lc = None
    tt = np.arange(n) * dt
    for i in range(n_r):
        p = robot[:, i]
        for k, t in enumerate(steps):
            ax.add_patch(
                Circle(
                    p[t],
                    e["robot_radius"][i],
                    facecolor=ROBOT_COLOR,
                    edgecolor="k",
                    lw=0.5,
                    alpha=_alpha_ramp(k, len(steps)),
                    zorder=4,
                )
            )
            if time_labels and 0 < t:
                ax.annotate(
                    f"{tt[t]:g}",
                    p[t],
                    xytext=(5, 3),
                    textcoords="offset points",
                    fontsize=6,
                    color="#1b5e20",
                    zorder=7,
                )
        if n > 1:
            segs = np.stack([p[:-1], p[1:]], axis=1)
            lc = LineCollection(segs, cmap=cm, norm=_Norm(0.0, t_max), lw=2.0, zorder=5)
            lc.set_array(0.5 * (tt[:-1] + tt[1:]))
            ax.add_collection(lc)
        ax.plot(*p[0], marker="s", mfc="none", mec="k", ms=7, zorder=6)
        if e["goal"] is not None:
            ax.plot(*e["goal"][i], marker="*", color=GOAL_COLOR, ms=13, zorder=6)
    if lc is None:  # zero-length episode: still give the colour bar a mappable
        lc = LineCollection([], cmap=cm, norm=_Norm(0.0, t_max))
        lc.set_array(np.array([]))
    return lc


def _Norm(vmin, vmax):
    from matplotlib.colors import Normalize

    return Normalize(vmin=vmin, vmax=vmax)


# ----------------------------------------------------------------------------- animation
def _animation_artists(ax, e: Mapping, fov_range: float):
    """The artists :func:`animate_episode` moves: per robot its FOV wedge, body, heading tick and
    trail (and its goal, fixed), per human its body and trail; at their first-frame places."""
    robot, hum = e["robot_xy"], e["human_xy"]
    n_r = robot.shape[1]
    fovs, bodies, ticks, trails = [], [], [], []
    for i in range(n_r):
        w = Wedge(
            robot[0, i],
            fov_range,
            0.0,
            360.0,
            facecolor=ROBOT_COLOR,
            alpha=0.12,
            edgecolor=ROBOT_COLOR,
            lw=0.8,
            zorder=1,
        )
        ax.add_patch(w)
        fovs.append(w)
        (tr,) = ax.plot([], [], color=ROBOT_COLOR, lw=1.5, zorder=4)
        trails.append(tr)
        b = Circle(
            robot[0, i],
            e["robot_radius"][i],
            facecolor=ROBOT_COLOR,
            edgecolor="k",
            lw=0.8,
            zorder=6,
        )
        ax.add_patch(b)
        bodies.append(b)
        (tk,) = ax.plot([], [], color="k", lw=1.2, zorder=7)
        ticks.append(tk)
        if e["goal"] is not None:
            ax.plot(*e["goal"][i], marker="*", color=GOAL_COLOR, ms=12, zorder=5)
    humans, htrails = [], []
    for j in range(hum.shape[1]):
        c = Circle(
            hum[0, j],
            e["human_radius"][j],
            facecolor=UNDETECTED_COLOR,
            edgecolor="k",
            lw=0.8,
            zorder=5,
        )
        ax.add_patch(c)
        humans.append(c)
        (ht,) = ax.plot([], [], color="#8c8c8c", lw=0.8, alpha=0.7, zorder=3)
        htrails.append(ht)
    return fovs, bodies, ticks, trails, humans, htrails


def animate_episode(
    episode: Mapping,
    path_gif: str,
    fov_range: float = 5.0,
    fov_angle: float = 2 * math.pi,
    *,
    fps: float | None = None,
    stride: int = 1,
    human_trail: int = 8,
    extent=None,
    figsize=(4.2, 4.2),
    dpi: int = 70,
) -> Figure:
    """GIF of one episode (pillow writer): robot disc(s) with heading tick and FOV sector,
    humans (orange when detected at that step, white otherwise) with short trails, goal, robot
    trail. ``fov_range`` is drawn from the robot centre (indicative; the ``detected`` mask is
    what the simulator reported). ``fps`` defaults to real time (``1 / (dt * stride)``).
    """
    from matplotlib.animation import PillowWriter

    if not 0.0 < fov_angle <= 2 * math.pi + 1e-6:
        raise ValueError(f"fov_angle is in radians, in (0, 2*pi]; got {fov_angle!r}")
    e = normalise_episode(episode)
    robot, hum, det, head = e["robot_xy"], e["human_xy"], e["detected"], e["robot_heading"]
    n, n_r = robot.shape[:2]
    frames = list(range(0, n, max(int(stride), 1)))
    if frames[-1] != n - 1:
        frames.append(n - 1)
    fps = fps if fps is not None else 1.0 / (e["dt"] * max(int(stride), 1))

    fig = _new_figure(figsize)
    ax = fig.add_subplot(1, 1, 1)
    x0, x1, y0, y1 = extent if extent is not None else _extent([e])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    _draw_walls(ax, e["walls"])
    full = fov_angle >= 2 * math.pi - 1e-9
    fovs, bodies, ticks, trails, humans, htrails = _animation_artists(ax, e, fov_range)
    txt = ax.set_title("", fontsize=9)

    def update(t):
        for i in range(n_r):
            p, th = robot[t, i], head[t, i]
            bodies[i].set_center(p)
            fovs[i].set_center(p)
            if full:
                fovs[i].set_theta1(0.0)
                fovs[i].set_theta2(360.0)
            else:
                deg = math.degrees(th)
                half = math.degrees(fov_angle) / 2
                fovs[i].set_theta1(deg - half)
                fovs[i].set_theta2(deg + half)
            r = e["robot_radius"][i]
            ticks[i].set_data([p[0], p[0] + r * math.cos(th)], [p[1], p[1] + r * math.sin(th)])
            trails[i].set_data(robot[: t + 1, i, 0], robot[: t + 1, i, 1])
        for j, c in enumerate(humans):
            p = hum[t, j]
            vis = bool(np.all(np.isfinite(p)))
            c.set_visible(vis)
            if vis:
                c.set_center(p)
                c.set_facecolor(DETECTED_COLOR if det[t, j] else UNDETECTED_COLOR)
            lo = max(0, t - human_trail)
            htrails[j].set_data(hum[lo : t + 1, j, 0], hum[lo : t + 1, j, 1])
        n_det = int(det[t].sum())
        txt.set_text(f"t = {t * e['dt']:.2f} s   detected {n_det}/{hum.shape[1]}")

    with _atomic(path_gif) as tmp:
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi):
            for t in frames:
                update(t)
                writer.grab_frame()
    return fig


# ----------------------------------------------------------------------------- curves
def _curve_stats(spec, n):
    if isinstance(spec, Mapping):
        mean = np.asarray(spec["mean"], dtype=float)
        std = spec.get("std")
        std = None if std is None else np.asarray(std, dtype=float)
    elif isinstance(spec, tuple) and len(spec) == 2:
        mean, std = (np.asarray(s, dtype=float) for s in spec)
    else:
        a = np.asarray(spec, dtype=float)
        if a.ndim == 2:  # (n_seeds, len(x))
            with np.errstate(invalid="ignore"):
                import warnings

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean, std = np.nanmean(a, axis=0), np.nanstd(a, axis=0)
        else:
            mean, std = a, None
    if mean.shape != (n,) or (std is not None and std.shape != (n,)):
        raise ValueError(f"curve shapes must match len(x) = {n}")
    return mean, std


def plot_metric_vs_param(
    x,
    curves: Mapping,
    path: str | None = None,
    metric: str = "",
    xlabel: str = "",
    *,
    ax=None,
    title: str | None = None,
    dpi: int = 110,
) -> Figure:
    """Mean curve with a ±std band per variant (e.g. "base" vs "R_p") against a parameter.

    ``curves`` maps a label to ``(mean, std)``, to ``{"mean": ..., "std": ...}``, to a 2-D array
    ``(n_seeds, len(x))`` of per-seed values (NaN-aware mean and std), or to a 1-D mean array.
    """
    x = np.asarray(x, dtype=float)
    if ax is None:
        fig = _new_figure((4.0, 3.0))
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    markers = "osD^v<>p"
    for k, (label, spec) in enumerate(curves.items()):
        mean, std = _curve_stats(spec, len(x))
        (ln,) = ax.plot(x, mean, marker=markers[k % len(markers)], ms=4, lw=1.6, label=str(label))
        if std is not None:
            ax.fill_between(x, mean - std, mean + std, color=ln.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(metric)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    _save(fig, path, dpi)
    return fig


def plot_metrics_vs_param(
    x,
    metric_curves: Mapping,
    path: str | None = None,
    xlabel: str = "",
    *,
    title: str | None = None,
    dpi: int = 110,
) -> Figure:
    """One panel per metric (``{metric: curves}``, curves as in :func:`plot_metric_vs_param`),
    e.g. SR, MD, SC_0.45 and TTC versus the number of humans (paper's crowd-size figure)."""
    k = len(metric_curves)
    fig = _new_figure((3.3 * k, 2.9))
    axes = fig.subplots(1, k, squeeze=False)[0]
    for ax, (metric, curves) in zip(axes, metric_curves.items()):
        plot_metric_vs_param(x, curves, None, metric, xlabel, ax=ax)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path, dpi)
    return fig


# ----------------------------------------------------------------------------- heatmaps
def plot_heatmaps(
    angles,
    ranges,
    sr,
    md,
    path: str | None = None,
    *,
    axes=None,
    sr_std=None,
    md_std=None,
    title: str | None = None,
    dpi: int = 110,
) -> Figure:
    """SR and MD heatmaps over FOV aperture x sensing range, every cell annotated.

    ``angles`` in radians (shown in degrees) index the rows, ``ranges`` (m) the columns:
    ``sr[i, j]``, ``md[i, j]`` belong to ``angles[i]``, ``ranges[j]``. Optional ``*_std`` arrays
    add "± std" to the annotations. NaN cells are left blank.
    """
    angles = np.asarray(angles, dtype=float)
    ranges = np.asarray(ranges, dtype=float)
    sr, md = np.asarray(sr, dtype=float), np.asarray(md, dtype=float)
    if np.any(angles > 2 * math.pi + 1e-6) or np.any(angles <= 0):
        raise ValueError("angles are FOV apertures in radians, in (0, 2*pi]")
    shape = (len(angles), len(ranges))
    for name, a in (("sr", sr), ("md", md), ("sr_std", sr_std), ("md_std", md_std)):
        if a is not None and np.shape(a) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {np.shape(a)}")
    if axes is None:
        fig = _new_figure((4.2 * 2 + 0.4, 0.45 * len(angles) + 2.4))
        axes = fig.subplots(1, 2)
    else:
        fig = axes[0].figure
    specs = [
        (axes[0], sr, sr_std, "SR", "viridis", (0.0, 1.0)),
        (axes[1], md, md_std, "MD (m)", "magma", (None, None)),
    ]
    for ax, val, std, name, cmap, (lo, hi) in specs:
        fin = val[np.isfinite(val)]
        lo = lo if lo is not None else (float(fin.min()) if fin.size else 0.0)
        hi = hi if hi is not None else (float(fin.max()) if fin.size else 1.0)
        if hi <= lo:
            hi = lo + 1e-6
        im = ax.imshow(np.ma.masked_invalid(val), origin="lower", cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
        cmo = colormaps[cmap]
        for i in range(shape[0]):
            for j in range(shape[1]):
                v = val[i, j]
                if not math.isfinite(v):
                    continue
                s = f"{v:.2f}"
                if std is not None and math.isfinite(std[i, j]):
                    s += f"\n±{std[i, j]:.2f}"
                r, g, b, _ = cmo((v - lo) / (hi - lo))
                lum = 0.299 * r + 0.587 * g + 0.114 * b
                ax.text(
                    j,
                    i,
                    s,
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="black" if lum > 0.5 else "white",
                )
        ax.set_xticks(range(shape[1]), [f"{r:g}" for r in ranges])
        ax.set_yticks(range(shape[0]), [f"{math.degrees(a):.0f}°" for a in angles])
        ax.set_xlabel("sensing range $R_{FOV}$ (m)")
        ax.set_ylabel("FOV aperture")
        ax.set_title(name, fontsize=10)
        ax.tick_params(labelsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03).ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path, dpi)
    return fig


# ----------------------------------------------------------------------------- learning curves
def _run_group(name: str) -> str:
    return run_group(name)


def _trailing_mean(y: np.ndarray, w: int) -> np.ndarray:
    """Row i -> the mean of the finite values among rows max(0, i - w + 1) .. i (NaN if none)."""
    ok = np.isfinite(y)
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])
    n = np.concatenate([[0], np.cumsum(ok)])
    hi = np.arange(1, len(y) + 1)
    lo = np.maximum(hi - w, 0)
    cnt = n[hi] - n[lo]
    return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)


class CurveDataError(ConfigError):
    """A run folder's ``progress.csv`` cannot give the curves asked for (no such column, no rows,
    a value that is not a number): bad input, so a ConfigError (one line from the command)."""


def learning_curves(
    run_dirs: Sequence[str | os.PathLike],
    metrics: Sequence[str] = ("success_rate", "timeout_rate", "mean_return"),
    smooth: int = 20,
    points: int = 200,
) -> dict[str, dict]:
    """The training curves of run folders (their ``progress.csv``), grouped by run name without
    the seed (``...-s0``, ``...-s1`` -> one group): per group the common x grid ``env_steps``
    (``points`` values up to the shortest run of the group), and per metric the per-seed curves
    ``(n_seeds, points)`` after a trailing moving average over ``smooth`` log rows, linearly
    interpolated onto the grid. A missing metric column is an error naming it and the file."""
    import csv

    # here, not at the top: multiprox.mappo's package imports torch, which a plot does not need
    from multiprox.mappo.run_folder import PROGRESS

    groups: dict[str, list] = {}
    for d in run_dirs:
        path = os.path.join(os.fspath(d), PROGRESS)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"no progress.csv in run folder {d}")
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            rows = list(csv.DictReader(f))
        if not rows:
            raise CurveDataError(f"{path} has no rows")
        cols = {}
        for k in ("env_steps", *metrics):
            if k not in rows[0]:
                raise CurveDataError(
                    f"{path} has no column {k[:40]!r} (columns: {', '.join(c for c in rows[0] if c)})"
                )
            try:
                cols[k] = np.array([float(r[k]) if r[k] not in ("", "nan", None) else np.nan for r in rows])
            except (TypeError, ValueError):
                raise CurveDataError(f"{path}: column {k!r} holds a value that is not a number") from None
        groups.setdefault(_run_group(os.path.basename(os.path.normpath(os.fspath(d)))), []).append(cols)
    out = {}
    for g, runs in groups.items():
        x_max = min(r["env_steps"][-1] for r in runs)
        x = np.linspace(0.0, x_max, points)
        curves = {}
        for m in metrics:
            per_seed = []
            for r in runs:
                y = r[m]
                if smooth > 1:
                    y = _trailing_mean(y, smooth)
                per_seed.append(np.interp(x, r["env_steps"], y, left=np.nan))
            curves[m] = np.array(per_seed)
        out[g] = {"env_steps": x, "n_seeds": len(runs), "curves": curves}
    return out


def plot_learning_curves(
    run_dirs: Sequence[str | os.PathLike],
    path: str | None = None,
    metrics: Sequence[str] = ("success_rate", "timeout_rate", "mean_return"),
    smooth: int = 20,
    title: str | None = None,
    dpi: int = 110,
) -> Figure:
    """One panel per metric, one curve per group of runs (mean over seeds, ±std band) against
    environment steps; see :func:`learning_curves`."""
    import warnings

    series = {}
    for g, d in learning_curves(run_dirs, metrics, smooth).items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            stats = {m: (np.nanmean(a, axis=0), np.nanstd(a, axis=0)) for m, a in d["curves"].items()}
        series[g] = (d["env_steps"], d["n_seeds"], stats)
    return _mean_std_panels(series, metrics, path, title, dpi, marker=None)


def _mean_std_panels(series, metrics, path, title, dpi, marker) -> Figure:
    """One panel per metric, one line per group (its mean, a ±std band when it has several
    seeds) against environment steps. ``series``: group -> (x, n_seeds, {metric: (mean, std)})."""
    import warnings

    fig = _new_figure((4.2 * max(len(metrics), 1), 3.2), layout="constrained")
    for i, m in enumerate(metrics):
        ax = fig.add_subplot(1, len(metrics), i + 1)
        for g, (x, n, stats) in sorted(series.items()):
            mean, std = (np.asarray(v, dtype=float) for v in stats[m])
            style = {"marker": marker, "ms": 3} if marker else {}
            (ln,) = ax.plot(x, mean, lw=1.4, label=f"{g} (n={n})", **style)
            if n > 1:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    ax.fill_between(x, mean - std, mean + std, color=ln.get_color(), alpha=0.15, lw=0)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(m)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=6, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path, dpi)
    return fig


def plot_snapshot_curves(
    data: Mapping[str, Mapping],
    path: str | None = None,
    metrics: Sequence[str] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Figure:
    """One panel per metric, one curve per group (mean over seeds at each snapshot, ±std band)
    against environment steps, from :func:`multiprox.experiments.snapshots.snapshot_curves`."""
    if metrics is None:
        metrics = list(next(iter(data.values()))["metrics"]) if data else []
    series = {
        g: (np.asarray(d["env_steps"], dtype=float), d["n_seeds"],
            {m: (d["metrics"][m]["mean"], d["metrics"][m]["std"]) for m in metrics})
        for g, d in data.items()
    }  # fmt: skip
    return _mean_std_panels(series, metrics, path, title, dpi, marker="o")
