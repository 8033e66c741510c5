"""The model zoo: every shipped entry loads by name and drives a whole episode; export refuses what
must not enter it; the zoo files ship in the wheel (a regular, non-editable install)."""

import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import make_zoo_reference
import numpy as np
import pytest

from multiprox import zoo
from multiprox.zoo import publish
from multiprox.zoo.publish import export as zoo_export
from multiprox.cli import main
from multiprox.config import load_config
from multiprox.eval.runner import LearnedPolicy, run_suite
from multiprox.mappo.checkpoint import CheckpointError, load_policy
from multiprox.mappo.trainer import train

ENTRIES = sorted(zoo.entries())
DATA = Path(__file__).with_name("data")


def test_the_zoo_is_not_empty_and_matches_its_index():
    assert len(ENTRIES) >= 2
    assert zoo.verify() == list(zoo.entries())
    for e in zoo.entries().values():
        assert e.evaluation["episodes"] == 100 and e.evaluation["eval_seed"] == 10000
        assert e.command.startswith("multiprox ")


# Closed-loop evaluation is chaotic: a last-bit difference in a matrix product (torch and numba
# pick their kernels by CPU) changes the outcome of a few of 100 episodes. Measured (docs/zoo.md,
# "On another machine"): under ATEN_CPU_CAPABILITY=default 98-100 of 100 episodes keep their
# outcome, under NUMBA_CPU_NAME=generic 100; the index's numbers, from another machine, differ from
# this machine's by at most 3 episodes per rate. So: exactly the reference on the machine and
# library versions that wrote it (tests/make_zoo_reference.py), and elsewhere at least
# MIN_AGREEMENT of the episodes with the reference's outcome, every rate within 3 binomial standard
# errors of the index's, MD and SC_0.45 within 3 standard errors of their episode means.
REFERENCE = json.loads((DATA / "zoo_reference.json").read_text())
OPEN_LOOP = np.load(DATA / "zoo_open_loop.npz")
MIN_AGREEMENT = 0.9


def _same_kernels() -> bool:
    return make_zoo_reference.provenance() == REFERENCE["provenance"]


def test_the_reference_covers_every_entry_with_its_weights():
    assert sorted(REFERENCE["entries"]) == ENTRIES
    for name, e in zoo.entries().items():
        assert REFERENCE["entries"][name]["sha256"] == e.sha256, (
            f"rerun tests/make_zoo_reference.py for {name}"
        )


@pytest.mark.repro
@pytest.mark.parametrize("name", ENTRIES)
def test_every_zoo_entrys_recorded_evaluation_reproduces_from_its_weights(name):
    e = zoo.entries()[name]
    ref = REFERENCE["entries"][name]
    _, cfg = load_policy(f"zoo:{name}")
    ev = e.evaluation
    res = run_suite(cfg, LearnedPolicy(f"zoo:{name}"), episodes=ev["episodes"], seed=ev["eval_seed"],
                    record=False)  # fmt: skip
    agg, eps = res["aggregate"], res["episodes"]
    outcomes = [x["outcome"] for x in eps]
    if _same_kernels():  # same CPU kernels and library versions: the same bits
        assert outcomes == ref["outcomes"]
        for k, v in ref["aggregate"].items():
            assert agg[k] == pytest.approx(v, abs=1e-12), k
        return
    n = len(eps)
    agree = np.mean([a == b for a, b in zip(outcomes, ref["outcomes"])])
    assert agree >= MIN_AGREEMENT, f"{agree:.2f} of the episodes keep their outcome"
    for k in ("SR", "CR", "TO"):
        p = min(max(ev[k], 1.0 / n), 1.0 - 1.0 / n)
        assert abs(agg[k] - ev[k]) <= 3.0 * math.sqrt(p * (1.0 - p) / n), (k, agg[k], ev[k])
    for k in ("MD", "SC_0.45"):
        vals = np.array([x[k] for x in eps if x["outcome"] == "success"])
        se = vals.std(ddof=1) / math.sqrt(len(vals))
        assert abs(agg[k] - ev[k]) <= 3.0 * se, (k, agg[k], ev[k], se)


@pytest.mark.repro
@pytest.mark.parametrize("name", ENTRIES)
def test_every_zoo_entrys_actions_on_stored_observations_match(name):
    # open loop: the network alone (no closed-loop chaos), on observations stored with its actions
    obs = {k.split("/obs/", 1)[1]: OPEN_LOOP[k] for k in OPEN_LOOP.files if k.startswith(f"{name}/obs/")}
    assert obs
    got = make_zoo_reference.policy_actions(name, obs)
    np.testing.assert_allclose(got, OPEN_LOOP[f"{name}/actions"], rtol=0, atol=1e-4)


@pytest.mark.parametrize("name", ENTRIES)
def test_every_zoo_entry_loads_by_name_and_runs_an_episode(name):
    e = zoo.entries()[name]
    policy, cfg = load_policy(f"zoo:{name}")
    assert cfg.policy.network == e.network and cfg.reward.social == e.reward
    assert cfg.env.num_humans == e.num_humans and cfg.policy.preset == e.preset
    out = run_suite(cfg, LearnedPolicy(f"zoo:{name}"), episodes=1, seed=123, record=False)
    ep = out["episodes"][0]
    assert ep["outcome"] in ("success", "collision", "timeout") and np.isfinite(ep["return"])


def test_unknown_zoo_name_is_one_line_error(capsys):
    with pytest.raises(zoo.ZooError, match="unknown zoo policy 'nope'.*known: "):
        load_policy("zoo:nope")
    assert main(["eval", "--policy", "zoo:nope", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown zoo policy 'nope'" in err
    assert main(["eval", "--policy", "bogus"]) == 2
    assert "zoo:NAME" in capsys.readouterr().err


def test_zoo_list_prints_every_entry(capsys):
    assert main(["zoo"]) == 0
    out = capsys.readouterr().out
    for name in ENTRIES:
        assert f"| {name} |" in out


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    cfg = load_config(None, {"env.num_humans": 2, "policy.preset": "small", "train.total_steps": 256,
                             "train.num_worlds": 4, "train.rollout_steps": 32, "train.progress_bar": False,
                             "train.tensorboard": False})  # fmt: skip
    train(cfg, d)
    return d


def test_export_writes_a_small_model_only_entry_that_eval_reads(finished_run, tmp_path, capsys):
    zdir = tmp_path / "zoo"
    e = zoo_export(finished_run, "tiny-test", "a test", "multiprox train ...", zoo_dir=zdir,
                   episodes=3, eval_seed=7)  # fmt: skip
    path = zdir / e.file
    # an unevaluated run is evaluated on export, on the requested set, and the result cached
    cache = finished_run / "eval" / "sweep-e3-s7.json"
    assert e.evaluation["episodes"] == 3 and e.evaluation["eval_seed"] == 7
    cached = json.loads(cache.read_text())["aggregate"]
    assert e.evaluation["SR"] == cached["SR"] and e.evaluation["CR"] == cached["CR"]
    # a fresh clone gives final.pt a new mtime: the cache still matches its bytes and is reused
    os.utime(finished_run / "final.pt", ns=(1, 1))
    stamp = cache.stat().st_mtime_ns
    assert path.stat().st_size < 0.5 * (finished_run / "final.pt").stat().st_size  # no optimizer state
    assert zoo.verify(zdir) == ["tiny-test"] and e.num_humans == 2 and e.crowd == "orca, blind to robots"
    # the weights are the run's
    p_run, _ = load_policy(finished_run)
    p_zoo, _ = load_policy(path)
    for (k, a), (_, b) in zip(p_run.state_dict().items(), p_zoo.state_dict().items()):
        assert np.array_equal(a.numpy(), b.numpy()), k
    # refusals: an existing name, a bad name, an unfinished run, a tampered file
    with pytest.raises(zoo.ZooError, match="exists"):
        zoo_export(finished_run, "tiny-test", "again", "x", zoo_dir=zdir)
    zoo_export(finished_run, "tiny-test", "again", "x", zoo_dir=zdir, replace=True, episodes=3, eval_seed=7)
    assert zoo.entries(zdir)["tiny-test"].description == "again"
    assert cache.stat().st_mtime_ns == stamp  # not re-evaluated
    # --reevaluate: evaluated with this code (the same numbers here), the sweep's cache untouched
    cached_json = cache.read_text()
    cache.write_text(cached_json.replace('"SR": ', '"SR": 7.0, "_SR": '))  # a planted cached value
    fresh = zoo_export(finished_run, "tiny-test", "again", "x", zoo_dir=zdir, replace=True,
                       episodes=3, eval_seed=7, reevaluate=True)  # fmt: skip
    assert fresh.evaluation["SR"] == e.evaluation["SR"] != 7.0
    assert '"SR": 7.0' in cache.read_text()
    cache.write_text(cached_json)
    with pytest.raises(zoo.ZooError, match="lower-case"):
        zoo_export(finished_run, "Bad Name", "d", "x", zoo_dir=zdir)
    from multiprox.utils import FolderBusyError, FolderLock

    with FolderLock(finished_run):  # a trainer extending the run: the export waits for it
        with pytest.raises(FolderBusyError, match="is in use by another process"):
            zoo_export(finished_run, "tiny-busy", "d", "x", zoo_dir=zdir, episodes=3, eval_seed=7)
    assert "tiny-busy" not in zoo.entries(zdir) and not (zdir / "tiny-busy.pt").exists()
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    with pytest.raises(zoo.ZooError, match="no final.pt"):
        zoo_export(unfinished, "u", "d", "x", zoo_dir=zdir)
    raw = bytearray(path.read_bytes())
    raw[-100] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(zoo.ZooError, match="sha256"):
        zoo.verify(zdir)
    with pytest.raises(CheckpointError):
        load_policy(path)


def test_zoo_files_ship_in_the_wheel(tmp_path):
    if not ENTRIES:
        pytest.fail("the zoo is empty")
    src = tmp_path / "src"
    root = zoo.ZOO_DIR.parent.parent
    skip = (
        ".venv",
        ".git",
        "results",
        "runs",
        "mutants",
        ".numba_cache",
        "__pycache__",
        "*.egg-info",
        "build",
    )
    shutil.copytree(root, src, ignore=shutil.ignore_patterns(*skip))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (wheel,) = (tmp_path / "dist").glob("multiprox-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "multiprox/zoo/index.json" in names
    index = json.loads(zipfile.ZipFile(wheel).read("multiprox/zoo/index.json"))
    for e in index["entries"]:
        assert f"multiprox/zoo/{e['file']}" in names


# ----------------------------------------------------------------------------------------------
# issue 26: an atomic export; a zoo file that no longer matches its index; a corrupt index
# ----------------------------------------------------------------------------------------------


def _zoo_state(zdir):
    return {p.name: p.read_bytes() for p in sorted(zdir.iterdir())}


def test_a_failed_export_leaves_the_zoo_as_it_was(finished_run, tmp_path, monkeypatch):
    zdir = tmp_path / "zoo"
    e = zoo_export(finished_run, "t1", "first", "multiprox train ...", zoo_dir=zdir, episodes=3, eval_seed=7)
    before = _zoo_state(zdir)
    assert sorted(before) == ["index.json", "t1.pt"]
    monkeypatch.setattr(zoo, "MAX_BYTES", 1000)  # an oversized model: refused before any write
    with pytest.raises(zoo.ZooError, match="over 1000 bytes"):
        zoo_export(finished_run, "t1", "big", "x", zoo_dir=zdir, replace=True, episodes=3, eval_seed=7)
    assert _zoo_state(zdir) == before
    monkeypatch.undo()

    def broken(*a, **k):
        raise OSError("read-only RUN/eval")

    monkeypatch.setattr(publish, "_run_evaluation", broken)  # the evaluation fails (or is killed)
    for name, replace in (("t1", True), ("t2", False)):
        with pytest.raises(OSError, match="read-only"):
            zoo_export(
                finished_run, name, "again", "x", zoo_dir=zdir, replace=replace, episodes=3, eval_seed=7
            )
        assert _zoo_state(zdir) == before  # neither the weights, nor the index, nor a stray file
    assert zoo.entries(zdir)["t1"] == e


def test_a_zoo_file_that_does_not_match_its_index_is_refused(finished_run, tmp_path, monkeypatch, capsys):
    zdir = tmp_path / "zoo"
    e = zoo_export(finished_run, "t1", "first", "multiprox train ...", zoo_dir=zdir, episodes=3, eval_seed=7)
    monkeypatch.setattr(zoo.resolve, "__defaults__", (zdir,))
    load_policy("zoo:t1")
    shutil.copy(finished_run / "final.pt", zdir / "t1.pt")  # another valid checkpoint under the old name
    with pytest.raises(zoo.ZooError, match=r"zoo entry 't1': \S*t1\.pt does not match the sha256 in"):
        load_policy("zoo:t1")
    assert main(["eval", "--policy", "zoo:t1", "--episodes", "1", "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "does not match the sha256" in err
    (zdir / "t1.pt").unlink()
    with pytest.raises(zoo.ZooError, match="is missing"):
        load_policy("zoo:t1")
    # the new entry records where it was exported; the shipped (older) entries have no provenance
    assert set(e.provenance) >= {"cpu", "python", "torch", "numba", "numpy"}
    assert json.loads((zdir / "index.json").read_text())["entries"][0]["provenance"] == e.provenance
    assert all(x.provenance is None for x in zoo.entries().values() if x.name in ENTRIES[:1])


@pytest.mark.parametrize(
    "text,what",
    [
        ('{"format": "multiprox-zoo", "entries": [{"name": "a"', "not JSON"),
        ("[]", "an object with an 'entries' list"),
        ('{"entries": {}}', "an object with an 'entries' list"),
        ('{"entries": [3]}', "entry 0 is a int"),
        ("EXTRA", "unknown key 'extra'"),
        ("SHAPE", "'evaluation' is not an object"),
        ("PATH", "bad name or file"),
    ],
)
def test_a_corrupt_zoo_index_is_one_line_error(tmp_path, monkeypatch, capsys, text, what):
    zdir = tmp_path / "zoo"
    zdir.mkdir()
    good = json.loads((zoo.ZOO_DIR / "index.json").read_text())
    entry = dict(good["entries"][0])
    if text == "EXTRA":
        entry["extra"] = 1
    elif text == "SHAPE":
        entry["evaluation"] = [1, 2]
    elif text == "PATH":
        entry["file"] = "../../etc/passwd"
    if text in ("EXTRA", "SHAPE", "PATH"):
        text = json.dumps({"format": "multiprox-zoo", "entries": [entry]})
    (zdir / "index.json").write_text(text)
    with pytest.raises(zoo.ZooError, match="corrupt zoo index .*" + what.replace("(", r"\(")):
        zoo.entries(zdir)
    for f in (zoo.entries, zoo.verify, zoo.table, zoo.resolve):
        monkeypatch.setattr(f, "__defaults__", (zdir,))
    for argv in (["zoo"], ["eval", "--policy", "zoo:x", "--episodes", "1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "corrupt zoo index" in err and "Traceback" not in err
