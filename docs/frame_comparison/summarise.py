"""Per-seed and mean ± std (population std over seeds) of the frame comparison evaluations,
with the mean undiscounted episode return (``return`` in results.json), as a markdown table.

    python docs/frame_comparison/summarise.py runs/frames/eval_heading runs/frames/eval_world ...
"""

import json
import sys

import numpy as np

KEYS = ("SR", "CR", "TO", "return", "MD", "SC_0.45", "TTC", "JE", "TT")


def rows(path):
    with open(f"{path}/results.json") as f:
        d = json.load(f)
    for r in d["runs"]:
        a = dict(r["aggregate"])
        a["return"] = float(np.mean([e["return"] for e in r["episodes"]]))
        yield r["seed"], [np.nan if a[k] is None else float(a[k]) for k in KEYS]


def main(paths):
    print("| eval | seed | " + " | ".join(KEYS) + " |")
    print("|:--|--:|" + "--:|" * len(KEYS))
    for p in paths:
        vals = []
        for seed, v in rows(p):
            vals.append(v)
            print(f"| {p} | {seed} | " + " | ".join(f"{x:.2f}" for x in v) + " |")
        v = np.array(vals)
        cells = [f"**{m:.2f} ± {s:.2f}**" for m, s in zip(np.nanmean(v, 0), np.nanstd(v, 0))]
        print(f"| {p} | mean | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
