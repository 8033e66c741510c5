"""Small shared helpers: atomic file writes, stale temporary files, folder locks, torch devices."""

from __future__ import annotations

import errno
import hashlib
import math
import os
import re
import socket
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from multiprox.contract import ConfigError


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: str | os.PathLike, suffix: str = ".tmp"):
    """The one atomic writer: yields a temporary path in ``path``'s folder to write to (by any
    means: our own writes, ``savefig``, an animation writer); when the block succeeds the file
    gets the mode of an ordinary new file (0666 less the umask, e.g. 0644, not mkstemp's 0600)
    and replaces ``path`` in one ``os.replace``; when it fails the temporary file is removed.
    A process killed inside the block leaves ``.NAME.XXXXXXXX<suffix>`` behind, which
    :func:`remove_stale_temp_files` deletes (``suffix`` may carry a format extension, e.g.
    ``".tmp.png"``, for writers that infer the format from the name)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and e.filename is None and e.errno is not None:
            # a full disk (ENOSPC), a quota (EDQUOT), an I/O error: name the file it was writing
            raise type(e)(e.errno, e.strerror or str(e), str(path)) from e
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically and durably (:func:`atomic_output`, fsync)."""
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def file_sha256(path: str | os.PathLike) -> str:
    """The hex sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def remove_stale_temp_files(folder: str | os.PathLike, names) -> list[Path]:
    """Delete the temporary files that :func:`atomic_write_bytes` left in ``folder`` for the
    files ``names`` (a kill between mkstemp and os.replace). Returns the removed paths. Call it
    only where no other process is writing those files."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    pats = [re.compile(r"^\." + re.escape(n) + r"\.[A-Za-z0-9_]+\.tmp$") for n in names]
    removed = []
    for p in folder.iterdir():
        if p.is_file() and any(r.match(p.name) for r in pats):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


LOCK_NAME = ".multiprox.lock"


class FolderBusyError(OSError):
    """Another process holds the folder's lock (it is training or resuming there)."""


class LockFileError(OSError):
    """The lock file is a symbolic link or not a regular file: it is not opened (a lock that
    followed a link would truncate the file it points to)."""


_UNLOCKABLE_WARNED: set[str] = set()


class FolderLock:
    """An exclusive advisory lock on a folder, held by one process at a time.

    ``FolderLock(folder)`` takes ``fcntl.flock`` on ``folder/.multiprox.lock`` without waiting
    and records ``pid host`` in it; a second process (or a second lock in this one) raises
    :class:`FolderBusyError` naming the folder and the holder. The kernel drops the lock when its
    process dies, so a killed run never leaves a stale lock; the file itself stays (removing it
    would let two processes lock two different files). ``wait=True`` blocks until the lock is
    free (for short critical sections, such as a read-modify-write of a shared file); ``name``
    picks another lock file. Where locks cannot be taken at all (no ``fcntl`` on Windows, a file
    system without ``flock``: ENOLCK, EOPNOTSUPP) the lock is a no-op, with one warning per file
    system error, rather than refusing every run."""

    def __init__(self, folder: str | os.PathLike, name: str = LOCK_NAME, wait: bool = False):
        self._fd: int | None = None
        self.folder = Path(folder)
        self.path = self.folder / name
        try:
            import fcntl
        except ImportError:  # pragma: no cover -- not on POSIX
            return
        # never through a symbolic link, never anything but a regular file (O_NONBLOCK: a FIFO
        # or a device planted there does not block the open)
        flags = os.O_RDWR | os.O_CREAT | os.O_NONBLOCK
        flags |= getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NOCTTY", 0)
        try:
            fd = os.open(self.path, flags, 0o666)
        except OSError as e:
            if e.errno == errno.ELOOP or os.path.islink(self.path):
                raise self._not_a_file("a symbolic link") from None
            if e.errno == errno.EISDIR:
                raise self._not_a_file("a folder") from None
            if not (isinstance(e, PermissionError) or e.errno == errno.EROFS):
                raise  # e.g. a missing folder
            self._unlockable(e)  # a read-only folder: nobody can write there either
            return
        try:
            import stat

            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise self._not_a_file("not a regular file")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 200).decode("utf-8", "replace").strip() or "unknown"
                pid, _, host = holder.partition(" ")
                raise FolderBusyError(
                    f"{self.folder} is in use by another process (pid {pid}"
                    + (f" on {host}" if host else "")
                    + "); wait for it to finish or stop it first"
                ) from None
            except OSError as e:  # the file system cannot lock (ENOLCK, EOPNOTSUPP, ...)
                os.close(fd)
                self._unlockable(e)
                return
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        except BaseException:
            try:
                os.close(fd)
            except OSError:
                pass
            raise
        self._fd = fd

    def _not_a_file(self, what: str) -> LockFileError:
        return LockFileError(
            f"lock file {self.path} is {what}; refusing to use it (remove it: a lock file is a plain "
            "file that the trainer creates)",
        )

    def _unlockable(self, e: OSError) -> None:
        """Go on unlocked; warn once per kind of error."""
        key = f"{type(e).__name__}: {e.strerror or e}"
        if key not in _UNLOCKABLE_WARNED:
            _UNLOCKABLE_WARNED.add(key)
            import warnings

            warnings.warn(
                f"cannot lock {self.path} ({key}); going on without the one-process-per-folder guard there",
                stacklevel=3,
            )

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Drop the lock (idempotent)."""
        fd = getattr(self, "_fd", None)
        if fd is not None:
            self._fd = None
            try:
                import fcntl

                fcntl.flock(fd, fcntl.LOCK_UN)  # also for a forked child holding a copy of fd
            except (ImportError, OSError):  # pragma: no cover
                pass
            os.close(fd)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:  # noqa: BLE001 -- interpreter shutdown: modules may be gone
            pass


def resolve_torch_device(name: str, what: str = "device"):
    """A ``torch.device`` for ``name`` ("cpu", "cuda", "cuda:1", "auto" = CUDA if available).
    Errors are :class:`ConfigError` naming ``what`` (the config key or the flag) -- a missing CUDA
    is said as such."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"{what} {name!r} is not a torch device (e.g. cpu, cuda, cuda:1, auto)") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(
                f"{what} is {name!r} but CUDA is not available on this machine "
                "(torch.cuda.is_available() is False); use cpu"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(
                f"{what} is {name!r} but this machine has {torch.cuda.device_count()} CUDA device(s)"
            )
    return dev


#: Environment variable capping "all cores" (``train.update_threads = 0``, ``numba_threads = 0``):
#: ``multiprox sweep --workers N`` sets it in each worker process.
MAX_THREADS_ENV = "MULTIPROX_MAX_THREADS"


#: Exceptions of modules above this one that report bad input, as (module, class): a module not
#: imported raised none of its own, so :func:`user_error` looks them up without importing them.
INPUT_ERRORS = (("multiprox.mappo.checkpoint", "CheckpointError"), ("multiprox.zoo", "ZooError"))


def user_error(e: BaseException) -> bool:
    """Whether ``e`` reports bad input (config, files, checkpoints, zoo entries) rather than a bug:
    the errors the commands print as one line."""
    import yaml

    if isinstance(e, (ConfigError, OSError, yaml.YAMLError)):
        return True
    return any(isinstance(e, getattr(sys.modules[m], c)) for m, c in INPUT_ERRORS if m in sys.modules)


def available_cores() -> int:
    """The cores this process may use: its CPU affinity, capped by ``OMP_NUM_THREADS`` (Ray sets
    it to a task's ``num_cpus``) and :data:`MAX_THREADS_ENV` when they are set."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        n = os.cpu_count() or 1
    for var in ("OMP_NUM_THREADS", MAX_THREADS_ENV):
        try:
            cap = int(os.environ.get(var, "0"))
        except ValueError:
            cap = 0
        if cap > 0:
            n = min(n, cap)
    return max(1, n)


def set_numba_threads(n: int) -> int:
    """Limit numba's parallel kernels to ``n`` threads (0: :func:`available_cores`), at most the
    size of numba's pool; returns the number set."""
    import numba

    n = available_cores() if n == 0 else n
    n = max(1, min(int(n), int(numba.config.NUMBA_NUM_THREADS)))
    numba.set_num_threads(n)
    return n


def jsonable(x):
    """Plain JSON types (dicts with string keys, lists, numbers, strings, None); numpy scalars and
    arrays become Python ones, non-finite floats become None, anything else its ``str``."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if x is None or isinstance(x, (int, str)):
        return x
    return str(x)
