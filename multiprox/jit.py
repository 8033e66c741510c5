"""numba kernels that cache safely: one cache folder per numba version and CPU, and recovery.

Every compiled kernel of the package is declared with :func:`kernel` instead of
``numba.njit(cache=True)``; the Python-side entry points call it through :func:`run`.

* **Where the cache lives.** ``<root>/numba-<numba version>-<CPU name>``, with ``<root>`` the
  first of ``MULTIPROX_NUMBA_CACHE`` (a folder; ``0`` turns caching off), ``NUMBA_CACHE_DIR``,
  ``$XDG_CACHE_HOME/multiprox`` and ``~/.cache/multiprox``. The CPU name is the one numba compiles
  for (``NUMBA_CPU_NAME`` when set, e.g. ``generic``, otherwise the host's). So machines of
  several CPU kinds sharing a home folder (a cluster), or a ``NUMBA_CPU_NAME=generic`` process
  beside a native one, never write into one cache index, and the source tree holds no cache at
  all (numba's default is ``__pycache__`` beside the source, which every process of a checkout
  shares). Only this package's kernels use the folder: numba's global configuration is left as
  it was. When the folder cannot be created or written, the kernels compile in each process.
* **One cache index per kernel.** Kernels are top-level functions with names of their own (no
  closures compiled twice under one name, which numba tells apart only by a hash of their
  closure variables). A function compiled twice, serial and parallel
  (:func:`serial_and_parallel`), is compiled the second time as a copy with a name of its own.
* **Recovery.** When a kernel loaded from the cache fails (a corrupt or truncated file, a
  half-written index, machine code that does not fit this process), :func:`run` warns once,
  drops that kernel's cache entries, recompiles it and calls it again; a second failure is
  raised as it is.

``tests/test_numba_cache.py`` starts several processes at once (some with
``NUMBA_CPU_NAME=generic``) on one empty cache folder, over several rounds, and checks every
kernel against its reference; it also corrupts a cached kernel and checks the recovery.
"""

from __future__ import annotations

import os
import tempfile
import types
import warnings
from pathlib import Path

import numba

__all__ = ["CACHE_ENV", "cache_dir", "kernel", "run", "serial_and_parallel", "specialised"]

#: Environment variable: the cache root folder, or ``0`` / ``off`` for no caching.
CACHE_ENV = "MULTIPROX_NUMBA_CACHE"


def _cpu_name() -> str:
    name = numba.config.CPU_NAME
    if not name:
        import llvmlite.binding as ll

        name = ll.get_host_cpu_name()
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name)) or "unknown"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError:
        return False
    return True


def cache_dir() -> Path | None:
    """The folder this process's kernels cache into, or None (caching off or impossible)."""
    root = os.environ.get(CACHE_ENV, "").strip()
    if root.lower() in ("0", "off", "false", "no"):
        return None
    if not root:
        root = os.environ.get("NUMBA_CACHE_DIR", "").strip()
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
        root = str(Path(xdg) / "multiprox") if xdg else str(Path.home() / ".cache" / "multiprox")
    path = Path(root).expanduser() / f"numba-{numba.__version__}-{_cpu_name()}"
    return path if _writable(path) else None


_CACHE_DIR = cache_dir()


def kernel(**options):
    """``numba.njit(**options)``, cached in :func:`cache_dir` (``cache=`` is not accepted)."""
    if "cache" in options:
        raise TypeError("kernel() caches by itself: do not pass cache=")

    def decorate(func):
        dispatcher = numba.njit(**options)(func)
        if _CACHE_DIR is not None and hasattr(dispatcher, "enable_caching"):  # not NUMBA_DISABLE_JIT
            saved = numba.config.CACHE_DIR
            numba.config.CACHE_DIR = str(_CACHE_DIR)  # read once, when the locator is made
            try:
                dispatcher.enable_caching()
            finally:
                numba.config.CACHE_DIR = saved
        return dispatcher

    return decorate


def serial_and_parallel(func, **options):
    """Two kernels of one function whose loop over independent items is a ``prange``: the serial
    one (``prange`` runs as ``range``) named as ``func``, and the one over the numba threads named
    ``<func>_parallel``. One body, so the same code gives the same bits; each has a cache index of
    its own (numba names a cache after the function)."""
    name = func.__name__ + "_parallel"
    copy = types.FunctionType(func.__code__, func.__globals__, name, func.__defaults__, func.__closure__)
    copy.__qualname__ = func.__qualname__ + "_parallel"
    copy.__module__, copy.__doc__, copy.__kwdefaults__ = func.__module__, func.__doc__, func.__kwdefaults__
    return kernel(**options)(func), kernel(parallel=True, **options)(copy)


def specialised(func, suffix: str, constants: dict, **options):
    """A kernel of a copy of ``func`` named ``<func>_<suffix>`` whose module globals also hold
    ``constants``: numba compiles a global as a constant, so loop bounds given this way are known
    at compile time (unrolled, vectorised). One body for every specialisation; each has a cache
    index of its own (the suffix must name the constants, e.g. ``h4x16``)."""
    name = f"{func.__name__}_{suffix}"
    scope = {**func.__globals__, **constants}
    copy = types.FunctionType(func.__code__, scope, name, func.__defaults__, func.__closure__)
    copy.__qualname__ = f"{func.__qualname__}_{suffix}"
    copy.__module__, copy.__doc__, copy.__kwdefaults__ = func.__module__, func.__doc__, func.__kwdefaults__
    return kernel(**options)(copy)


_recovered: set[str] = set()


def run(dispatcher, *args):
    """``dispatcher(*args)``; if that fails, recompile the kernel without its cache and retry once."""
    try:
        return dispatcher(*args)
    except Exception as exc:  # noqa: BLE001  (any failure of cached machine code: see the module doc)
        name = getattr(dispatcher, "__qualname__", repr(dispatcher))
        if name in _recovered:
            raise
        _recovered.add(name)
        warnings.warn(
            f"multiprox: the numba kernel {name} failed ({type(exc).__name__}: {str(exc)[:200]}); "
            f"recompiling it without its cache ({_CACHE_DIR})",
            RuntimeWarning,
            stacklevel=2,
        )
        dispatcher.recompile()
        return dispatcher(*args)
