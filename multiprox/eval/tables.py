"""Result tables in the layout of the paper's Table I (CSV, Markdown, LaTeX/booktabs).

A *row* is one (scenario, method, reward) model family summarised across training seeds::

    {"scenario": "corridor", "method": "multisoc", "reward": "proxemic",
     "SR": 0.80, "SR_std": 0.05, ..., "JE": 1.81, "JE_std": 0.02, "n_seeds": 3}

Metric keys use the CSV column names of the paper's Table I (``SC025``, ``SC045``,
``SC045_front``, ``SC045_back``: :data:`multiprox.contract.METRIC_FILE_NAMES`); the metric names
of :mod:`multiprox.contract` (``SC_0.25``, ``SC_0.45``, ``SC_0.45_front``, ...) are accepted too
and mapped. :func:`summarise_seeds` builds a row from per-seed :func:`aggregate` dicts.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Mapping, Sequence

import numpy as np

from multiprox import contract
from multiprox.contract import METRIC_DISPLAY, METRIC_FILE_NAMES, SOCIAL_TERM_NAMES, metric_file_name
from multiprox.utils import atomic_write_text

__all__ = [
    "HIGHER_IS_BETTER",
    "OPTIONAL_METRICS",
    "TABLE_METRICS",
    "compare_to_paper",
    "format_comparison",
    "format_latex",
    "format_markdown",
    "read_table_csv",
    "summarise_seeds",
    "write_tables",
]

#: Metric columns of Table I, in order.
TABLE_METRICS = tuple(metric_file_name(m) for m in contract.TABLE_METRICS)
#: Columns written only when some row has them (the iso/aniso table), inserted after SC045.
OPTIONAL_METRICS = tuple(metric_file_name(m) for m in contract.OPTIONAL_TABLE_METRICS)
#: Direction of "better" for highlighting (the paper's arrows); None = no direction.
HIGHER_IS_BETTER = {
    "SR": True,
    "CR": False,
    "TO": False,
    "TL": False,
    "TT": False,
    "MD": True,
    "SC025": False,
    "SC045": False,
    "TTC": True,
    "JE": False,
    "SC045_front": None,
    "SC045_back": None,
}
#: metrics.py key -> table column
_ALIASES = METRIC_FILE_NAMES
_ID_COLS = ("scenario", "method", "reward")
_TEXT_COLS = _ID_COLS + ("variant",)  # columns read back as text
_REWARD_ORDER = SOCIAL_TERM_NAMES
_NAMES_TEX = {
    "circle_crossing": "Circle crossing",
    "corridor": "Corridor",
    "attngraph": "AttnGraph",
    "multisoc": "MultiSoc",
    "base": "Base",
    "distance": "$R_d$",
    "velocity": "$R_v$",
    "proxemic": "$R_p$",
    "proxemic_anisotropic": "$R_p^{\\mathrm{aniso}}$",
}
NAMES_MD = {
    "circle_crossing": "Circle crossing",
    "corridor": "Corridor",
    "attngraph": "AttnGraph",
    "multisoc": "MultiSoc",
    "base": "Base",
    "distance": "R_d",
    "velocity": "R_v",
    "proxemic": "R_p",
    "proxemic_anisotropic": "R_p (aniso)",
}
_HEAD_MD = {metric_file_name(m): md for m, (md, _) in METRIC_DISPLAY.items()}
_HEAD_TEX = {metric_file_name(m): tex for m, (_, tex) in METRIC_DISPLAY.items()}
_NAV = ("SR", "CR", "TO", "TL", "TT")


def _num(x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


def _normalise(row: Mapping) -> dict:
    out = {}
    for k, v in row.items():
        if k.endswith("_std") and k[:-4] in _ALIASES:
            k = _ALIASES[k[:-4]] + "_std"
        else:
            k = _ALIASES.get(k, k)
        out[k] = v
    for c in _ID_COLS:
        out.setdefault(c, "")
    return out


def _metrics_present(rows: Sequence[Mapping]) -> list[str]:
    opt = [m for m in OPTIONAL_METRICS if any(m in r and math.isfinite(_num(r[m])) for r in rows)]
    cols = []
    for m in TABLE_METRICS:
        cols.append(m)
        if m == "SC045":
            cols.extend(opt)
    return cols


def summarise_seeds(
    aggregates: Sequence[Mapping],
    scenario: str = "",
    method: str = "",
    reward: str = "",
    ddof: int = 0,
) -> dict:
    """One table row from per-seed :func:`multiprox.eval.metrics.aggregate` dicts.

    Mean and standard deviation (``ddof=0`` by default, numpy's population std) across the
    seeds that have a finite value of each metric; NaN if none. ``n_seeds`` is the number of
    aggregates given; ``n_episodes`` the total of their episodes.
    """
    aggs = [_normalise(a) for a in aggregates]
    row: dict = {"scenario": scenario, "method": method, "reward": reward}
    for m in TABLE_METRICS + OPTIONAL_METRICS + contract.MULTI_ROBOT_METRICS:
        if m in contract.MULTI_ROBOT_METRICS and not any(m in a for a in aggs):
            continue  # one robot: no such column
        vals = np.array([_num(a.get(m)) for a in aggs], dtype=float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            row[m] = float(np.mean(vals))
            row[m + "_std"] = float(np.std(vals, ddof=ddof)) if vals.size > ddof else 0.0
        else:
            row[m] = row[m + "_std"] = float("nan")
    row["n_seeds"] = len(aggs)
    n_ep = [_num(a.get("n_episodes")) for a in aggs]
    row["n_episodes"] = int(sum(n for n in n_ep if math.isfinite(n)))
    return row


def _ordered_groups(rows):
    """[(scenario, [(method, [rows sorted by reward])])] in first-appearance order."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(r["scenario"], {}).setdefault(r["method"], []).append(r)

    def rkey(item):
        i, r = item
        w = r["reward"]
        order = _REWARD_ORDER.index(w) if w in _REWARD_ORDER else len(_REWARD_ORDER)
        return (order, _natural(str(r.get("variant") or "")), i)

    out = []
    for sc, methods in groups.items():
        ms = []
        for me, rs in methods.items():
            ms.append((me, [r for _, r in sorted(enumerate(rs), key=rkey)]))
        out.append((sc, ms))
    return out


def _fmt(v, digits=2) -> str:
    v = _num(v)
    return "–" if not math.isfinite(v) else f"{v:.{digits}f}"


def _best(rows, metric, digits=2):
    """Indices of the best rows (ties on the printed value all count); empty when fewer than two
    rows have a value or all of them tie."""
    d = HIGHER_IS_BETTER.get(metric)
    if d is None:
        return set()
    vals = [round(_num(r.get(metric)), digits) for r in rows]
    fin = [v for v in vals if math.isfinite(v)]
    if len(fin) < 2 or len(set(fin)) == 1:  # nothing to single out
        return set()
    b = max(fin) if d else min(fin)
    return {i for i, v in enumerate(vals) if v == b}


def _disp(name, table):
    """A display name; ``attngraph [trained: ...]`` shows its head as ``AttnGraph`` too."""
    text = str(name)
    head, sep, tail = text.partition(" [")
    if sep and head in table:
        return f"{table[head]} [{tail}"
    return table.get(name, text.replace("_", " "))


def _reward_cell(row, table, escape=None):
    """The reward's display name, then the row's training ``variant`` (``lam=3``) if it has one."""
    name = row["reward"]
    text = _disp(name, table) if escape is None else table.get(name, escape(str(name)))
    variant = row.get("variant")
    return f"{text} [{escape(variant) if escape else variant}]" if variant else text


def _natural(text: str) -> list:
    """A sort key that orders the numbers inside ``text`` by value (``lam=7.5`` before ``lam=15``)."""
    parts = re.split(r"((?<![\w.])-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?)", text)
    return [float(p) if i % 2 else p for i, p in enumerate(parts)]


def format_markdown(rows: Sequence[Mapping], title: str | None = None, digits: int = 2) -> str:
    """Markdown table: one line per reward, ``mean ± std``, best per (scenario, method) bold."""
    rows = [_normalise(r) for r in rows]
    cols = _metrics_present(rows)
    arrows = {True: "↑", False: "↓", None: ""}
    head = ["Scenario", "Method", "Reward"] + [
        _HEAD_MD.get(m, m) + arrows[HIGHER_IS_BETTER.get(m)] for m in cols
    ]
    lines = []
    if title:
        lines += [f"### {title}", ""]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join([":--"] * 3 + ["--:"] * len(cols)) + "|")
    any_bold = False
    for sc, methods in _ordered_groups(rows):
        for me, rs in methods:
            best = {m: _best(rs, m, digits) for m in cols}
            for i, r in enumerate(rs):
                cells = [_disp(sc, NAMES_MD), _disp(me, NAMES_MD), _reward_cell(r, NAMES_MD)]
                for m in cols:
                    s = _fmt(r.get(m), digits)
                    if _has_std(r, m):
                        s += " ± " + _fmt(r[m + "_std"], digits)
                    if i in best[m] and s != "–":
                        s = f"**{s}**"
                        any_bold = True
                    cells.append(s)
                lines.append("| " + " | ".join(cells) + " |")
    n = sorted({int(_num(r.get("n_seeds"))) for r in rows if math.isfinite(_num(r.get("n_seeds")))})
    notes = []
    if n == [1]:
        notes.append("One training seed per row (no std)")
    elif n:
        notes.append(f"Mean ± std across training seeds (n_seeds = {', '.join(map(str, n))})")
    if any_bold:
        notes.append("bold: best within each scenario and method")
    if notes:
        lines += ["", "; ".join(notes) + "."]
    return "\n".join(lines) + "\n"


def _has_std(r: Mapping, m: str) -> bool:
    """Whether a cell shows ``± std``: a finite std from more than one seed (a single seed's
    std of 0 would read as 'no spread')."""
    n = _num(r.get("n_seeds"))
    if math.isfinite(n) and n < 2:
        return False
    return m + "_std" in r and math.isfinite(_num(r.get(m + "_std")))


def _tex_escape(s: str) -> str:
    return (
        s.replace("\\", r"\textbackslash{}")
        .replace("_", r"\_")
        .replace("&", r"\&")
        .replace("%", r"\%")
        .replace("#", r"\#")
    )


def format_latex(
    rows: Sequence[Mapping], title: str | None = None, digits: int = 2, label: str = "tab:results"
) -> str:
    """booktabs table in the layout of the paper's Table I (needs booktabs and multirow).

    One block per scenario, rows grouped by method (``\\multirow``), one row per reward, cells
    ``$mean \\pm std$``, best per (scenario, method) in bold.
    """
    rows = [_normalise(r) for r in rows]
    cols = _metrics_present(rows)
    nav = [m for m in cols if m in _NAV]
    soc = [m for m in cols if m not in _NAV]
    ncol = 2 + len(cols)
    arrows = {True: r"$\uparrow$", False: r"$\downarrow$", None: ""}
    out = [
        "% requires \\usepackage{booktabs,multirow}",
        "\\begin{table*}[t]",
        "\\centering",
        "\\scriptsize",
        "\\setlength{\\tabcolsep}{3pt}",
        f"\\begin{{tabular}}{{@{{}}ll{'c' * len(nav)}|{'c' * len(soc)}@{{}}}}",
        "\\toprule",
        (
            "\\multirow{2}{*}{\\textbf{Method}} & \\multirow{2}{*}{\\textbf{Reward}} & "
            f"\\multicolumn{{{len(nav)}}}{{c|}}{{\\textbf{{Navigation metrics}}}} & "
            f"\\multicolumn{{{len(soc)}}}{{c}}{{\\textbf{{Social metrics}}}} \\\\"
        ),
        f"\\cmidrule(lr){{3-{2 + len(nav)}}}\\cmidrule(l){{{3 + len(nav)}-{ncol}}}",
        " & & "
        + " & ".join(f"\\textbf{{{_HEAD_TEX.get(m, m)}}}{arrows[HIGHER_IS_BETTER.get(m)]}" for m in cols)
        + " \\\\",
    ]
    for sc, methods in _ordered_groups(rows):
        out.append("\\midrule")
        out.append(
            f"\\multicolumn{{{ncol}}}{{@{{}}l}}{{\\textit{{"
            f"{_NAMES_TEX.get(sc, _tex_escape(str(sc)))}}}}} \\\\"
        )
        for gi, (me, rs) in enumerate(methods):
            out.append("\\midrule" if gi == 0 else f"\\cmidrule(l){{1-{ncol}}}")
            best = {m: _best(rs, m, digits) for m in cols}
            for i, r in enumerate(rs):
                meth = (
                    f"\\multirow{{{len(rs)}}}{{*}}{{{_NAMES_TEX.get(me, _tex_escape(str(me)))}}}"
                    if i == 0
                    else ""
                )
                cells = [meth, _reward_cell(r, _NAMES_TEX, _tex_escape)]
                for m in cols:
                    v, s = _num(r.get(m)), _num(r.get(m + "_std"))
                    if not math.isfinite(v):
                        cells.append("--")
                        continue
                    body = f"{v:.{digits}f}"
                    if _has_std(r, m):
                        body += f" \\pm {s:.{digits}f}"
                    cells.append(f"$\\mathbf{{{body}}}$" if i in best[m] else f"${body}$")
                out.append(" & ".join(cells) + " \\\\")
    out += ["\\bottomrule", "\\end{tabular}"]
    cap = _tex_escape(title).rstrip(".") if title else "Results"
    out += [
        f"\\caption{{{cap}. Mean $\\pm$ std across training seeds; bold: best per method.}}",
        f"\\label{{{label}}}",
        "\\end{table*}",
    ]
    return "\n".join(out) + "\n"


def _csv_text(rows: Sequence[Mapping]) -> str:
    import io

    rows = [_normalise(r) for r in rows]
    cols = list(_ID_COLS) + (["variant"] if any(r.get("variant") for r in rows) else [])
    for m in _metrics_present(rows):
        cols += [m, m + "_std"]
    cols.append("n_seeds")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        line = []
        for c in cols:
            v = r.get(c, "")
            if c in _TEXT_COLS:
                line.append(str(v))
            elif c == "n_seeds":
                line.append(str(int(_num(v))) if math.isfinite(_num(v)) else "")
            else:
                x = _num(v)
                line.append("nan" if not math.isfinite(x) else repr(round(x, 10)))
        w.writerow(line)
    return buf.getvalue()


def write_tables(
    rows: Sequence[Mapping],
    out_dir: str,
    title: str = "Results",
    digits: int = 2,
    stem: str = "table",
) -> str:
    """Write ``table.csv``, ``table.md`` and ``table.tex`` into ``out_dir`` (atomically).

    Returns the Markdown text (for printing).
    """
    rows = list(rows)
    md = format_markdown(rows, title=title, digits=digits)
    atomic_write_text(os.path.join(out_dir, f"{stem}.csv"), _csv_text(rows))
    atomic_write_text(os.path.join(out_dir, f"{stem}.md"), md)
    atomic_write_text(os.path.join(out_dir, f"{stem}.tex"), format_latex(rows, title, digits))
    return md


def read_table_csv(path: str) -> list[dict]:
    """Read a table CSV (ours or ``reference/paper_table*.csv``); numbers become floats."""
    with open(path, newline="", encoding="utf-8") as f:
        out = []
        for r in csv.DictReader(f):
            out.append({k: (v if k in _TEXT_COLS else _num(v)) for k, v in r.items()})
    return out


def compare_to_paper(
    rows: Sequence[Mapping],
    paper_csv_path: str,
    baseline: str = "base",
    rewards: Sequence[str] | None = None,
    metrics: Sequence[str] | None = None,
    tol: float = 0.0,
) -> list[dict]:
    """Trend checks against the paper: does each reward move each metric the same way as in
    the paper, relative to ``baseline``, within each (scenario, method)?

    For every (scenario, method, reward != baseline) present in both ``rows`` and the paper
    CSV and every metric, returns a dict with ``ours_base``, ``ours``, ``paper_base``,
    ``paper``, ``ours_delta``, ``paper_delta`` (reward minus baseline), ``ours_sign`` and
    ``paper_sign`` (-1, 0, +1; |delta| <= ``tol`` counts as 0), ``agree`` (same sign; None when a
    value is missing) and ``better`` (whether our delta goes the "good" way for the metric, None
    for undirected metrics). Rows with a training ``variant`` (one lambda of a sweep) are not the
    paper's configuration of their reward and are left out.
    """
    rows = [r for r in map(_normalise, rows) if not r.get("variant")]
    ours = {(r["scenario"], r["method"], r["reward"]): r for r in rows}
    paper = {(r["scenario"], r["method"], r["reward"]): r for r in read_table_csv(paper_csv_path)}
    if metrics is None:
        metrics = [m for m in TABLE_METRICS + OPTIONAL_METRICS]

    def sign(x):
        if not math.isfinite(x):
            return None
        return 0 if abs(x) <= tol else (1 if x > 0 else -1)

    checks = []
    for (sc, me, rw), r in ours.items():
        if rw == baseline or (rewards is not None and rw not in rewards):
            continue
        ob, p, pb = (
            ours.get((sc, me, baseline)),
            paper.get((sc, me, rw)),
            paper.get((sc, me, baseline)),
        )
        if ob is None or p is None or pb is None:
            continue
        for m in metrics:
            if m not in p or m not in pb:
                continue
            o1, o0, p1, p0 = (_num(r.get(m)), _num(ob.get(m)), _num(p.get(m)), _num(pb.get(m)))
            od, pd = o1 - o0, p1 - p0
            so, sp = sign(od), sign(pd)
            h = HIGHER_IS_BETTER.get(m)
            checks.append(
                {
                    "scenario": sc,
                    "method": me,
                    "reward": rw,
                    "metric": m,
                    "ours_base": o0,
                    "ours": o1,
                    "paper_base": p0,
                    "paper": p1,
                    "ours_delta": od,
                    "paper_delta": pd,
                    "ours_sign": so,
                    "paper_sign": sp,
                    "agree": None if so is None or sp is None else so == sp,
                    "better": None if h is None or so is None else (so > 0) == h and so != 0,
                }
            )
    return checks


def format_comparison(checks: Sequence[Mapping], digits: int = 2) -> str:
    """Markdown table of :func:`compare_to_paper` output plus an agreement count."""
    lines = [
        (
            "| Scenario | Method | Reward | Metric | ours (base → reward) | paper (base → reward) "
            "| same trend |"
        ),
        "|:--|:--|:--|:--|--:|--:|:-:|",
    ]
    n_ok = n = 0
    for c in checks:
        a = c["agree"]
        if a is not None:
            n += 1
            n_ok += bool(a)
        mark = "–" if a is None else ("yes" if a else "**no**")
        lines.append(
            f"| {c['scenario']} | {c['method']} | {c['reward']} | {c['metric']} | "
            f"{_fmt(c['ours_base'], digits)} → {_fmt(c['ours'], digits)} | "
            f"{_fmt(c['paper_base'], digits)} → {_fmt(c['paper'], digits)} | {mark} |"
        )
    lines += ["", f"Same trend as the paper: {n_ok}/{n}."]
    return "\n".join(lines) + "\n"
