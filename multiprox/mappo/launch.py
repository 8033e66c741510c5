"""What ``multiprox train`` does once its arguments are parsed: train a new run folder from a
config, or resume one from its own ``config.yaml``, under :func:`~multiprox.mappo.stop.stop_on_signals`
(SIGTERM and SIGINT checkpoint, then stop), and say how a stopped run goes on."""

from __future__ import annotations

import signal
from pathlib import Path

from multiprox.config import load_config, parse_overrides
from multiprox.mappo.checkpoint import CheckpointError
from multiprox.mappo.run_folder import CONFIG, LATEST
from multiprox.mappo.stop import stop_on_signals
from multiprox.mappo import trainer


def train_or_resume(config: str | None, out: str | None, resume: str | None, overrides) -> tuple[dict, Path]:
    """Train ``config`` into the new folder ``out``, or (``resume``) continue the run in that
    folder with its ``config.yaml`` and ``overrides``; returns the summary and the run folder.
    Bad input raises :class:`~multiprox.config.ConfigError` / :class:`CheckpointError`."""
    ov = parse_overrides(overrides)
    if resume:
        run = Path(resume)
        if not (run / CONFIG).is_file():
            raise CheckpointError(f"cannot resume: no config.yaml in run folder {run}")
        cfg = load_config(run / CONFIG, ov)
    else:
        run = Path(out)
        cfg = load_config(config, ov)
    with stop_on_signals():  # SIGTERM (a cluster's preemption) and SIGINT: checkpoint, exit
        return trainer.train(cfg, run, resume=bool(resume)), run


def stopped_message(summary: dict, run: Path) -> str:
    """The line that says where a run stopped by a signal stands and how it goes on."""
    ckpt = run / LATEST
    kept = f"checkpoint {ckpt} holds it" if ckpt.is_file() else "nothing was saved yet"
    return (
        f"multiprox train: stopped by {summary['stopped_by']} after update {summary['updates']} of "
        f"{summary['num_updates']}; {kept}; continue with multiprox train --resume {run}"
    )


def stopped_exit_code(summary: dict) -> int:
    """The exit code of a run stopped by a signal: 128 + the signal's number (as a shell says)."""
    return 128 + getattr(signal, summary["stopped_by"], signal.SIGTERM)
