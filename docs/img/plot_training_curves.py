"""Learning curves (success rate vs env steps) from progress.csv files -> PNG; prints a table."""
import csv, sys
import matplotlib; matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

out = sys.argv[1]
runs = [a.split("=", 1) for a in sys.argv[2:]]  # label=run_dir
fig, ax = plt.subplots(figsize=(6, 3.6))
for label, d in runs:
    rows = list(csv.DictReader(open(f"{d}/progress.csv")))
    x = np.array([float(r["env_steps"]) for r in rows])
    s = np.array([float(r["success_rate"]) if r["success_rate"] not in ("", "nan") else np.nan for r in rows])
    w = 10
    sm = np.array([np.nanmean(s[max(0, i - w + 1): i + 1]) for i in range(len(s))])
    ax.plot(x, s, alpha=0.25)
    ax.plot(x, sm, label=label, color=ax.lines[-1].get_color())
    print(f"## {label} ({d})")
    print("| env steps | success (10-update mean) | collision | timeout |")
    print("|---|---|---|---|")
    col = np.array([float(r["collision_rate"]) if r["collision_rate"] not in ("", "nan") else np.nan for r in rows])
    to = np.array([float(r["timeout_rate"]) if r["timeout_rate"] not in ("", "nan") else np.nan for r in rows])
    for t in [1e5, 2.5e5, 5e5, 7.5e5, 1e6, 1.25e6, 1.5e6, 1.75e6, 2e6]:
        i = np.searchsorted(x, t) if x[-1] >= t else None
        if i is None:
            continue
        i = min(i, len(x) - 1); sl = slice(max(0, i - 9), i + 1)
        print(f"| {x[i]:.3g} | {np.nanmean(s[sl]):.2f} | {np.nanmean(col[sl]):.2f} | {np.nanmean(to[sl]):.2f} |")
ax.axhline(0.7, ls=":", color="gray"); ax.axhline(0.6, ls=":", color="gray")
ax.set_xlabel("environment steps"); ax.set_ylabel("success rate"); ax.set_ylim(0, 1)
ax.set_title("circle crossing, 5 humans, small preset"); ax.legend(loc="lower right"); ax.grid(alpha=0.3)
fig.tight_layout(); fig.savefig(out, dpi=120)
