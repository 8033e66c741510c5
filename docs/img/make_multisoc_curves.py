"""Training success of the MultiSoc runs against environment steps and against robot steps, beside
AttnGraph with the same settings (potential_weight's weight-2 runs), and the evaluated success per
robot-episode against the number of robots (the shared 100 episodes; one dot per seed, the line
through the seed means): docs/img/multisoc_curves.png.

    python docs/img/make_multisoc_curves.py      # from the repository root
"""

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PW, MS, MR = (
    ROOT / "results" / g / "runs" for g in ("potential_weight", "multisoc_single", "multi_robot_small")
)
RUNS = {
    "AttnGraph, 1 robot, base (pw2)": sorted(PW.glob("*-base-pw2-s*")),
    "AttnGraph, 1 robot, R_p (pw2)": sorted(PW.glob("*-proxemic-pw2-s*")),
    "MultiSoc, 1 robot, base": sorted(MS.glob("*-base-s*")),
    "MultiSoc, 1 robot, R_p": sorted(MS.glob("*-proxemic-s*")),
    **{
        f"MultiSoc, {k} robots, {name}": sorted(MR.glob(f"*-k{k}-local-{reward}-s*"))
        for k in (2, 3, 5)
        for name, reward in (("base", "base"), ("R_p", "proxemic"))
    },
}


def read(run: Path):
    with open(run / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    x = np.array([float(r["env_steps"]) for r in rows])
    xr = np.array([float(r["robot_steps"]) for r in rows])
    y = np.array([float(r["success_rate"]) for r in rows])
    k = 25  # moving average over 25 updates (5.1e4 env steps)
    ys = np.convolve(y, np.ones(k) / k, mode="valid") if len(y) >= k else y
    return x[len(x) - len(ys) :], xr[len(xr) - len(ys) :], ys


def evaluated_sr(k: int, reward: str) -> list[float]:
    """The evaluated SR per robot-episode of each finished seed with ``k`` robots."""
    runs = MS.glob(f"*-{reward}-s*") if k == 1 else MR.glob(f"*-k{k}-local-{reward}-s*")
    out = []
    for run in sorted(runs):
        f = run / "eval" / "sweep-e100-s10000.json"
        if f.exists():
            out.append(float(json.loads(f.read_text())["aggregate"]["SR"]))
    return out


def main() -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2), sharey=True, gridspec_kw={"width_ratios": [3, 3, 2]})
    for i, (label, runs) in enumerate(RUNS.items()):
        for j, run in enumerate(runs):
            if not (run / "progress.csv").exists():
                continue
            x, xr, y = read(run)
            kw = dict(
                color=f"C{i // 2}", lw=1.2, label=None if j else label, ls="--" if "R_p" in label else "-"
            )
            axes[0].plot(x, y, **kw)
            axes[1].plot(xr, y, **kw)
    for c, (name, reward) in enumerate((("base", "base"), ("R_p", "proxemic"))):
        ks, means = [], []
        for k in (1, 2, 3, 5):
            sr = evaluated_sr(k, reward)
            if sr:
                axes[2].plot([k + 0.08 * (2 * c - 1)] * len(sr), sr, "o", color=f"C{c + 3}", ms=4, alpha=0.7)
                ks.append(k)
                means.append(float(np.mean(sr)))
        axes[2].plot(ks, means, "-" if c == 0 else "--", color=f"C{c + 3}", label=f"MultiSoc, {name}")
    axes[2].set_xticks([1, 2, 3, 5])
    axes[2].set_xlabel("robots (evaluated, 100 shared episodes)")
    axes[2].legend(fontsize=8, loc="lower right")
    axes[0].set_xlabel("environment steps")
    axes[1].set_xlabel("robot steps (acting robots)")
    axes[0].set_ylabel("training success rate (per robot-episode, 25-update mean)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1)
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("circle crossing, 15 humans, small presets, CPU settings; one line per seed")
    fig.tight_layout()
    fig.savefig(ROOT / "docs/img/multisoc_curves.png", dpi=110)


if __name__ == "__main__":
    main()
