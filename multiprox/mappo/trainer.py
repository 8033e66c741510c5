"""Training loop: rollouts on a :class:`VectorEnv`, PPO/MAPPO updates, logs and checkpoints.

    summary = train(cfg, "runs/NAME")                 # fresh run (the folder must not hold one)
    summary = train(cfg, "runs/NAME", resume=True)    # continue from runs/NAME/checkpoint.pt

    multiprox train CONFIG --out runs/NAME [--set key=value ...]
    multiprox train --resume runs/NAME [--set train.total_steps=...]

Counting. ``train.total_steps`` counts *environment (world) steps summed over worlds*: one vector
step of B worlds is B steps, whatever the number of robots per world; ``robot_steps`` (logged)
counts the acting robot-steps. One update collects ``num_worlds * rollout_steps`` env steps;
the run does ``ceil(total_steps / (num_worlds * rollout_steps))`` updates.

Outputs in the run folder: ``config.yaml`` (the resolved config, written at start),
``progress.csv`` (one row per ``log_every`` updates), ``tb/`` (TensorBoard, when enabled and
installed), ``checkpoint.pt`` (latest, every ``checkpoint_every`` updates and at the end),
``checkpoint.prev.pt`` (the checkpoint before it), ``final.pt`` (at the end), ``summary.json``.

Run folders. A fresh run refuses a folder that already holds run output (any of
:data:`RUN_OUTPUTS`), naming ``--resume``: appending to another run's log would corrupt it.
``resume=True`` on a folder whose run never reached a checkpoint restarts it from update 0,
with a warning, after removing its log (``progress.csv``, ``tb/``, ``summary.json``); its
``config.yaml`` must match the config. A resume whose ``checkpoint.pt`` is corrupt (its checksum
fails) or unreadable falls back to ``checkpoint.prev.pt`` with a warning (the bad file is kept
as ``checkpoint.pt.corrupt``). Both fresh and resumed runs first delete the temporary files that
a kill during an atomic write left behind.

Resuming. A checkpoint holds everything the next update depends on -- parameters, optimiser,
value normaliser, all RNG states (numpy, torch, every world's generator), the full world state,
the last observation, hidden states and reset flags -- so on CPU a run that is killed and resumed
ends with bit-identical parameters to an uninterrupted run of the same config. Keys that do not
change the computation (``train.total_steps`` to extend a run, ``train.progress_bar``,
``train.tensorboard``, ``train.log_every``, ``train.checkpoint_every``, ``train.device``,
``train.torch_threads``) may differ on resume; any other difference is an error. (Changing
``total_steps`` changes the schedules that depend on it: MultiSoc's temperature and anneal_lr.)
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from multiprox.env.vector_env import VectorEnv
from multiprox.config import Config, save_config
from multiprox.mappo.buffer import RolloutBuffer
from multiprox.mappo.checkpoint import (
    CheckpointError,
    arrays_to_tensors,
    check_architecture,
    checkpoint_config,
    checkpoint_update,
    load_resume_checkpoint,
    numpy_rng_state,
    save_checkpoint,
    set_numpy_rng_state,
    tensors_to_arrays,
)
from multiprox.mappo.policy import Policy, build_network
from multiprox.mappo.run_folder import (  # noqa: F401 (RESUMABLE_KEYS, run_outputs re-exported)
    CONFIG,
    FINAL,
    LATEST,
    PROGRESS,
    RESUMABLE_KEYS,
    RUN_OUTPUTS,
    SUMMARY,
    TENSORBOARD,
    RunLock,
    check_resume_config,
    drop_resume_checkpoints,
    config_differences,
    refuse_existing_run,
    run_outputs,
    snapshot_path,
    supersede_finished_run,
    truncate_progress,
    truncate_snapshots,
)
from multiprox.mappo.ppo import ValueNormalizer, make_optimizer, ppo_update
from multiprox.mappo.stop import (  # noqa: F401 (re-exported)
    request_stop,
    signal_name,
    stop_on_signals,
    stop_requested,
)
from multiprox.mappo.train_log import TrainLog
from multiprox.mappo.transfer import DeviceBatch, rows
from multiprox.utils import (
    atomic_write_text,
    available_cores,
    remove_stale_temp_files,
    resolve_torch_device,
    set_numba_threads,
)


class Trainer:
    """Holds the env, the policy and the rollout state; ``run()`` trains until total_steps."""

    def __init__(self, cfg: Config, out_dir: str | os.PathLike, resume: bool = False):
        self.cfg, self.tc = cfg, cfg.train
        self.out = Path(out_dir)
        tc = self.tc
        # threads: torch_threads for the rollout, update_threads for the PPO update (switched in
        # collect_rollout / update_policy), numba_threads for the simulator and reward kernels
        if tc.torch_threads > 0:
            torch.set_num_threads(tc.torch_threads)
        self.rollout_threads = torch.get_num_threads()
        if tc.update_threads == -1:
            self.update_threads = self.rollout_threads
        else:
            self.update_threads = available_cores() if tc.update_threads == 0 else tc.update_threads
        self.numba_threads = set_numba_threads(tc.numba_threads)
        self.device = resolve_torch_device(tc.device, "train.device")

        # one process per run folder: the lock is held from here to the end of run()
        if not resume:
            self.out.mkdir(parents=True, exist_ok=True)
        self._lock = RunLock(self.out)
        try:
            self._setup(resume)
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        """Drop the run folder's lock (``run`` does at its end; idempotent)."""
        self._lock.release()

    def _setup(self, resume: bool) -> None:
        cfg, tc = self.cfg, self.tc
        ckpt = None
        if resume:
            ckpt, self._ckpt_path = load_resume_checkpoint(self.out, cfg.to_dict())
        else:
            refuse_existing_run(self.out)
        remove_stale_temp_files(self.out, RUN_OUTPUTS)

        # seeding: numpy's and torch's global generators, then the network's initialisation
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        self.env = VectorEnv(tc.num_worlds, cfg)
        self.B, self.K = self.env.num_worlds, self.env.num_robots
        self.N = self.B * self.K
        self.net = build_network(cfg, self.env.state_dim)
        self.policy = Policy(self.net).to(self.device)
        self.policy.train()
        self.centralised = self.policy.centralised
        self.optimizer = make_optimizer(self.policy, tc.lr, self.device)
        self.value_norm = ValueNormalizer().to(self.device) if tc.value_norm else None

        self.steps_per_update = self.B * tc.rollout_steps
        self.num_updates = math.ceil(tc.total_steps / self.steps_per_update)

        # rollout state
        self.obs = self.env.reset(seed=cfg.seed)
        self.h = self.policy.initial_hidden(self.N, self.device)
        self.reset = torch.ones(self.N, dtype=torch.bool, device=self.device)
        self.update = 0
        self.env_steps = 0
        self.robot_steps = 0
        self.elapsed = 0.0
        self.log = TrainLog(self.out, self.N, tc)

        obs_spec = {k: (v.shape[2:], torch.from_numpy(np.asarray(v[:0])).dtype) for k, v in self.obs.items()}
        obs_spec.update(self.net.extra_obs_spec(self.env.num_humans, self.K - 1))
        self.buffer = RolloutBuffer(
            tc.rollout_steps,
            self.N,
            obs_spec,
            self.policy.hidden_size,
            tc.chunk_len,
            self.env.state_dim if self.centralised else 0,
            self.device,
        )
        if ckpt is not None:
            self._restore(ckpt)
        save_config(cfg, self.out / CONFIG)

    # ------------------------------------------------------------------------------------------
    # the loop
    # ------------------------------------------------------------------------------------------
    def run(self, max_updates: int | None = None) -> dict:
        """Train until ``num_updates``; ``max_updates`` stops this call earlier *without* the
        final save, exactly as if the process were killed there (used by the resume tests)."""
        tc = self.tc
        if self._lock.released:  # run() again after it returned
            self._lock.retake(self.update)
        t_log = time.perf_counter()
        steps_log = self.env_steps
        done_here = 0
        try:
            if self.update < self.num_updates:
                supersede_finished_run(self.out, checkpoint_update)
            self.log.open(
                self.num_updates * self.steps_per_update,
                self.update * self.steps_per_update,
                self.env_steps,
                resumed=bool(self.update),
            )
            while self.update < self.num_updates:
                if max_updates is not None and done_here >= max_updates:
                    return self.summary(completed=False)
                if stop_requested() is not None and done_here == 0:  # before any work: nothing new
                    return {**self.summary(completed=False), "stopped_by": signal_name(stop_requested())}
                t0 = time.perf_counter()
                lr = tc.lr * (1.0 - self.update / self.num_updates) if tc.anneal_lr else tc.lr
                for g in self.optimizer.param_groups:
                    g["lr"] = lr
                self.net.set_progress(min(self.env_steps / tc.total_steps, 1.0))

                self.policy.train()
                self.collect_rollout()
                losses = self.update_policy()

                self.update += 1
                done_here += 1
                self.elapsed += time.perf_counter() - t0
                self.log.advance(self.steps_per_update)

                if self.update % tc.log_every == 0 or self.update == self.num_updates:
                    now = time.perf_counter()
                    sps = (self.env_steps - steps_log) / max(now - t_log, 1e-9)
                    t_log, steps_log = now, self.env_steps
                    action_std = float(self.net.log_std.detach().exp().mean())
                    row = self.log.row(
                        self.update,
                        self.env_steps,
                        self.robot_steps,
                        self.elapsed,
                        sps,
                        lr,
                        action_std,
                        losses,
                    )
                    self.log.emit(row, sps)
                if tc.snapshot_every and self.update % tc.snapshot_every == 0:
                    self.save_snapshot()
                if self.update % tc.checkpoint_every == 0 and self.update < self.num_updates:
                    self.save(self.out / LATEST)
                elif stop_requested() is not None and self.update < self.num_updates:
                    self.save(self.out / LATEST)  # a signal: keep every update done so far
                if stop_requested() is not None and self.update < self.num_updates:
                    return {**self.summary(completed=False), "stopped_by": signal_name(stop_requested())}
            self.save(self.out / FINAL)
            summary = self.summary(completed=True)
            atomic_write_text(self.out / SUMMARY, json.dumps(summary, indent=2))
            drop_resume_checkpoints(self.out)
            return summary
        finally:
            self.log.close()
            self.release()

    def update_policy(self) -> dict[str, float]:
        """The PPO update on the collected rollout, with ``update_threads`` torch threads."""
        torch.set_num_threads(self.update_threads)
        try:
            return ppo_update(
                self.policy,
                self.optimizer,
                self.buffer,
                self.tc,
                self.value_norm,
                clip_value_loss=self.tc.clip_value_loss,
            )
        finally:
            torch.set_num_threads(self.rollout_threads)

    def collect_rollout(self) -> None:
        """``rollout_steps`` vector steps into the buffer, then GAE with bootstrapping.

        Per step one host-to-device copy (:class:`DeviceBatch`: the next observation, rewards,
        flags, state and, at time-limit steps, the final observation) and one device-to-host
        copy (the actions); the worlds stay on the CPU."""
        torch.set_num_threads(self.rollout_threads)
        B, K, T, dev = self.B, self.K, self.tc.rollout_steps, self.device
        buf, policy = self.buffer, self.policy
        no_reset = torch.zeros(self.N, dtype=torch.bool, device=dev)
        to_dev = DeviceBatch(dev)
        first = self._stage(self.obs, self.env.state() if self.centralised else None)
        sent = to_dev(first)
        obs_t, state_t = self._unstage(sent)
        for t in range(T):
            h_in = self.h
            action, log_prob, v_raw, h_out = policy.act(obs_t, h_in, self.reset, state_t)
            buf.insert_policy_step(
                t, obs_t, state_t, h_in, self.reset, action, log_prob, self._denorm(v_raw), v_raw
            )

            # raw Gaussian samples go to the env, which clips their norm to v_pref
            a = action.reshape(B, K, 2).cpu().numpy().astype(np.float64)
            obs, rew, term, trunc, infos = self.env.step(a)
            acting = infos["acting"].reshape(-1)
            term, trunc = term.reshape(-1), trunc.reshape(-1)
            rew = rew.reshape(-1)
            world_done = infos["world_done"]

            # everything the device needs from this step, in one copy
            arrays = self._stage(obs, self.env.state() if self.centralised else None)
            arrays.update(
                {
                    "step/reward": rew.astype(np.float32),
                    "step/acting": acting,
                    "step/term": term,
                    "step/trunc": trunc,
                    "step/reset": np.repeat(world_done, K),
                }
            )
            if trunc.any():
                arrays.update(
                    self._stage(
                        infos["final_obs"], infos["final_state"] if self.centralised else None, prefix="final"
                    )
                )
            sent = to_dev(arrays)

            # bootstrap value of time-limited robots: V(final_obs) continuing their recurrence
            final_value = torch.zeros(self.N, device=dev)
            if trunc.any():
                f_obs, f_state = self._unstage(sent, prefix="final")
                fv = self._denorm(policy.value(f_obs, h_out, no_reset, f_state))
                final_value = torch.where(sent["step/trunc"], fv, final_value)
            buf.insert_env_step(
                t,
                sent["step/reward"],
                sent["step/acting"],
                sent["step/term"],
                sent["step/trunc"],
                final_value,
            )

            # the next step: worlds that auto-reset start new episodes on all their rows
            self.obs, self.h = obs, h_out
            obs_t, state_t = self._unstage(sent)
            self.reset = sent["step/reset"]
            self.env_steps += B
            self.robot_steps += int(acting.sum())
            self.log.record(rew, acting, term | trunc, infos["outcome"].reshape(-1), infos["reward_terms"])

        next_value = self._denorm(policy.value(obs_t, self.h, self.reset, state_t))
        buf.compute_returns(next_value, self.tc.gamma, self.tc.gae_lambda)

    def _stage(self, obs: dict, state: np.ndarray | None, prefix: str = "obs") -> dict:
        """Host arrays with one row axis for :class:`DeviceBatch`, keys ``prefix/...``."""
        out = {f"{prefix}/{k}": v for k, v in rows(obs).items()}
        if state is not None:
            out[f"{prefix}_state"] = np.repeat(state, self.K, axis=0)
        return out

    @staticmethod
    def _unstage(sent: dict, prefix: str = "obs"):
        """The observation dict and the row state (or None) of a :meth:`_stage` block."""
        head = f"{prefix}/"
        obs = {k[len(head) :]: v for k, v in sent.items() if k.startswith(head)}
        return obs, sent.get(f"{prefix}_state")

    # ------------------------------------------------------------------------------------------
    # helpers
    # ------------------------------------------------------------------------------------------
    def _denorm(self, v: torch.Tensor) -> torch.Tensor:
        return v if self.value_norm is None else self.value_norm.denormalize(v)

    def summary(self, completed: bool) -> dict:
        ret, succ = self.log.recent()
        return {
            "out_dir": str(self.out),
            "completed": completed,
            "updates": self.update,
            "num_updates": self.num_updates,
            "env_steps": self.env_steps,
            "robot_steps": self.robot_steps,
            "time_s": round(self.elapsed, 2),
            "steps_per_s": round(self.env_steps / max(self.elapsed, 1e-9), 1),
            "recent_mean_return": ret,
            "recent_success_rate": succ,
            "checkpoint": str(self.out / (FINAL if completed else LATEST)),
        }

    # ------------------------------------------------------------------------------------------
    # checkpoints
    # ------------------------------------------------------------------------------------------
    def snapshot_path(self, update: int) -> Path:
        return snapshot_path(self.out, update)

    def save_snapshot(self) -> Path:
        """The model-only snapshot of the current update (atomic, checksummed)."""
        path = self.snapshot_path(self.update)
        path.parent.mkdir(exist_ok=True)
        save_checkpoint(path, {**self._model_payload(), "update": self.update, "env_steps": self.env_steps})
        return path

    def _model_payload(self) -> dict:
        """What load_policy needs: the resolved config, the network and its weights."""
        return {
            "config": self.cfg.to_dict(),
            "network": {"name": self.net.name, "config": self.net.config()},
            "model": self.net.state_dict(),
        }

    def save(self, path: Path) -> None:
        world = self.env.world.state_dict()
        log_rollout, log_stats = self.log.state()
        payload = {
            **self._model_payload(),
            "optimizer": self.optimizer.state_dict(),
            "value_normalizer": None if self.value_norm is None else self.value_norm.state_dict(),
            "update": self.update,
            "env_steps": self.env_steps,
            "robot_steps": self.robot_steps,
            "elapsed": self.elapsed,
            "rng": {
                "numpy": numpy_rng_state(),
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
                "env": world["rngs"],
            },
            "env": {"state": arrays_to_tensors(world["state"]), "sensed": arrays_to_tensors(world["sensed"])},
            "rollout": {
                "obs": arrays_to_tensors(self.obs),
                "h": self.h.cpu(),
                "reset": self.reset.cpu(),
                **log_rollout,
            },
            "stats": log_stats,
        }
        save_checkpoint(path, payload, keep_previous=path.name == LATEST)

    def _restore(self, ckpt: dict) -> None:
        path = self._ckpt_path
        check_architecture(ckpt, self.net, path)
        # the saved config through today's loader: keys added since the run was started take
        # their defaults instead of counting as differences
        check_resume_config(self.out, checkpoint_config(ckpt, path).to_dict(), self.cfg.to_dict())
        try:
            self.net.load_state_dict(ckpt["model"])
            self.optimizer.load_state_dict(ckpt["optimizer"])
            if self.value_norm is not None:
                self.value_norm.load_state_dict(ckpt["value_normalizer"])
            self.update, self.env_steps = int(ckpt["update"]), int(ckpt["env_steps"])
            self.robot_steps, self.elapsed = int(ckpt["robot_steps"]), float(ckpt["elapsed"])
            rng = ckpt["rng"]
            env = {k: tensors_to_arrays(v) for k, v in ckpt["env"].items()}
            try:
                self.env.world.restore({**env, "rngs": rng["env"]})
            except ValueError as e:
                if "world generators saved" not in str(e):
                    raise
                raise CheckpointError(f"{path}: {e}") from None
            set_numpy_rng_state(rng["numpy"])
            torch.set_rng_state(rng["torch"])
            if rng["cuda"] and torch.cuda.is_available():
                torch.cuda.set_rng_state_all(rng["cuda"])
            ro = ckpt["rollout"]
            self.obs = tensors_to_arrays(ro["obs"])
            self.h = ro["h"].to(self.device)
            self.reset = ro["reset"].to(self.device)
            self.log.load_state(ro, ckpt["stats"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            if isinstance(e, CheckpointError):
                raise
            raise CheckpointError(
                f"{path}: incomplete or inconsistent checkpoint ({type(e).__name__}: {e})"
            ) from e
        truncate_progress(self.out, self.update)
        truncate_snapshots(self.out, self.update)


def train(
    cfg: Config, out_dir: str | os.PathLike, resume: bool = False, max_updates: int | None = None
) -> dict:
    """Train ``cfg`` into ``out_dir``; returns a summary dict (see :class:`Trainer`).

    ``resume=True`` continues from ``out_dir/checkpoint.pt`` (errors name the missing folder or
    file, a corrupt checkpoint, an architecture or config mismatch). ``max_updates`` stops after
    that many updates in this call without the final save, as a kill would.
    """
    return Trainer(cfg, out_dir, resume=resume).run(max_updates=max_updates)
