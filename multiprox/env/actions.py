"""The one check of robot actions, shared by every shell (:class:`~multiprox.env.vector_env.VectorEnv`,
the PettingZoo and Gymnasium envs) and the evaluation runner: real numbers (a complex array is
refused: converting it to float64 would drop its imaginary part silently), the expected shape,
and finite values for every acting robot; the actions of robots that no longer act become 0."""

from __future__ import annotations

import numpy as np


def check_actions(
    actions,
    shape: tuple[int, ...] | None,
    active: np.ndarray | None = None,
    who: str = "actions",
    shape_text: str | None = None,
) -> np.ndarray:
    """``actions`` as a float64 array, checked; ``ValueError`` naming ``who`` otherwise.

    ``shape``: the required shape (None: any shape that broadcasts against ``active[..., None]``);
    ``active`` (B, K) bool: the robots whose actions must be finite, the others are set to 0 (None:
    every action must be finite, nothing is masked); ``shape_text``: how the error spells the
    shape (default: ``shape``)."""
    if np.iscomplexobj(actions):
        raise ValueError(f"{who} must be real numbers, got a complex {np.asarray(actions).dtype}")
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as e:
        count = f"{shape[0]} numbers" if shape is not None and len(shape) == 1 else "numbers"
        raise ValueError(f"{who} must be {count}, got {actions!r}") from e
    if shape is not None and a.shape != tuple(shape):
        raise ValueError(f"{who} must have shape {shape_text or tuple(shape)}, got {a.shape}")
    if active is None:
        if not np.isfinite(a).all():
            raise ValueError(f"non-finite {who}: {a.tolist()}")
        return a
    a = np.where(active[..., None], a, 0.0)
    bad = ~np.isfinite(a).all(axis=-1)
    if bad.any():
        b, k = np.argwhere(bad)[0]
        where = f"non-finite action for robot_{k} in world {b}: {a[b, k].tolist()}"
        raise ValueError(where if who == "actions" else f"{where} ({who})")
    return a
