"""Command line: ``multiprox COMMAND ...`` (the commands are listed once, in :data:`COMMANDS`).

Each command parses its arguments and calls a library function; ``multiprox COMMAND --help``
lists its options. Every command that takes config overrides takes them the same way: ``--set``
followed by one or several ``KEY=VALUE``, and ``--set`` may be repeated.

Errors. A bad command line, config, run folder or checkpoint ends in one line on stderr,
``multiprox CMD: error: ...``, and exit code 2, without a traceback; ``--debug`` (anywhere on the
command line) shows the traceback instead. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys

# Commands import their libraries when they run: ``multiprox --help`` and a usage error need
# neither torch nor numba.


class ArgParser(argparse.ArgumentParser):
    """argparse, except that a usage error is one line (``prog: error: ...``) and exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _int_at_least(low: int):
    """argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return v

    return parse


positive_int, nonneg_int = _int_at_least(1), _int_at_least(0)


def add_list(ap: argparse.ArgumentParser, flag: str, help: str, **kw) -> None:
    """A repeatable option, its values collected in a list (empty when not given)."""
    ap.add_argument(flag, action="append", default=[], help=help, **kw)


def add_set(ap: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE [KEY=VALUE ...]``, repeatable, collected in ``args.overrides``: the one
    grammar of config overrides for every command."""
    ap.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help=help + " (one or several after one --set; repeatable)",
    )


# ----------------------------------------------------------------------------------------------
# the commands
# ----------------------------------------------------------------------------------------------


def main_train(argv: list[str] | None = None) -> int:
    """``multiprox train CONFIG --out runs/NAME [--set k=v ...]`` / ``train --resume runs/NAME``:
    :func:`multiprox.mappo.launch.train_or_resume`."""
    import json
    from pathlib import Path

    from multiprox.config import ConfigError
    from multiprox.mappo.checkpoint import CheckpointError
    from multiprox.mappo.launch import stopped_exit_code, stopped_message, train_or_resume

    p = ArgParser(prog="multiprox train", description="Train a policy with PPO/MAPPO.")
    p.add_argument("config", nargs="?", help="YAML config (omit with --resume)")
    p.add_argument("--out", help="run folder to create, e.g. runs/NAME")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR (uses its config.yaml)")
    add_set(p, "dotted config overrides, e.g. train.lr=3e-4")
    args = p.parse_args(argv)
    if args.resume and args.config:
        p.error("give either CONFIG --out DIR or --resume DIR, not both")
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        p.error("--out must be omitted (or equal the run folder) with --resume")
    if not args.resume and not (args.config and args.out):
        p.error("CONFIG and --out are required (or use --resume RUN_DIR)")
    try:
        summary, run = train_or_resume(args.config, args.out, args.resume, args.overrides)
    except (ConfigError, CheckpointError, OSError) as e:
        print(f"multiprox train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    if summary.get("stopped_by"):
        print(stopped_message(summary, run), file=sys.stderr)
        return stopped_exit_code(summary)
    print(json.dumps(summary, indent=2))
    return 0


def _policy_name(text: str) -> str:
    """argparse type of ``eval --policy``: a reference policy or ``zoo:NAME``."""
    from multiprox.eval.models import policy_spec_error

    if error := policy_spec_error(text):
        raise argparse.ArgumentTypeError(error)
    return text


def _eval_parser() -> ArgParser:
    ap = ArgParser(
        prog="multiprox eval",
        description="Evaluate trained runs or reference "
        "policies on a fixed, seeded episode set and print the paper's Table I.",
    )
    ap.add_argument("runs", nargs="*", help="run directories (or checkpoint files) from multiprox train")
    add_list(ap, "--policy", "a non-learned reference policy (straight, orca) or a trained policy of the "
             "model zoo, zoo:NAME (repeatable)", type=_policy_name)  # fmt: skip
    add_list(ap, "--config", "env config for reference policies (default: both scenarios' configs)")
    ap.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="episodes per model, >= 1 (default: eval.episodes)",
    )
    ap.add_argument(
        "--seed", type=nonneg_int, default=None, help="seed of the episode set (default: eval.seed)"
    )
    add_set(
        ap,
        "config overrides applied to every model, e.g. env.human_model=social_force (trained "
        "runs: env.* and eval.* keys, not env.num_humans / env.num_robots)",
    )
    ap.add_argument(
        "--out", default=None, help="output folder (default: eval_out/ or the single run's eval/)"
    )
    ap.add_argument("--figures", action="store_true", help="also write trajectory figures and a GIF")
    ap.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto")
    ap.add_argument(
        "--paired-against",
        metavar="REWARD",
        default=None,
        help="also compare every trained run with the run of this reward (e.g. base) and the same "
        "training seed, evaluation environment, network and other training settings, over the "
        "episodes both succeeded in",
    )
    return ap


def main_eval(argv=None) -> int:
    """``multiprox eval RUN_DIR... [--policy straight|orca|zoo:NAME] ...``:
    :func:`multiprox.eval.models.evaluate_command`."""
    from multiprox.eval.models import evaluate_command

    ap = _eval_parser()
    args = ap.parse_args(argv)
    if not args.runs and not args.policy:
        ap.error("give run directories and/or --policy straight|orca|zoo:NAME")
    md, out = evaluate_command(
        args.runs, args.policy, args.config, args.overrides, args.device, args.episodes, args.seed,
        args.out, figures=args.figures, paired_against=args.paired_against,
    )  # fmt: skip
    print(md)
    print(f"\nwrote {out}/results.json, table.csv, table.md, table.tex")
    return 0


def main_render(argv=None) -> int:
    """``multiprox render [CONFIG] ...``: :mod:`multiprox.eval.scene`."""
    from multiprox.config import load_config
    from multiprox.eval.scene import render_episode_gif, render_scene

    ap = ArgParser(
        prog="multiprox render",
        description="Pictures of a scene: a frame, "
        "the proxemic cost map of the paper's Figure 2, or an episode GIF.",
    )
    ap.add_argument("config", nargs="?", default=None)
    add_set(ap, "dotted config overrides of the scene, e.g. env.num_humans=10")
    ap.add_argument("--seed", type=nonneg_int, default=0)
    ap.add_argument(
        "--steps", type=nonneg_int, default=20, help="steps of the straight policy before the picture"
    )
    ap.add_argument("--costmap", action="store_true", help="the cost map M_t, kernel and FOV of robot 0")
    ap.add_argument("--gif", default=None, help="write an animated GIF of one episode (straight policy)")
    ap.add_argument("--out", default="render.png")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.overrides)
    if args.gif:
        print(f"wrote {render_episode_gif(cfg, args.gif, args.seed)}")
    else:
        print(f"wrote {render_scene(cfg, args.out, args.seed, args.steps, args.costmap)}")
    return 0


def main_quickstart(argv=None) -> int:
    """``multiprox quickstart``: :func:`multiprox.experiments.quickstart.quickstart`."""
    from multiprox.config import parse_overrides
    from multiprox.experiments.quickstart import quickstart

    ap = ArgParser(prog="multiprox quickstart")
    ap.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="environment steps to train (default: configs/quickstart.yaml, 150k)",
    )
    ap.add_argument("--episodes", type=positive_int, default=50)
    ap.add_argument("--out", default="runs/quickstart")
    add_set(ap, "config overrides of configs/quickstart.yaml, e.g. env.num_humans=10 (--steps wins)")
    args = ap.parse_args(argv)
    print(quickstart(args.out, args.episodes, parse_overrides(args.overrides), args.steps))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``multiprox sweep``."""
    ap = ArgParser(
        prog="multiprox sweep",
        description="Train, evaluate and tabulate every run of an experiment grid "
        "(configs/experiments/*.yaml). Re-running the same command resumes: complete "
        "runs are skipped, interrupted ones resumed, cached evaluations reused; runs another "
        "process is training are left to it. Exit code 0: all selected runs done; 1: a run "
        "failed; 2: bad input; 3: some runs were busy in another process.",
    )
    ap.add_argument("experiment", help="experiment YAML (or the name of one in configs/experiments/)")
    ap.add_argument("--backend", choices=("local", "ray"), default="local")
    ap.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (auto | HOST:PORT); default: start a local Ray instance",
    )
    ap.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="override train.total_steps for every run (the sweep folder gets a "
        "-steps<N> suffix unless --out is given)",
    )
    ap.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes per run")
    ap.add_argument("--eval-seed", type=nonneg_int, default=None, help="seed of the evaluation episode set")
    ap.add_argument("--out", default=None, help="sweep folder (default: the experiment's output.dir)")
    add_set(ap, "config overrides for every run (not grid keys), e.g. train.device=cuda")
    add_list(ap, "--only", "only the runs whose name contains SUBSTRING (repeatable: any of them); a "
             "substring starting with '-' needs the = form: --only=-s0", metavar="SUBSTRING")  # fmt: skip
    ap.add_argument("--dry-run", action="store_true", help="list the runs (one line each), train nothing")
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        help="local: parallel worker processes (1 = in this process); ray: CPUs of the "
        "local Ray instance started without --address (default: all)",
    )
    return ap


def main_sweep(argv: list[str] | None = None) -> int:
    """``multiprox sweep EXPERIMENT.yaml ...``: :func:`multiprox.experiments.driver.run_sweep`."""
    from multiprox.config import ConfigError
    from multiprox.experiments.driver import dry_run, plan_sweep, run_sweep

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    if args.address and args.backend != "ray":
        ap.error("--address needs --backend ray")
    try:
        plan = plan_sweep(
            args.experiment,
            args.overrides,
            steps=args.steps,
            out=args.out,
            only=args.only,
            episodes=args.episodes,
            eval_seed=args.eval_seed,
            argv=list(argv) if argv is not None else sys.argv[1:],
        )
        if args.dry_run:
            return dry_run(plan)
        return run_sweep(plan, args.backend, workers=args.workers, address=args.address)
    except ConfigError as e:
        print(f"multiprox sweep: error: {e}", file=sys.stderr)
        return 2


def main_zoo(argv=None) -> int:
    """``multiprox zoo [list]`` prints the model zoo; ``multiprox zoo export RUN NAME ...`` adds a
    finished run's final policy to it (a development command: it writes into the package)."""
    from multiprox import zoo

    ap = ArgParser(
        prog="multiprox zoo", description="The model zoo: trained policies shipped with the package."
    )
    sub = ap.add_subparsers(dest="action")
    sub.add_parser("list", help="list the zoo's policies (the default)")
    ex = sub.add_parser("export", help="add a finished run's final policy to the zoo")
    ex.add_argument("run", help="a finished run folder (with final.pt)")
    ex.add_argument("name", help="the entry's name, e.g. attngraph-small-rp-cc15-2e6")
    ex.add_argument("--description", required=True)
    ex.add_argument("--command", required=True, help="the exact command that trained the run")
    ex.add_argument("--zoo-dir", default=str(zoo.ZOO_DIR), help="default: the package's zoo folder")
    ex.add_argument("--replace", action="store_true", help="overwrite an entry of the same name")
    ex.add_argument(
        "--reevaluate",
        action="store_true",
        help="evaluate with this code instead of reusing the run's cached sweep evaluation",
    )
    args = ap.parse_args(argv)
    if args.action == "export":
        from multiprox.zoo.publish import export

        e = export(
            args.run, args.name, args.description, args.command, args.zoo_dir, args.replace,
            reevaluate=args.reevaluate,
        )  # fmt: skip
        print(f"wrote {args.zoo_dir}/{e.file} ({e.sha256[:12]}) and {args.zoo_dir}/{zoo.INDEX}")
        return 0
    names = zoo.verify()
    print(zoo.table() if names else "the zoo is empty")
    return 0


def main_curves(argv=None) -> int:
    """``multiprox curves RUN_DIR... --out curves.png``: training curves of run folders, one
    curve per group of seeds (mean ± std)."""
    from multiprox.eval.plots import plot_learning_curves

    ap = ArgParser(
        prog="multiprox curves",
        description="Training curves (progress.csv) of run folders: one panel per metric, one curve "
        "per run name without its -s<seed> suffix (mean ± std over the seeds).",
    )
    ap.add_argument("runs", nargs="+", help="run folders (with progress.csv)")
    add_list(
        ap, "--metric", "a progress.csv column (repeatable; default: success_rate, timeout_rate, mean_return)"
    )
    ap.add_argument("--smooth", type=positive_int, default=20, help="moving average over N log rows")
    ap.add_argument("--title", default=None)
    ap.add_argument("--out", default="curves.png")
    args = ap.parse_args(argv)
    metrics = args.metric or ["success_rate", "timeout_rate", "mean_return"]
    plot_learning_curves(args.runs, args.out, metrics, args.smooth, args.title)  # bad data: ConfigError
    print(f"wrote {args.out}")
    return 0


def main_snapshots(argv=None) -> int:
    """``multiprox snapshots RUN_DIR... --out snapshots.png``: every snapshot of the runs
    evaluated on the shared episode set (cached), as curves of the paper's metrics."""
    from multiprox.config import parse_overrides
    from multiprox.contract import SNAPSHOT_METRICS
    from multiprox.experiments.snapshots import snapshot_report, unknown_metric

    ap = ArgParser(
        prog="multiprox snapshots",
        description="Evaluate every snapshot of run folders (train.snapshot_every; final.pt last) on "
        "the shared episode set and plot the metrics against environment steps, one curve per run "
        "name without its -s<seed> suffix (mean ± std over the seeds). Evaluations are cached next "
        "to each snapshot.",
    )
    ap.add_argument("runs", nargs="+", help="run folders")
    ap.add_argument("--episodes", type=positive_int, default=100)
    ap.add_argument("--eval-seed", type=nonneg_int, default=10_000, help="the shared episode set's seed")
    add_list(ap, "--metric", f"an aggregate metric (repeatable; default: {', '.join(SNAPSHOT_METRICS)})")
    add_set(
        ap,
        "evaluation overrides of every run's config, env.* and eval.* keys as for multiprox eval "
        "(cached apart from the plain evaluations)",
    )
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--title", default=None)
    ap.add_argument("--out", default="snapshots.png", help="the figure (the data go to OUT with .json)")
    args = ap.parse_args(argv)
    metrics = args.metric or list(SNAPSHOT_METRICS)
    if bad := unknown_metric(metrics):
        ap.error(f"--metric {bad}")
    out_json = snapshot_report(
        args.runs,
        args.out,
        args.episodes,
        args.eval_seed,
        metrics,
        args.device,
        args.title,
        parse_overrides(args.overrides),
    )
    print(f"wrote {args.out} and {out_json}")
    return 0


# the commands: name -> (function, usage after the name), in --help order
COMMANDS = {
    "train": (main_train, "CONFIG --out runs/NAME [--set KEY=VALUE ...] | train --resume runs/NAME"),
    "eval": (
        main_eval,
        "RUN_DIR... [--episodes 100] [--seed S] [--policy straight|orca|zoo:NAME] [--set KEY=VALUE ...] "
        "[--out DIR]",
    ),
    "render": (main_render, "[CONFIG] [--set KEY=VALUE ...] [--costmap] [--gif PATH] [--out PATH]"),
    "sweep": (
        main_sweep,
        "EXPERIMENT.yaml [--backend local|ray] [--steps N] [--set KEY=VALUE ...] [--dry-run]",
    ),
    "zoo": (main_zoo, "[list] | zoo export RUN_DIR NAME --description TEXT --command TEXT"),
    "curves": (main_curves, "RUN_DIR... [--metric success_rate ...] [--out curves.png]"),
    "snapshots": (
        main_snapshots,
        "RUN_DIR... [--episodes 100] [--metric SR ...] [--set KEY=VALUE ...] [--out snapshots.png]",
    ),
    "quickstart": (main_quickstart, "[--steps N] [--set KEY=VALUE ...] [--out runs/quickstart]"),
}


def _usage() -> str:
    lines = [f"usage: multiprox [--debug] {{{','.join(COMMANDS)}}} ..."]
    lines += [f"  {name} {usage}" for name, (_, usage) in COMMANDS.items()]
    lines.append("  --debug: show the traceback of an error")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(
            f"multiprox: error: unknown command {cmd!r} (one of {', '.join(COMMANDS)}; see multiprox --help)",
            file=sys.stderr,
        )
        return 2
    try:
        return COMMANDS[cmd][0](rest) or 0
    except SystemExit as e:  # argparse: --help (0) or a usage error (2), already printed
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"multiprox {cmd}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        from multiprox.utils import user_error

        if debug or not user_error(e):
            raise
        print(f"multiprox {cmd}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
