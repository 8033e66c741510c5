"""The models an evaluation compares, as ``(identity, config, policy)`` triples for
:func:`multiprox.eval.runner.evaluate`: trained runs (run folders, checkpoint files, ``zoo:NAME``)
with the evaluation overrides applied to their own configs, and the reference policies
(``straight``, ``orca``) on given or default scenario configs. What ``multiprox eval`` and
``multiprox quickstart`` evaluate."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

from multiprox import zoo
from multiprox.config import Config, ConfigError, load_config, parse_overrides
from multiprox.eval import runner
from multiprox.utils import resolve_torch_device
from multiprox.eval.runner import (
    REFERENCE_POLICIES,
    DuplicateModelError,
    LearnedPolicy,
    PairingError,
    check_episode_count,
    check_run_overrides,
    default_scenario_configs,
    run_identity,
)


def reference_model(name: str, cfg: Config, seed: int | None = None) -> tuple[dict, Config, object]:
    """A reference policy on ``cfg`` (identity seed: ``seed``, else the config's)."""
    ident = {
        "scenario": cfg.env.scenario,
        "method": name,
        "reward": "-",
        "run": name,
        "seed": cfg.seed if seed is None else seed,
    }
    return ident, cfg, REFERENCE_POLICIES[name]()


def learned_model(run: str, overrides: Mapping, device: str = "cpu") -> tuple[dict, Config, LearnedPolicy]:
    """A trained run (folder, checkpoint file or ``zoo:NAME``) evaluated on its own config with
    ``overrides`` (``env.*`` / ``eval.*`` keys, see :func:`check_run_overrides`)."""
    pol = LearnedPolicy(run, device=device)
    cfg = load_config(pol.cfg, dict(overrides))
    ident = run_identity(cfg, run, trained=pol.cfg)
    ident["env_overrides"] = {k: v for k, v in overrides.items() if k.startswith("env.")}
    return ident, cfg, pol


def eval_models(
    runs: Sequence[str],
    policies: Sequence[str],
    configs: Sequence[str],
    overrides: Mapping,
    device: str = "cpu",
) -> list[tuple[dict, Config, object]]:
    """The trained ``runs`` (``zoo:NAME`` among them) and the reference ``policies`` on every
    config of ``configs`` (a YAML file or a scenario name; default: both scenarios' configs)."""
    if runs:
        check_run_overrides(dict(overrides))
    models = [learned_model(run, overrides, device) for run in runs]
    if policies:
        for c in configs or [str(p) for p in default_scenario_configs()]:
            if os.path.exists(c):
                base = load_config(c, dict(overrides))
            else:
                base = load_config(None, {"env.scenario": c, **overrides})
            models += [reference_model(name, base) for name in policies]
    return models


def check_episode_counts(models: Sequence[tuple], episodes: int, record: bool = False) -> None:
    """Before any episode runs: every model's results must fit in memory (a one-line
    :class:`ConfigError` naming ``--episodes``)."""
    for _, cfg, _ in models:
        try:
            check_episode_count(cfg, episodes, record=record)
        except ConfigError as e:
            raise ConfigError(f"--episodes {episodes}: {e}") from None


def is_learned_spec(text: str) -> bool:
    """Whether a ``--policy`` value names a trained policy (``zoo:NAME``)."""
    return zoo.is_zoo_spec(text)


def policy_spec_error(text: str) -> str | None:
    """What is wrong with a ``--policy`` value (neither a reference policy nor ``zoo:NAME``), or
    None when nothing is."""
    if text in REFERENCE_POLICIES or is_learned_spec(text):
        return None
    names = ", ".join(sorted(REFERENCE_POLICIES))
    return f"must be one of {names} or zoo:NAME (see multiprox zoo), got {text!r}"


def evaluate_command(
    runs: Sequence[str],
    policy_specs: Sequence[str],
    configs: Sequence[str],
    overrides,
    device: str = "cpu",
    episodes: int | None = None,
    seed: int | None = None,
    out: str | None = None,
    figures: bool = False,
    paired_against: str | None = None,
) -> tuple[str, str]:
    """``multiprox eval``: the trained ``runs`` and the ``policy_specs`` (reference policies and
    ``zoo:NAME``) on one seeded episode set (default: the first model's ``eval.episodes`` /
    ``eval.seed``), the tables written to ``out`` (default: the single run's ``eval/``, else
    ``eval_out``); returns the Table I markdown and ``out``. Every count is checked against memory
    before any episode runs; a bad pairing, a model given twice or a device this machine lacks is a
    :class:`ConfigError`."""
    resolve_torch_device(device, "--device")  # before any work
    runs = list(runs) + [p for p in policy_specs if is_learned_spec(p)]  # learned: evaluated like a run
    policies = [p for p in policy_specs if not is_learned_spec(p)]
    models = eval_models(runs, policies, configs, parse_overrides(overrides), device)
    cfg0 = models[0][1]
    episodes = cfg0.eval.episodes if episodes is None else episodes
    seed = cfg0.eval.seed if seed is None else seed
    check_episode_counts(models, episodes, record=figures)
    single = len(runs) == 1 and not policies and not is_learned_spec(runs[0])
    out = out or (os.path.join(runs[0], "eval") if single else "eval_out")
    try:
        _, md = runner.evaluate(
            models, episodes, seed, out, figures=figures, title=f"{episodes} episodes, seed {seed}",
            paired_against=paired_against,
        )  # fmt: skip
    except PairingError as e:
        raise ConfigError(f"--paired-against: {e}") from None
    except DuplicateModelError as e:
        raise ConfigError(str(e)) from None
    return md, out
