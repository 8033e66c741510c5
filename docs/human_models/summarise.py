"""The cross-model table and figure of the human-models experiment (docs/results.md): every
policy evaluated on every crowd, mean ± std (population std over the training seeds) per
(trained crowd, reward) and crowd met.

    python docs/human_models/summarise.py EVAL_DIR [EVAL_DIR ...] [--figure out.png] > table.md

Each EVAL_DIR is the ``--out`` folder of one ``multiprox eval RUNS... --set ...`` command (one
crowd met); its ``results.json`` names, per run, the crowd it was trained with and the one it met.
"""

import argparse
import json
from collections import defaultdict

import numpy as np

KEYS = ("SR", "CR", "TO", "MD", "SC_0.45", "TTC")
LABEL = {"base": "base", "proxemic": "R_p", "distance": "R_d", "velocity": "R_v"}


def collect(paths):
    """{(trained crowd, reward): {crowd met: {metric: [value per seed]}}} and the crowds met."""
    cells = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    met = []
    for p in paths:
        with open(f"{p}/results.json") as f:
            d = json.load(f)
        for r in d["runs"]:
            crowd = r["crowd"]
            if crowd not in met:
                met.append(crowd)
            a = r["aggregate"]
            for k in KEYS:
                cells[(r.get("trained_crowd", crowd), r["reward"])][crowd][k].append(
                    np.nan if a.get(k) is None else float(a[k])
                )
    return cells, met


def fmt(v):
    v = np.asarray(v, dtype=float)
    if np.all(np.isnan(v)):
        return "–"
    return f"{np.nanmean(v):.2f} ± {np.nanstd(v):.2f}"


def table(cells, met, keys=("SR", "MD", "SC_0.45", "TTC")):
    head = ["trained on", "reward", "n"] + [f"{k} [{c}]" for c in met for k in keys]
    lines = ["| " + " | ".join(head) + " |", "|:--|:--|--:|" + "--:|" * (len(head) - 3)]
    for (trained, reward), by_crowd in sorted(cells.items()):
        n = max(len(v["SR"]) for v in by_crowd.values())
        row = [trained, LABEL.get(reward, reward), str(n)]
        row += [fmt(by_crowd[c][k]) if c in by_crowd else "" for c in met for k in keys]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def figure(cells, met, path, keys=("SR", "SC_0.45")):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted(cells)
    fig, axes = plt.subplots(1, len(keys), figsize=(5.5 * len(keys), 3.6), squeeze=False)
    width = 0.8 / len(groups)
    for ax, k in zip(axes[0], keys):
        for i, g in enumerate(groups):
            m = [np.nanmean(cells[g][c][k]) if c in cells[g] else np.nan for c in met]
            s = [np.nanstd(cells[g][c][k]) if c in cells[g] else np.nan for c in met]
            x = np.arange(len(met)) + (i - (len(groups) - 1) / 2) * width
            ax.bar(x, m, width, yerr=s, capsize=2, label=f"{LABEL.get(g[1], g[1])}, trained: {g[0]}",
                   hatch="//" if g[0] != groups[0][0] else None,
                   color="tab:blue" if g[1] == "base" else "tab:orange", alpha=0.85,
                   edgecolor="black", linewidth=0.5)  # fmt: skip
        ax.set_xticks(np.arange(len(met)), [c.replace(", ", "\n") for c in met], fontsize=8)
        ax.set_title(f"{k} on the crowd met")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("evals", nargs="+")
    ap.add_argument("--figure")
    a = ap.parse_args()
    cells, met = collect(a.evals)
    print(table(cells, met))
    if a.figure:
        figure(cells, met, a.figure)


if __name__ == "__main__":
    main()
