"""A training run's folder: its file names (the one registry of them), its lock, and what a
fresh, resumed, restarted or extended run does to it.

    RUN/config.yaml            the resolved config (written at start)
    RUN/progress.csv           one row per train.log_every updates
    RUN/tb/                    TensorBoard (train.tensorboard, when installed)
    RUN/checkpoint.pt          the latest resume checkpoint; checkpoint.prev.pt the one before it
                               (both removed when the run finishes: final.pt holds the same state)
    RUN/final.pt               the finished run's checkpoint; RUN/summary.json its summary
    RUN/snapshots/update_NNNNNN.pt   model-only snapshots (train.snapshot_every)
    RUN/eval/                  evaluations (the evaluation cache, multiprox eval's tables)
    RUN/error.txt              the traceback of a sweep run's last failure
    RUN/.multiprox.lock        the folder lock (:class:`multiprox.utils.FolderLock`)

A fresh run refuses a folder that already holds run output (:func:`refuse_existing_run`); a
resume of a run killed before its first checkpoint restarts it from update 0
(:func:`restart_without_checkpoint`); a resumed run drops the log rows and snapshots written
after its checkpoint (:func:`truncate_progress`, :func:`truncate_snapshots`); a finished run keeps
no resume checkpoint (:func:`drop_resume_checkpoints`: ``final.pt`` is a full one); an extended
finished run copies its ``final.pt`` to ``checkpoint.pt`` and moves it to the snapshots first
(:func:`supersede_finished_run`). The file
names and formats are those of every earlier version, so folders written before this module
existed read and resume unchanged.

This module imports nothing from the rest of :mod:`multiprox.mappo`: checkpoint loading
(:mod:`multiprox.mappo.checkpoint`) takes its names from here.
"""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
import warnings
from pathlib import Path

import yaml

from multiprox.config import RUNTIME_KEYS, ConfigError, flat_config, load_config
from multiprox.utils import LOCK_NAME, FolderBusyError, FolderLock, atomic_write_bytes, atomic_write_text

CONFIG = "config.yaml"
PROGRESS = "progress.csv"
TENSORBOARD = "tb"
LATEST = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"  # checkpoint.previous_path(LATEST): the rotation's name
FINAL = "final.pt"
SUMMARY = "summary.json"
SNAPSHOTS = "snapshots"  # RUN/snapshots/update_NNNNNN.pt (train.snapshot_every)
EVAL = "eval"
ERROR = "error.txt"
LOCK = LOCK_NAME
CORRUPT_SUFFIX = ".corrupt"  # a bad file kept beside the run: NAME.corrupt

# What a run writes into its folder; a fresh run refuses a folder that holds any of them.
RUN_OUTPUTS = (CONFIG, PROGRESS, TENSORBOARD, LATEST, PREVIOUS, FINAL, SUMMARY, SNAPSHOTS)
# removed when a run restarts from update 0
LOG_OUTPUTS = (PROGRESS, TENSORBOARD, SUMMARY, SNAPSHOTS)
# Config keys that may differ between a run and its resumption (they do not change the result,
# except total_steps, which extends or shortens the run).
RESUMABLE_KEYS = ("train.total_steps",) + RUNTIME_KEYS

_SNAPSHOT = re.compile(r"update_(\d+)\.pt")
_SNAPSHOT_TEMP = re.compile(r"\.update_\d+\.pt\.\w+\.tmp")


def snapshot_path(out_dir: str | os.PathLike, update: int) -> Path:
    return Path(out_dir) / SNAPSHOTS / f"update_{update:06d}.pt"


def snapshot_update(name: str) -> int | None:
    """The update of a snapshot file name ``update_NNNNNN.pt``, None for any other name."""
    m = _SNAPSHOT.fullmatch(name)
    return int(m.group(1)) if m else None


def run_outputs(out_dir: str | os.PathLike) -> list[str]:
    """The names of :data:`RUN_OUTPUTS` present in ``out_dir``."""
    out = Path(out_dir)
    return [n for n in RUN_OUTPUTS if (out / n).exists()]


def run_state(run_dir: str | os.PathLike) -> str:
    """``complete`` (final.pt), ``interrupted`` (a checkpoint, or the output of a run killed
    before its first one: config.yaml, progress.csv; the trainer restarts those) or ``new``."""
    d = Path(run_dir)
    if (d / FINAL).is_file():
        return "complete"
    if any((d / n).exists() for n in (LATEST, PREVIOUS, CONFIG, PROGRESS)):
        return "interrupted"
    return "new"


def config_differences(a: dict, b: dict, ignore=RESUMABLE_KEYS) -> list[str]:
    """Dotted keys whose values differ between two plain config dicts."""
    fa, fb = flat_config(a), flat_config(b)
    return sorted(k for k in set(fa) | set(fb) if k not in ignore and fa.get(k) != fb.get(k))


def check_resume_config(out_dir: Path, saved: dict, now: dict) -> None:
    """A resumed run's config must equal its checkpoint's (``saved``) but for
    :data:`RESUMABLE_KEYS`; the error lists every difference with both values."""
    diff = config_differences(saved, now)
    if diff:
        fa, fb = flat_config(saved), flat_config(now)
        desc = "; ".join(f"{k}: run {fa.get(k)!r} vs now {fb.get(k)!r}" for k in diff)
        raise ConfigError(f"cannot resume {out_dir}: config differs from the checkpoint's ({desc})")


def config_mismatch(run_dir: str | os.PathLike, cfg_dict: dict) -> list[str]:
    """Differences ``key: saved -> requested`` between a run folder's ``config.yaml`` and the
    requested config, ignoring :data:`RUNTIME_KEYS` and ``eval.*``; [] if none or no file."""
    path = Path(run_dir) / CONFIG
    if not path.is_file():
        return []
    try:
        saved = load_config(path).to_dict()
    except (ConfigError, yaml.YAMLError) as e:
        return [f"config.yaml unreadable ({e})"]
    a, b = flat_config(saved), flat_config(load_config(cfg_dict).to_dict())
    keys = sorted(
        k
        for k in set(a) | set(b)
        if k not in RUNTIME_KEYS and not k.startswith("eval.") and a.get(k) != b.get(k)
    )
    return [f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in keys]


def refuse_existing_run(out_dir: Path) -> None:
    """A fresh run may not write into a folder holding another run's output: appending to its
    log would corrupt it."""
    found = run_outputs(out_dir)
    if found:
        raise FileExistsError(
            f"{out_dir} already holds a run ({', '.join(found)}); continue it with "
            f"`multiprox train --resume {out_dir}` (train(..., resume=True)), choose another "
            f"--out folder, or delete {out_dir} to start over"
        )


def restart_without_checkpoint(out_dir: Path, cfg_dict: dict, found: list[str]) -> None:
    """A run killed before its first checkpoint: check its config, drop its log."""
    saved = out_dir / CONFIG
    if saved.is_file():
        diff = config_differences(load_config(saved).to_dict(), cfg_dict)
        if diff:
            raise ConfigError(
                f"cannot resume {out_dir}: config differs from its config.yaml ({', '.join(diff)})"
            )
    for name in LOG_OUTPUTS:
        p = out_dir / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    warnings.warn(
        f"{out_dir}: the run never reached a checkpoint; restarting it from update 0 "
        f"(its log {', '.join(n for n in found if n in LOG_OUTPUTS) or '-'} discarded)",
        stacklevel=4,
    )


def keep_corrupt(path: Path) -> Path:
    """Move a bad file out of the way, beside the run: ``NAME.corrupt``."""
    dest = path.with_name(path.name + CORRUPT_SUFFIX)
    os.replace(path, dest)
    return dest


def truncate_progress(out_dir: Path, update: int) -> None:
    """Drop log rows written after the checkpoint (by a run that was killed later), and lines
    that are not log rows (a half-written line, garbage), with a warning saying which."""
    path = out_dir / PROGRESS
    if not path.exists():
        return
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            rows = list(csv.reader(f))
    except csv.Error as e:
        rows, bad_file = [], f"{type(e).__name__}: {e}"
    else:
        bad_file = None if rows and rows[0] and rows[0][0] == "update" else "no update header"
    if bad_file is not None:  # not a log at all: kept aside, the run starts a new one
        keep_corrupt(path)
        warnings.warn(
            f"{path} is not a progress log ({bad_file[:80]}); kept as {path.name + CORRUPT_SUFFIX}, "
            "the resumed run starts a new one",
            stacklevel=4,
        )
        return
    header, keep, dropped = rows[0], [rows[0]], []
    for i, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        try:
            u = int(r[0])
        except ValueError:
            u = None
        if u is None or len(r) != len(header):
            dropped.append(i)
        elif u <= update:
            keep.append(r)
    if dropped:
        first = ",".join(rows[dropped[0] - 1])
        warnings.warn(
            f"{path}: dropped {len(dropped)} line(s) that are not log rows (line "
            f"{', '.join(map(str, dropped[:5]))}{', ...' if len(dropped) > 5 else ''}; "
            f"line {dropped[0]}: {first[:60]!r})",
            stacklevel=4,
        )
    buf = io.StringIO()
    csv.writer(buf).writerows(keep)
    atomic_write_text(path, buf.getvalue())


def truncate_snapshots(out_dir: Path, update: int) -> None:
    """Drop snapshots written after the checkpoint (by a run that was killed later; the
    resumed run writes its own), and temporary files a kill left in the folder."""
    snap = out_dir / SNAPSHOTS
    if not snap.is_dir():
        return
    for p in snap.iterdir():
        u = snapshot_update(p.name)
        if (u is not None and u > update) or _SNAPSHOT_TEMP.fullmatch(p.name):
            p.unlink(missing_ok=True)


def supersede_finished_run(out_dir: Path, final_update) -> None:
    """A finished run extended (``--resume`` with a larger ``total_steps``): before its first
    new update the folder stops looking complete. ``summary.json`` is removed, then
    ``final.pt`` moves (one rename) to ``snapshots/update_NNNNNN.pt`` (its update, read by
    ``final_update(path)``, None when unreadable), where it is kept and ``multiprox snapshots``
    finds it; so a kill during the extension leaves an interrupted run (checkpoint.pt, no
    final.pt) that evaluation, ``load_policy`` and the sweep do not mistake for a finished one.
    A finished run holds no ``checkpoint.pt`` (:func:`drop_resume_checkpoints`): final.pt is
    copied to it first (atomically), so that killed extension resumes exactly from where the
    finished run stopped. An unreadable final.pt is kept as ``final.pt.corrupt``."""
    final = out_dir / FINAL
    if not final.is_file():
        return
    (out_dir / SUMMARY).unlink(missing_ok=True)
    update = final_update(final)
    if update is None:  # unreadable: keep its bytes beside the run, out of the way
        keep_corrupt(final)
        return
    latest = out_dir / LATEST
    if not latest.is_file():
        atomic_write_bytes(latest, final.read_bytes())
    dest = snapshot_path(out_dir, update)
    dest.parent.mkdir(exist_ok=True)
    os.replace(final, dest)


def drop_resume_checkpoints(out_dir: Path) -> None:
    """A finished run's folder keeps ``final.pt`` (the full training state: a resume or an
    extension starts from it), its summary, evaluations and logs, not the resume checkpoints
    ``checkpoint.pt`` / ``checkpoint.prev.pt`` (each a second copy of the state in the history
    of a repository that commits results)."""
    if not (out_dir / FINAL).is_file():
        return
    for name in (LATEST, PREVIOUS):
        (out_dir / name).unlink(missing_ok=True)


def folder_stamp(out_dir: Path) -> tuple:
    """Size and mtime of the files a trainer writes: another process resuming the run in the
    meantime changes them."""
    out = []
    for name in (LATEST, FINAL, PROGRESS):
        try:
            st = (out_dir / name).stat()
            out.append((name, st.st_size, st.st_mtime_ns))
        except OSError:
            out.append((name, None, None))
    return tuple(out)


class RunLock:
    """One process per run folder: the lock is taken when the trainer is built (a second
    trainer, e.g. a second sweep process, gets :class:`FolderBusyError` before it touches a
    file), given back when its ``run()`` returns, and taken back by a later ``run()`` of the
    same trainer unless another process trained there meanwhile."""

    def __init__(self, out_dir: Path):
        self.out = out_dir
        self.lock = FolderLock(out_dir) if out_dir.is_dir() else None
        self.released_stamp: tuple | None = None  # set when the lock was given back

    def release(self) -> None:
        """Give the lock back (idempotent)."""
        if self.lock is not None and self.lock.held:
            self.lock.release()
            self.released_stamp = folder_stamp(self.out)

    @property
    def released(self) -> bool:
        return self.released_stamp is not None

    def retake(self, update: int) -> None:
        """Take the folder back after a release, unless another process has changed it since
        (continuing from this trainer's older state, at ``update``, would overwrite it)."""
        lock = FolderLock(self.out)
        if folder_stamp(self.out) != self.released_stamp:
            lock.release()
            raise FolderBusyError(
                f"{self.out} was changed by another process since this trainer stopped at update "
                f"{update}; continue it with a new Trainer(cfg, {str(self.out)!r}, resume=True)"
            )
        self.lock, self.released_stamp = lock, None
