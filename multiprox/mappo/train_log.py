"""A training run's log: per-episode accounting of the rollout, ``progress.csv`` (one row per
``train.log_every`` updates), TensorBoard scalars (``train.tensorboard``, when installed) and the
progress bar (``train.progress_bar``). A :class:`TrainLog` is part of a trainer's resumable state
(:meth:`TrainLog.state`): the episode returns and lengths in flight, the statistics since the
last row, the recent episodes of the progress bar's running means and the reward-term names."""

from __future__ import annotations

import collections
import csv
import math
import warnings
from pathlib import Path

import numpy as np
import torch

from multiprox.contract import Outcome
from multiprox.mappo.run_folder import PROGRESS, TENSORBOARD

CSV_BASE = [
    "update",
    "env_steps",
    "robot_steps",
    "time_s",
    "steps_per_s",
    "episodes",
    "mean_return",
    "success_rate",
    "collision_rate",
    "timeout_rate",
    "episode_length",
    "loss",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_frac",
    "grad_norm",
    "explained_variance",
    "ppo_steps",
    "lr",
    "action_std",
]
WINDOW = 100  # episodes in the progress bar's running means


def _empty_stats() -> dict:
    return {
        "episodes": 0,
        "return": 0.0,
        "length": 0,
        "success": 0,
        "collision": 0,
        "timeout": 0,
        "term_sums": {},
        "term_count": 0,
    }


class TrainLog:
    """The log of one run folder ``out_dir`` over ``n_rows`` robot rows (worlds x robots)."""

    def __init__(self, out_dir: Path, n_rows: int, tc):
        self.out, self.tc = Path(out_dir), tc
        self.ep_return = np.zeros(n_rows)
        self.ep_len = np.zeros(n_rows, dtype=np.int64)
        self.window = collections.deque(maxlen=WINDOW)  # (return, success) of recent episodes
        self.stats = _empty_stats()
        self.term_names: list[str] | None = None
        self._csv_header: list[str] | None = None  # progress.csv's columns once known
        self.bar = self.writer = None

    # -- episodes ------------------------------------------------------------------------------
    def record(self, rew, acting, done, outcome, terms) -> None:
        """One vector step: rewards, acting rows, finished rows, outcomes, reward terms."""
        s = self.stats
        self.ep_return += rew
        self.ep_len += acting
        if self.term_names is None:
            self.term_names = sorted(terms)
        s["term_count"] += int(acting.sum())
        for name in self.term_names:
            s["term_sums"][name] = s["term_sums"].get(name, 0.0) + float(
                np.asarray(terms[name]).reshape(-1)[acting].sum()
            )
        for n in np.flatnonzero(done):
            ret, success = float(self.ep_return[n]), int(outcome[n] == Outcome.SUCCESS)
            s["episodes"] += 1
            s["return"] += ret
            s["length"] += int(self.ep_len[n])
            s["success"] += success
            s["collision"] += int(outcome[n] == Outcome.COLLISION)
            s["timeout"] += int(outcome[n] == Outcome.TIMEOUT)
            self.window.append((ret, success))
            self.ep_return[n] = 0.0
            self.ep_len[n] = 0

    def recent(self) -> tuple[float | None, float | None]:
        """Mean return and success rate of the recent episodes (None before any)."""
        rets = [r for r, _ in self.window]
        if not rets:
            return None, None
        return float(np.mean(rets)), float(np.mean([s for _, s in self.window]))

    # -- rows ----------------------------------------------------------------------------------
    def row(
        self,
        update: int,
        env_steps: int,
        robot_steps: int,
        elapsed: float,
        sps: float,
        lr: float,
        action_std: float,
        losses: dict,
    ) -> dict:
        """The log row of the statistics since the last one (which it then resets)."""
        s = self.stats
        n = s["episodes"]
        nan = float("nan")
        row = {
            "update": update,
            "env_steps": env_steps,
            "robot_steps": robot_steps,
            "time_s": round(elapsed, 3),
            "steps_per_s": round(sps, 1),
            "episodes": n,
            "mean_return": s["return"] / n if n else nan,
            "success_rate": s["success"] / n if n else nan,
            "collision_rate": s["collision"] / n if n else nan,
            "timeout_rate": s["timeout"] / n if n else nan,
            "episode_length": s["length"] / n if n else nan,
            "lr": lr,
            "action_std": action_std,
        }
        for k in CSV_BASE:
            if k in losses:
                row[k] = float(losses[k])
        for name in self.term_names or []:
            row[f"r_{name}"] = s["term_sums"].get(name, 0.0) / max(s["term_count"], 1)
        self.stats = _empty_stats()
        return row

    def csv_columns(self) -> list[str]:
        return CSV_BASE + [f"r_{n}" for n in (self.term_names or [])]

    def write_csv(self, row: dict) -> None:
        path = self.out / PROGRESS
        new = not path.exists()
        if new:
            cols = self.csv_columns()
        else:  # the file's own header: a run resumed by a newer version keeps its columns
            cols = self._csv_header
            if cols is None:
                with open(path, newline="") as f:
                    cols = next(csv.reader(f), None) or self.csv_columns()
        self._csv_header = cols
        try:
            with open(path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
                if new:
                    w.writeheader()
                w.writerow({k: row.get(k, "") for k in cols})
        except OSError as e:
            if e.filename is not None or e.errno is None:
                raise
            raise type(e)(e.errno, e.strerror or str(e), str(path)) from e  # a full disk: name the file

    def emit(self, row: dict, sps: float) -> None:
        """Write a row: progress.csv, TensorBoard (at the row's env steps), the bar's postfix."""
        self.write_csv(row)
        if self.writer is not None:
            for k, v in row.items():
                if k != "update" and isinstance(v, float) and math.isfinite(v):
                    self.writer.add_scalar(f"train/{k}", v, row["env_steps"])
        ret, succ = self.recent()
        self.bar.set_postfix(
            sps=f"{sps:.0f}",
            ret=f"{ret:.2f}" if ret is not None else "-",
            succ=f"{succ:.2f}" if ret is not None else "-",
        )

    # -- progress bar and TensorBoard ----------------------------------------------------------
    def open(self, total_steps: int, done_steps: int, env_steps: int, resumed: bool) -> None:
        """Start the progress bar (at ``done_steps`` of ``total_steps``) and TensorBoard (a
        resumed run purges the scalars logged after ``env_steps``)."""
        from tqdm import tqdm

        self.bar = tqdm(
            total=total_steps,
            initial=done_steps,
            unit="step",
            unit_scale=True,
            disable=not self.tc.progress_bar,
            dynamic_ncols=True,
            mininterval=2.0,
        )
        self.writer = self._tensorboard(env_steps + 1 if resumed else None)

    def _tensorboard(self, purge_step):
        if not self.tc.tensorboard:
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter  # optional: tensorboard
        except Exception:  # tensorboard not installed
            warnings.warn(
                "train.tensorboard is on but tensorboard is not installed; logging to progress.csv only",
                stacklevel=3,
            )
            return None
        return SummaryWriter(str(self.out / TENSORBOARD), purge_step=purge_step)

    def advance(self, steps: int) -> None:
        self.bar.update(steps)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
        self.bar = self.writer = None

    # -- checkpoints ---------------------------------------------------------------------------
    def state(self) -> tuple[dict, dict]:
        """(the checkpoint's ``rollout`` episode entries, its ``stats`` entry)."""
        rollout = {
            "ep_return": torch.from_numpy(self.ep_return.copy()),
            "ep_len": torch.from_numpy(self.ep_len.copy()),
        }
        stats = {
            "log": self.stats,
            "window": [list(x) for x in self.window],
            "term_names": self.term_names,
        }
        return rollout, stats

    def load_state(self, rollout: dict, stats: dict) -> None:
        self.ep_return = rollout["ep_return"].numpy().copy()
        self.ep_len = rollout["ep_len"].numpy().copy()
        self.stats = stats["log"]
        self.window.extend(tuple(x) for x in stats["window"])
        self.term_names = stats["term_names"]
