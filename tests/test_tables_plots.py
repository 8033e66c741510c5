import csv
import math
import os
from pathlib import Path

import numpy as np
import pytest

from multiprox.eval.metrics import aggregate, episode_metrics
from multiprox.eval.tables import (
    compare_to_paper,
    format_comparison,
    read_table_csv,
    summarise_seeds,
    write_tables,
)

REF = Path(__file__).resolve().parents[1].parent / "shared" / "reference"
PAPER1 = REF / "paper_table1.csv"
if not PAPER1.exists():  # checkout elsewhere: fall back to the project's shared folder
    PAPER1 = Path("/work/shared/reference/paper_table1.csv")


def _agg(sr, md, ttc=float("nan"), front=None):
    a = {
        "SR": sr,
        "CR": 1 - sr,
        "TO": 0.0,
        "TL": 10.0,
        "TT": 11.0,
        "MD": md,
        "SC_0.25": 2.0,
        "SC_0.45": 8.0,
        "TTC": ttc,
        "JE": 3.0,
        "n_episodes": 100,
    }
    if front is not None:
        a["SC_0.45_front"], a["SC_0.45_back"] = front, 100 - front
    return a


def test_summarise_seeds_mean_std_nan_aware():
    row = summarise_seeds(
        [_agg(0.8, 0.5, 2.0), _agg(0.9, 0.7), _agg(1.0, 0.6, 4.0)],
        "corridor",
        "multisoc",
        "proxemic",
    )
    assert row["scenario"] == "corridor" and row["n_seeds"] == 3
    assert row["SR"] == pytest.approx(0.9)
    assert row["SR_std"] == pytest.approx(np.std([0.8, 0.9, 1.0]))
    assert row["SC045"] == pytest.approx(8.0) and row["SC045_std"] == 0.0
    assert row["TTC"] == pytest.approx(3.0)  # seed without TTC skipped
    assert math.isnan(row["SC045_front"])
    assert row["n_episodes"] == 300
    assert summarise_seeds([_agg(0.8, 0.5), _agg(1.0, 0.5)], ddof=1)["SR_std"] == pytest.approx(
        np.std([0.8, 1.0], ddof=1)
    )


def _rows(with_fb=False):
    rows = []
    for sc in ("circle_crossing", "corridor"):
        for me in ("attngraph", "multisoc"):
            for rw, md in (("proxemic", 0.65), ("base", 0.48), ("distance", 0.5)):
                f = 50.0 if with_fb else None
                rows.append(
                    summarise_seeds([_agg(0.8, md, 2.0, f), _agg(0.86, md + 0.02, 2.2, f)], sc, me, rw)
                )
    return rows


def test_write_tables_files_and_layout(tmp_path):
    rows = _rows()
    md = write_tables(rows, str(tmp_path), title="Table I")
    assert sorted(os.listdir(tmp_path)) == ["table.csv", "table.md", "table.tex"]
    with open(tmp_path / "table.csv") as f:
        header = next(csv.reader(f))
    with open(PAPER1) as f:
        paper_header = next(csv.reader(f))
    assert header[: len(paper_header)] == paper_header
    assert "SC045_front" not in header
    back = read_table_csv(str(tmp_path / "table.csv"))
    assert len(back) == len(rows) and back[0]["SR"] == pytest.approx(0.83)
    # markdown: one line per reward, rewards in canonical order within a group
    lines = [ln for ln in md.splitlines() if ln.startswith("| Circle crossing | AttnGraph")]
    assert [ln.split("|")[3].strip() for ln in lines] == ["Base", "R_d", "R_p"]
    assert "0.83 ± 0.03" in md and "**0.66 ± 0.01**" in md  # best MD bold
    tex = (tmp_path / "table.tex").read_text()
    assert "\\toprule" in tex and "\\bottomrule" in tex and "\\multirow{3}{*}{AttnGraph}" in tex
    assert "$\\mathbf{0.66 \\pm 0.01}$" in tex and "\\textit{Corridor}" in tex
    assert tex.count("&") > 0 and tex.count("\\\\") >= len(rows) + 4
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    assert oct(os.stat(tmp_path / "table.csv").st_mode & 0o777) == oct(0o644)


def test_write_tables_front_back_columns(tmp_path):
    write_tables(_rows(with_fb=True), str(tmp_path))
    with open(tmp_path / "table.csv") as f:
        header = next(csv.reader(f))
    i = header.index("SC045_std")
    assert header[i + 1 : i + 5] == [
        "SC045_front",
        "SC045_front_std",
        "SC045_back",
        "SC045_back_std",
    ]
    assert "SC$^{F}_{0.45}$" in (tmp_path / "table.tex").read_text()


def test_compare_to_paper_trends():
    checks = compare_to_paper(_rows(), str(PAPER1), rewards=["proxemic"])
    md = [c for c in checks if c["metric"] == "MD"]
    assert len(md) == 4  # 2 scenarios x 2 methods
    assert all(c["agree"] and c["better"] for c in md)  # R_p raises MD, as in the paper
    sr = [c for c in checks if c["metric"] == "SR"]
    assert all(c["ours_sign"] == 0 for c in sr)  # equal SR in our fake rows
    assert "Same trend as the paper" in format_comparison(checks)


def test_metrics_to_row_pipeline():
    t = np.arange(41) * 0.25
    r = np.stack([t - 5, 0 * t], -1)
    h = np.tile([[0.0, 0.8]], (41, 1, 1))
    aggs = [aggregate([episode_metrics(r, h)] * 3) for _ in range(2)]
    row = summarise_seeds(aggs, "circle_crossing", "attngraph", "base")
    assert row["MD"] == pytest.approx(0.2) and row["SC045"] == pytest.approx(12.5)
    assert row["SC045_front"] == pytest.approx(100.0)


# ----------------------------------------------------------------------------- plots
from multiprox.eval import plots  # noqa: E402


def _episode(n=21, h=3, walls=False):
    t = np.arange(n) * 0.25
    robot = np.stack([0 * t, t - 2.5], -1)
    hum = np.zeros((n, h, 2))
    for j in range(h):
        hum[:, j] = np.stack([np.full(n, j - 1.0), 2.5 - t], -1)
    det = np.zeros((n, h), bool)
    det[::2, :1] = True
    ep = {
        "robot_xy": robot,
        "human_xy": hum,
        "detected": det,
        "goal": (0.0, 2.5),
        "outcome": "success",
    }
    if walls:
        ep["walls"] = [np.array([[-3, -3], [-2.8, -3], [-2.8, 3], [-3, 3]])]
    return ep


def test_plot_trajectories(tmp_path):
    p = tmp_path / "traj.png"
    eps = {"Base": _episode(), "R_p": _episode(walls=True), "none": _episode(h=0)}
    fig = plots.plot_trajectories(eps, str(p), stride=5)
    assert p.stat().st_size > 1000
    assert [a.get_title().split(" (")[0] for a in fig.axes[:3]] == ["Base", "R_p", "none"]
    # multi-robot episode and drawing into given axes
    ep = _episode()
    ep["robot_xy"] = np.stack([ep["robot_xy"], ep["robot_xy"] + 1], 1)
    ep["goal"] = [(0, 2.5), (1, 3.5)]
    ep["detected"] = np.stack([ep["detected"], ~ep["detected"]], 1)
    fig2 = plots.plot_trajectories([ep], None, extent=(-4, 4, -4, 4))
    assert fig2.axes[0].get_xlim() == (-4, 4)


def test_animate_episode(tmp_path):
    from PIL import Image

    p = tmp_path / "ep.gif"
    plots.animate_episode(_episode(n=9), str(p), fov_range=3.0, fov_angle=np.pi / 2, dpi=30, figsize=(2, 2))
    with Image.open(p) as im:
        assert im.n_frames == 9
    plots.animate_episode(_episode(n=9, h=0), str(p), stride=4, dpi=30, figsize=(2, 2))
    with Image.open(p) as im:
        assert im.n_frames == 3  # steps 0, 4, 8
    with pytest.raises(ValueError, match="radians"):
        plots.animate_episode(_episode(n=3), str(p), fov_angle=120.0)


def test_plot_metric_vs_param_and_heatmaps(tmp_path):
    x = [5, 10, 15]
    curves = {
        "base": np.array([[0.9, 0.8, 0.7], [0.92, 0.78, 0.72]]),
        "R_p": ([0.95, 0.9, 0.8], [0.01, 0.02, 0.03]),
        "mean only": {"mean": [0.5, 0.6, 0.7]},
    }
    fig = plots.plot_metric_vs_param(x, curves, str(tmp_path / "c.png"), "SR", "humans")
    _assert_picture(tmp_path / "c.png")
    assert len(fig.axes[0].lines) == 3
    with pytest.raises(ValueError):
        plots.plot_metric_vs_param(x, {"bad": [1, 2]}, None, "SR", "humans")
    plots.plot_metrics_vs_param(x, {"SR": curves, "MD": curves}, str(tmp_path / "g.png"), "N")
    angles = np.radians([90, 180, 360])
    ranges = [3.0, 5.0]
    sr = np.array([[0.5, 0.6], [0.7, np.nan], [0.8, 0.9]])
    fig = plots.plot_heatmaps(angles, ranges, sr, sr * 0.5, str(tmp_path / "h.png"), sr_std=sr * 0.1)
    _assert_picture(tmp_path / "h.png")
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "0.50\n±0.05" in texts and len(texts) == 5
    with pytest.raises(ValueError):
        plots.plot_heatmaps(angles, ranges, sr.T, sr, None)
    with pytest.raises(ValueError, match="radians"):
        plots.plot_heatmaps([90, 180, 360], ranges, sr, sr, None)


def test_single_seed_rows_show_no_std_and_the_note_says_so():
    from multiprox.eval.tables import format_markdown

    one = [summarise_seeds([_agg(0.8, 0.5)], "circle_crossing", "attngraph", "proxemic"),
           summarise_seeds([_agg(0.6, 0.4)], "circle_crossing", "straight", "-")]  # fmt: skip
    md = format_markdown(one)
    assert "±" not in md.split("\n\n")[0]  # no ± in the table body
    assert "One training seed per row (no std)." in md and "bold" not in md
    seeds = ([_agg(0.8, 0.5), _agg(0.9, 0.6)], [_agg(0.7, 0.5), _agg(0.7, 0.5)])
    two = [summarise_seeds(a, "corridor", "attngraph", rw) for a, rw in zip(seeds, ("base", "proxemic"))]
    md2 = format_markdown(two)
    assert "0.85 ± 0.05" in md2 and "n_seeds = 2" in md2 and "bold: best" in md2


def _assert_picture(path):
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "PNG" and min(im.size) > 100
        assert np.asarray(im.convert("L")).std() > 1.0  # something drawn, not a blank canvas


def _progress(d, steps, success):
    d.mkdir(parents=True)
    lines = ["update,env_steps,success_rate,timeout_rate,mean_return"]
    lines += [f"{i},{x},{s},{1 - s},{10 * s}" for i, (x, s) in enumerate(zip(steps, success))]
    (d / "progress.csv").write_text("\n".join(lines) + "\n")


def test_learning_curves_group_seeds_smooth_and_interpolate(tmp_path):
    from multiprox.eval.plots import learning_curves, plot_learning_curves

    # two seeds of one group (different lengths: the grid stops at the shorter), one other run
    _progress(tmp_path / "cc-base-s0", [100, 200, 300, 400], [0.0, 1.0, 0.0, 1.0])
    _progress(tmp_path / "cc-base-s1", [100, 200, 300], [1.0, 1.0, 1.0])
    _progress(tmp_path / "cc-rp-s0", [100, 200], [0.5, float("nan")])
    runs = sorted(tmp_path.iterdir())
    d = learning_curves(runs, ("success_rate", "mean_return"), smooth=2, points=3)
    assert sorted(d) == ["cc-base", "cc-rp"] and d["cc-base"]["n_seeds"] == 2
    np.testing.assert_allclose(d["cc-base"]["env_steps"], [0.0, 150.0, 300.0])
    # seed 0 smoothed over 2 rows: [0, 0.5, 0.5, 0.5]; at x = 150 -> 0.25, at 300 -> 0.5; x = 0
    # is before the first row -> NaN
    sr = d["cc-base"]["curves"]["success_rate"]
    np.testing.assert_allclose(sr[0], [np.nan, 0.25, 0.5])
    np.testing.assert_allclose(sr[1], [np.nan, 1.0, 1.0])
    np.testing.assert_allclose(d["cc-base"]["curves"]["mean_return"][0], [np.nan, 2.5, 5.0])
    # a NaN row is skipped by the moving average, not propagated
    np.testing.assert_allclose(d["cc-rp"]["curves"]["success_rate"][0], [np.nan, 0.5, 0.5])
    fig = plot_learning_curves(runs, str(tmp_path / "c.png"), ("success_rate",), smooth=2)
    assert (tmp_path / "c.png").stat().st_size > 1000 and len(fig.axes[0].lines) == 2
    with pytest.raises(ValueError, match="no column 'bogus'"):
        learning_curves(runs, ("bogus",))


def test_curves_command(tmp_path, capsys):
    from multiprox.cli import main

    _progress(tmp_path / "r-s0", [100, 200, 300], [0.0, 0.5, 1.0])
    assert main(["curves", str(tmp_path / "r-s0"), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").is_file()
    assert main(["curves", str(tmp_path / "missing")]) == 2
    assert "no progress.csv in run folder" in capsys.readouterr().err


def test_variant_rows_are_labelled_ordered_by_value_and_kept_out_of_the_paper_comparison(tmp_path):
    from multiprox.eval.tables import format_latex, format_markdown

    def row(reward, sr, variant=None):
        r = summarise_seeds([_agg(sr, 0.5), _agg(sr, 0.5)], "circle_crossing", "attngraph", reward)
        return {**r, "variant": variant} if variant else r

    # listed out of order; lambda 7.5 must come before 15 (by value, not as text)
    rows = [row("proxemic", 0.5, "lam=15"), row("base", 0.8), row("proxemic", 0.7, "lam=7.5")]
    md = format_markdown(rows)
    body = [line for line in md.splitlines() if line.startswith("| Circle")]
    assert [line.split(" | ")[2] for line in body] == ["Base", "R_p [lam=7.5]", "R_p [lam=15]"]
    tex = format_latex([{**rows[0], "variant": "potential_weight=1"}], "t")
    assert "& $R_p$ [potential\\_weight=1] &" in tex  # escaped for LaTeX
    write_tables(rows, str(tmp_path))
    with open(tmp_path / "table.csv", newline="") as f:
        got = [(r["reward"], r["variant"]) for r in csv.DictReader(f)]
    assert sorted(got) == [("base", ""), ("proxemic", "lam=15"), ("proxemic", "lam=7.5")]
    back = read_table_csv(str(tmp_path / "table.csv"))
    assert {r["variant"] for r in back} == {"", "lam=15", "lam=7.5"}  # text, not a number
    # numbers in exponent form and inside names order by value too
    from multiprox.eval.tables import _natural

    assert sorted(["lr=0.0003", "lr=1e-05", "lr=2e-06"], key=_natural) == [
        "lr=2e-06",
        "lr=1e-05",
        "lr=0.0003",
    ]
    assert sorted(["x/lam-15-s0", "x/lam-3-s0"], key=_natural) == ["x/lam-3-s0", "x/lam-15-s0"]
    crowd = {**rows[1], "method": "attngraph [meets: social_force, blind to robots]"}
    assert "| AttnGraph [meets: social_force, blind to robots] |" in format_markdown([crowd])
    # without variants the CSV has no such column (existing tables unchanged)
    write_tables(rows[1:2], str(tmp_path))
    assert "variant" not in (tmp_path / "table.csv").read_text().splitlines()[0]
    # a lambda of a sweep is not the paper's R_p: no trend check for it
    assert compare_to_paper(rows, str(PAPER1), rewards=["proxemic"]) == []
    plain = [rows[1], row("proxemic", 0.7)]
    assert compare_to_paper(plain, str(PAPER1), rewards=["proxemic"])
