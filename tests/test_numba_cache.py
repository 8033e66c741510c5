"""The numba cache cannot break (multiprox/jit.py): several processes at once, of two CPU kinds
(native and ``NUMBA_CPU_NAME=generic``), compile into and load from one empty cache folder over
several rounds, and every kernel still agrees with its reference; a corrupt cached kernel is
recompiled instead of failing; every cached kernel is a top-level function with a cache index of
its own, in the package's cache folder (never in the source tree)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import multiprox.env.orca
import multiprox.env.scenarios
import multiprox.env.social_force
import multiprox.env.step_kernels
import multiprox.graph.segment_attention
import multiprox.reward.proxemic
from multiprox import jit

WORKER = Path(__file__).with_name("cache_worker.py")
MODULES = (
    multiprox.env.orca,
    multiprox.env.scenarios,
    multiprox.env.social_force,
    multiprox.env.step_kernels,
    multiprox.reward.proxemic,
    multiprox.graph.segment_attention,
)


def _start(cache, seed, generic=False):
    env = {**os.environ, jit.CACHE_ENV: str(cache), "NUMBA_NUM_THREADS": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_CPU_NAME", None)
    if generic:
        env["NUMBA_CPU_NAME"] = "generic"
    return subprocess.Popen([sys.executable, str(WORKER), str(seed)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _finish(p):
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, (p.returncode, out, err[-3000:])
    res = json.loads(out.strip().splitlines()[-1])
    assert res["ok"], res
    return err


def test_processes_of_two_cpu_kinds_share_one_empty_cache_folder_over_rounds(tmp_path):
    cache = tmp_path / "cache"
    for rnd in range(3):  # round 0 compiles (all four at once), the later ones load and check
        procs = [_start(cache, 10 * rnd + i, generic=i % 2 == 1) for i in range(4)]
        for p in procs:
            err = _finish(p)
            assert "recompiling" not in err, err  # nothing was broken, so nothing was recovered
    folders = sorted(d.name for d in cache.iterdir())
    assert folders == [f"numba-{numba.__version__}-generic", f"numba-{numba.__version__}-{jit._cpu_name()}"]
    for d in folders:  # every kernel of each CPU kind is cached
        names = {f.name.split("-")[0] for f in (cache / d).rglob("*.nbi")}
        assert {"proxemic._cost_iso", "proxemic._cost_aniso", "orca._orca_kernel",
                "social_force._sf_kernel"} <= names, names  # fmt: skip


def test_a_corrupt_cached_kernel_is_recompiled_not_fatal(tmp_path):
    cache = tmp_path / "cache"
    _finish(_start(cache, 1))
    native = cache / f"numba-{numba.__version__}-{jit._cpu_name()}"
    broken = [
        f for f in native.rglob("*.nbc") if f.name.startswith(("proxemic._cost_aniso", "orca._orca_kernel"))
    ]
    assert broken
    for f in broken:
        f.write_bytes(b"\x80\x04not a pickle" + f.read_bytes()[: len(f.read_bytes()) // 3])
    err = _finish(_start(cache, 2))
    assert "_cost_aniso failed" in err and "_orca_kernel failed" in err and "recompiling" in err, err
    assert "recompiling" not in _finish(_start(cache, 3))  # the recompiled kernels were cached again


def test_every_cached_kernel_is_top_level_and_cached_in_the_package_folder():
    found = 0
    for mod in MODULES:
        for name, obj in vars(mod).items():
            if (
                not isinstance(obj, numba.core.registry.CPUDispatcher)
                or obj.py_func.__module__ != mod.__name__
            ):
                continue
            found += 1
            assert "<locals>" not in obj.py_func.__qualname__, obj.py_func.__qualname__
            cache = obj._cache
            if obj.targetoptions.get("inline") == "always" and type(cache).__name__ == "NullCache":
                continue  # inlined helpers (no code of their own)
            assert type(cache).__name__ == "FunctionCache", (name, type(cache))
            path = Path(cache._cache_path)
            assert jit.cache_dir() is not None and jit.cache_dir() in path.parents, (name, path)
            assert Path(mod.__file__).parent not in path.parents  # not the source tree
    assert found >= 15


def test_cache_folder_names_the_cpu_and_can_be_turned_off(tmp_path):
    code = "from multiprox import jit; print(jit.cache_dir())"
    env = {**os.environ, jit.CACHE_ENV: str(tmp_path), "NUMBA_CPU_NAME": "generic"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == str(tmp_path / f"numba-{numba.__version__}-generic")
    env[jit.CACHE_ENV] = "0"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    env[jit.CACHE_ENV] = str(ro)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    if os.geteuid() != 0:  # root writes anywhere
        assert out.stdout.strip() == "None"


def test_kernel_refuses_its_own_cache_option():
    with pytest.raises(TypeError, match="caches by itself"):
        jit.kernel(cache=True)
