"""Learning curves (success rate vs env steps) from progress.csv files -> PNG; prints a table.

python docs/img/plot_training_curves.py OUT.png label=RUN_DIR [label=RUN_DIR ...]
"""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def column(rows, key):
    return np.array([float(r[key]) if r[key] not in ("", "nan") else np.nan for r in rows])


out = sys.argv[1]
runs = [a.split("=", 1) for a in sys.argv[2:]]  # label=run_dir
fig, ax = plt.subplots(figsize=(6, 3.6))
for label, d in runs:
    with open(f"{d}/progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    x = column(rows, "env_steps")
    s = column(rows, "success_rate")
    w = 10
    sm = np.array([np.nanmean(s[max(0, i - w + 1) : i + 1]) for i in range(len(s))])
    ax.plot(x, s, alpha=0.25)
    ax.plot(x, sm, label=label, color=ax.lines[-1].get_color())
    print(f"## {label} ({d})")
    print("| env steps | success (10-update mean) | collision | timeout |")
    print("|---|---|---|---|")
    col, to = column(rows, "collision_rate"), column(rows, "timeout_rate")
    for t in [1e5, 2.5e5, 5e5, 7.5e5, 1e6, 1.25e6, 1.5e6, 1.75e6, 2e6]:
        if x[-1] < t:
            continue
        i = min(int(np.searchsorted(x, t)), len(x) - 1)
        sl = slice(max(0, i - 9), i + 1)
        print(
            f"| {x[i]:.3g} | {np.nanmean(s[sl]):.2f} | {np.nanmean(col[sl]):.2f} | {np.nanmean(to[sl]):.2f} |"
        )
ax.axhline(0.7, ls=":", color="gray")
ax.axhline(0.6, ls=":", color="gray")
ax.set_xlabel("environment steps")
ax.set_ylabel("success rate")
ax.set_ylim(0, 1)
ax.set_title("circle crossing, 5 humans, small preset")
ax.legend(loc="lower right")
ax.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(out, dpi=120)
