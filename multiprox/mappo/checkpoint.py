"""Checkpoints: atomic writes, safe loads (``weights_only=True``), loading a trained policy.

A checkpoint is a plain dict of tensors and Python scalars/containers (no pickled objects), so it
loads with ``torch.load(path, weights_only=True)``. Keys written by the trainer:

* ``format`` ("multiprox-checkpoint"), ``version``;
* ``checksum``: {"algorithm": "sha256", "digest"}: a digest of every other entry (tensors by
  dtype, shape and bytes; other values by type and repr), verified by :func:`load_checkpoint`;
* ``config``: the resolved config as a plain dict; ``network``: {"name", "config"} (the
  constructor arguments, checked against the config on load);
* ``model`` (network state dict), ``optimizer``, ``value_normalizer`` (or None);
* ``update``, ``env_steps``, ``robot_steps``;
* ``rng``: numpy global, torch (and CUDA) states, and every world generator's bit_generator state;
* ``env``: the full world state and sensed arrays (numpy arrays as tensors);
* ``rollout``: the last observation, recurrent hidden state, reset flags and per-row episode
  accumulators, so training continues exactly where it stopped;
* ``stats``: episode statistics accumulated since the last log line.

    policy, cfg = load_policy("runs/NAME")             # or a .pt file
    action, _, _, h = policy.act(obs, h, reset, deterministic=True)

The trainer keeps the checkpoint it replaces as ``checkpoint.prev.pt`` (a hard link, so
``checkpoint.pt`` exists at every moment); a resume whose ``checkpoint.pt`` fails to load or to
verify falls back to it with a warning.
"""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from multiprox import zoo
from multiprox.config import ConfigError, load_config
from multiprox.graph import make_network
from multiprox.mappo.policy import Policy
from multiprox.mappo.run_folder import (  # noqa: F401 (FINAL, LATEST, PREVIOUS re-exported)
    FINAL,
    LATEST,
    PREVIOUS,
    keep_corrupt,
    restart_without_checkpoint,
    run_outputs,
)
from multiprox.utils import atomic_write_bytes, resolve_torch_device

FORMAT = "multiprox-checkpoint"
VERSION = 2  # 2: with a checksum; 1 (no checksum) still loads, with a warning


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or does not match the configuration."""


def payload_digest(payload: dict[str, Any]) -> str:
    """SHA-256 of a checkpoint's entries except ``checksum``: independent of how torch lays
    the file out, and of where its tensors live."""
    h = hashlib.sha256()
    _digest({k: v for k, v in payload.items() if k != "checksum"}, h)
    return h.hexdigest()


def _digest(x, h) -> None:
    if isinstance(x, torch.Tensor):
        t = x.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(x, np.ndarray):
        h.update(f"A{x.dtype.str}{x.shape}".encode())
        h.update(np.ascontiguousarray(x).tobytes())
    elif isinstance(x, dict):
        h.update(f"D{len(x)}".encode())
        for k in sorted(x, key=lambda k: (type(k).__name__, repr(k))):
            _digest(k, h)
            _digest(x[k], h)
    elif isinstance(x, (list, tuple)):
        h.update(f"{type(x).__name__[0]}{len(x)}".encode())
        for v in x:
            _digest(v, h)
    else:
        h.update(f"{type(x).__name__}:{x!r};".encode())


def checkpoint_bytes(payload: dict[str, Any]) -> bytes:
    """The bytes of the checkpoint file :func:`save_checkpoint` writes for ``payload``."""
    payload = {"format": FORMAT, "version": VERSION, **payload}
    payload["checksum"] = {"algorithm": "sha256", "digest": payload_digest(payload)}
    buf = io.BytesIO()
    torch.save(payload, buf)
    return buf.getvalue()


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any], keep_previous: bool = False) -> None:
    """Serialise ``payload`` (tensors and plain Python values) with its checksum and write it
    atomically. ``keep_previous``: the file it replaces stays as ``NAME.prev.pt``."""
    path = Path(path)
    data = checkpoint_bytes(payload)
    if keep_previous and path.is_file():
        _keep_previous(path)
    atomic_write_bytes(path, data)


def previous_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def _keep_previous(path: Path) -> None:
    """Make ``NAME.prev.pt`` the current ``path`` (a hard link, else a copy), atomically."""
    prev = previous_path(path)
    tmp = prev.with_name(f".{prev.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        if prev.exists() and os.path.samefile(path, prev):
            return  # already one file (a kill between a rotation and the write that follows it)
    except OSError:
        pass
    try:
        os.link(path, tmp)
    except OSError:  # no hard links on this file system
        shutil.copy2(path, tmp)
    try:
        os.replace(tmp, prev)
    finally:
        # renaming a hard link onto a name of the same inode does nothing and leaves tmp
        tmp.unlink(missing_ok=True)


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` (safe unpickler: weights only) and
    verify its checksum."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # truncated zip, garbage bytes, foreign pickles ...
        raise CheckpointError(
            f"cannot read checkpoint {path} (corrupt or not a multiprox "
            f"checkpoint): {type(e).__name__}: {' '.join(str(e).split())}"
        ) from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a multiprox checkpoint (no format={FORMAT!r} key)")
    version = ckpt.get("version")
    if version == 1:
        warnings.warn(f"{path}: a version 1 checkpoint has no checksum; loaded unverified", stacklevel=2)
    elif version != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {version!r} is not supported (expected {VERSION})")
    else:
        saved = ckpt.get("checksum")
        if not isinstance(saved, dict) or saved.get("algorithm") != "sha256":
            raise CheckpointError(f"{path}: checkpoint has no sha256 checksum (corrupt)")
        if saved.get("digest") != payload_digest(ckpt):
            raise CheckpointError(
                f"checksum mismatch in {path}: the file is corrupt (its contents do not "
                "match the sha256 digest written with it)"
            )
    for key in ("config", "network", "model"):
        if key not in ckpt:
            raise CheckpointError(f"{path}: checkpoint has no {key!r} entry")
    return ckpt


def resolve_checkpoint(run_dir_or_ckpt: str | os.PathLike, prefer: str = FINAL) -> Path:
    """A .pt file as given, in a run folder ``prefer`` (final.pt) else checkpoint.pt, or the file
    of a zoo entry ``zoo:NAME`` (:mod:`multiprox.zoo`)."""
    if zoo.is_zoo_spec(run_dir_or_ckpt):
        return zoo.resolve(run_dir_or_ckpt)
    p = Path(run_dir_or_ckpt)
    if p.is_dir():
        for name in (prefer, LATEST, FINAL):
            if (p / name).is_file():
                return p / name
        raise CheckpointError(f"no checkpoint ({FINAL} or {LATEST}) in run folder {p}")
    if not p.exists():
        raise CheckpointError(f"run folder or checkpoint not found: {p}")
    return p


def checkpoint_update(path: Path) -> int | None:
    """The update a checkpoint file was written at, None when it cannot be read."""
    try:
        return int(load_checkpoint(path)["update"])
    except (CheckpointError, KeyError, TypeError, ValueError):
        return None


def load_resume_checkpoint(out_dir: Path, cfg_dict: dict) -> tuple[dict | None, Path]:
    """The checkpoint a run folder resumes from and its file: ``checkpoint.pt``, else
    ``checkpoint.prev.pt`` with a warning (the bad file kept as ``checkpoint.pt.corrupt``); for a
    finished run, which keeps no resume checkpoint, ``final.pt`` (the same full state); or
    ``(None, ...)`` for a run that never reached one, restarted from update 0 after its
    ``config.yaml`` was checked against ``cfg_dict``
    (:func:`~multiprox.mappo.run_folder.restart_without_checkpoint`)."""
    latest, prev, final = out_dir / LATEST, out_dir / PREVIOUS, out_dir / FINAL
    if not out_dir.is_dir():
        raise CheckpointError(f"cannot resume: run folder {out_dir} does not exist")
    if not latest.is_file() and not prev.is_file() and final.is_file():
        return load_checkpoint(final), final
    if not latest.is_file() and not prev.is_file():
        found = run_outputs(out_dir)
        if not found:
            raise CheckpointError(
                f"cannot resume: no {LATEST} in run folder {out_dir} (and no "
                "run output: start a fresh run there instead)"
            )
        restart_without_checkpoint(out_dir, cfg_dict, found)
        return None, latest
    try:
        return load_checkpoint(latest), latest
    except CheckpointError as e:
        if not prev.is_file():
            raise
        try:
            ckpt = load_checkpoint(prev)
        except CheckpointError as e2:
            raise CheckpointError(f"{e}; the previous checkpoint is no better: {e2}") from e
        if latest.is_file():
            keep_corrupt(latest)
        warnings.warn(
            f"cannot resume from {latest} ({e}); resuming from the previous checkpoint "
            f"{prev} (update {ckpt.get('update')}) instead; the bad file is kept as "
            f"{latest.name}.corrupt",
            stacklevel=4,
        )
        return ckpt, prev


def check_architecture(ckpt: dict, net, path: str | os.PathLike = "checkpoint") -> None:
    """Raise :class:`CheckpointError` naming the differing keys if ``net`` is not the saved
    architecture."""
    saved = ckpt["network"]
    if saved.get("name") != net.name:
        raise CheckpointError(
            f"{path}: network mismatch: checkpoint holds {saved.get('name')!r}, "
            f"the config builds {net.name!r} (policy.network)"
        )
    a, b = dict(saved.get("config", {})), net.config()
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    if diff:
        desc = ", ".join(f"{k}: checkpoint {a.get(k)!r} vs config {b.get(k)!r}" for k in diff)
        raise CheckpointError(f"{path}: architecture mismatch for {net.name} ({desc})")


def checkpoint_config(ckpt: dict, path: str | os.PathLike):
    """The :class:`~multiprox.config.Config` a checkpoint was written with; a config this code
    does not accept (an unknown key from another version, an invalid value) is a ConfigError
    naming the checkpoint file."""
    try:
        return load_config(ckpt["config"])
    except ConfigError as e:
        raise ConfigError(f"{path}: the checkpoint's config is not accepted: {e}") from None


def load_policy(run_dir_or_ckpt: str | os.PathLike, device: str | torch.device = "cpu"):
    """Rebuild the trained policy of a run folder (final.pt, else checkpoint.pt), a .pt file or a
    zoo entry (``"zoo:NAME"``, see ``multiprox zoo``).

    Returns ``(policy, cfg)``: a :class:`multiprox.mappo.policy.Policy` in eval mode on
    ``device`` and the run's :class:`multiprox.config.Config`. Use
    ``policy.act(obs, h, reset, deterministic=True)``; a centralised critic's state argument
    may be omitted for acting.
    """
    # before reading: a missing CUDA is not a corrupt checkpoint
    device = resolve_torch_device(str(device), "device")
    path = resolve_checkpoint(run_dir_or_ckpt)
    ckpt = load_checkpoint(path, map_location="cpu")
    cfg = checkpoint_config(ckpt, path)
    net = make_network(ckpt["network"]["name"], **ckpt["network"]["config"])
    try:
        net.load_state_dict(ckpt["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: model weights do not fit the saved architecture: {e}") from e
    policy = Policy(net).to(device)
    policy.eval()
    return policy, cfg


# ---------------------------------------------------------------------------------------------
# numpy <-> checkpoint-safe values
# ---------------------------------------------------------------------------------------------


def arrays_to_tensors(d: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v).copy()) for k, v in d.items()}


def tensors_to_arrays(d: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    return {k: v.cpu().numpy().copy() for k, v in d.items()}


def numpy_rng_state() -> dict:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "name": name,
        "keys": torch.from_numpy(keys.astype(np.int64)),
        "pos": int(pos),
        "has_gauss": int(has_gauss),
        "cached_gaussian": float(cached),
    }


def set_numpy_rng_state(s: dict) -> None:
    np.random.set_state(
        (s["name"], s["keys"].numpy().astype(np.uint32), s["pos"], s["has_gauss"], s["cached_gaussian"])
    )
