"""``multiprox quickstart``: train a small AttnGraph with R_p on circle crossing (5 humans,
``configs/quickstart.yaml``) for a short budget, then evaluate it beside the straight and ORCA
reference policies. A rerun into the same folder continues (or restarts) its run."""

from __future__ import annotations

import os

from multiprox.config import CONFIG_DIR, load_config
from multiprox.eval.models import reference_model
from multiprox.eval.runner import LearnedPolicy, evaluate, run_identity
from multiprox.mappo.run_folder import run_outputs
from multiprox.mappo.trainer import train


def quickstart(
    out: str = "runs/quickstart", episodes: int = 50, overrides: dict | None = None, steps: int | None = None
) -> str:
    """Train into ``out`` with ``overrides`` of the quickstart config (``steps``, when given, is
    ``train.total_steps`` over them), evaluate on ``episodes`` episodes (tables in ``out/eval``);
    returns the Markdown table."""
    src = CONFIG_DIR / "quickstart.yaml"
    if not src.exists():
        raise FileNotFoundError(
            f"{src} not found: the package's configs are missing (a broken install?); reinstall multiprox"
        )
    overrides = dict(overrides or {})
    if steps is not None:
        overrides["train.total_steps"] = steps
    cfg = load_config(src, overrides)
    train(cfg, out, resume=bool(run_outputs(out)))  # a rerun continues (or restarts) its run
    models = [(run_identity(cfg, out), cfg, LearnedPolicy(out))]
    models += [reference_model(name, cfg, seed=0) for name in ("straight", "orca")]
    _, md = evaluate(
        models,
        episodes,
        cfg.eval.seed,
        os.path.join(out, "eval"),
        title=f"quickstart: {cfg.train.total_steps} training steps, {episodes} episodes",
    )
    return md
