"""Command line: ``multiprox {train,eval,render,sweep,zoo,curves,snapshots,quickstart} ...``.

Each subcommand is a thin shell over a library function; ``multiprox SUBCOMMAND --help`` lists
its options.

Errors. A bad command line, config, run folder or checkpoint ends in one line on stderr,
``multiprox CMD: error: ...``, and exit code 2, without a traceback; ``--debug`` (anywhere on the
command line) shows the traceback instead. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys


def _usage() -> str:
    return (
        "usage: multiprox [--debug] {train,eval,render,sweep,zoo,curves,snapshots,quickstart} ...\n"
        "  train CONFIG --out runs/NAME [--set key=value ...] | train --resume runs/NAME\n"
        "  eval RUN_DIR... [--episodes 100] [--seed S] [--policy straight|orca|zoo:NAME] [--out DIR]\n"
        "  render [CONFIG] [--costmap] [--gif PATH] [--out PATH]\n"
        "  sweep EXPERIMENT.yaml [--backend local|ray] [--steps N] [--dry-run]\n"
        "  zoo [list] | zoo export RUN_DIR NAME --description TEXT --command TEXT\n"
        "  curves RUN_DIR... [--metric success_rate ...] [--out curves.png]\n"
        "  snapshots RUN_DIR... [--episodes 100] [--metric SR ...] [--out snapshots.png]\n"
        "  quickstart [--steps N] [--out runs/quickstart]\n"
        "  --debug: show the traceback of an error\n"
    )


class ArgParser(argparse.ArgumentParser):
    """argparse, except that a usage error is one line (``prog: error: ...``) and exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return v


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return v


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def user_error(e: BaseException) -> bool:
    """Whether ``e`` reports bad input (config, files, checkpoints) rather than a bug."""
    import yaml

    from multiprox.config import ConfigError

    if isinstance(e, (ConfigError, OSError, yaml.YAMLError)):
        return True
    ck = sys.modules.get("multiprox.mappo.checkpoint")
    if ck is not None and isinstance(e, ck.CheckpointError):
        return True
    zoo = sys.modules.get("multiprox.zoo")
    return zoo is not None and isinstance(e, zoo.ZooError)


# ----------------------------------------------------------------------------------------------
# the commands
# ----------------------------------------------------------------------------------------------


def main_train(argv: list[str] | None = None) -> int:
    """``multiprox train CONFIG --out runs/NAME [--set k=v ...]`` / ``train --resume runs/NAME``."""
    from multiprox.config import ConfigError, load_config, parse_overrides
    from multiprox.mappo.checkpoint import CheckpointError
    from multiprox.mappo.trainer import stop_on_signals, train
    from pathlib import Path
    import json
    import signal

    p = ArgParser(prog="multiprox train", description="Train a policy with PPO/MAPPO.")
    p.add_argument("config", nargs="?", help="YAML config (omit with --resume)")
    p.add_argument("--out", help="run folder to create, e.g. runs/NAME")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR (uses its config.yaml)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="dotted config overrides, e.g. train.lr=3e-4",
    )
    args = p.parse_args(argv)
    try:
        overrides = parse_overrides(args.overrides)
        if args.resume:
            if args.config:
                p.error("give either CONFIG --out DIR or --resume DIR, not both")
            run = Path(args.resume)
            if args.out and Path(args.out) != run:
                p.error("--out must be omitted (or equal the run folder) with --resume")
            if not (run / "config.yaml").is_file():
                raise CheckpointError(f"cannot resume: no config.yaml in run folder {run}")
            cfg = load_config(run / "config.yaml", overrides)
            with stop_on_signals():  # SIGTERM (a cluster's preemption) and SIGINT: checkpoint, exit
                summary = train(cfg, run, resume=True)
        else:
            if not args.config or not args.out:
                p.error("CONFIG and --out are required (or use --resume RUN_DIR)")
            cfg = load_config(args.config, overrides)
            run = Path(args.out)
            with stop_on_signals():
                summary = train(cfg, args.out)
    except (ConfigError, CheckpointError, OSError) as e:
        print(f"multiprox train: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    if summary.get("stopped_by"):
        name, ckpt = summary["stopped_by"], run / "checkpoint.pt"
        kept = f"checkpoint {ckpt} holds it" if ckpt.is_file() else "nothing was saved yet"
        print(
            f"multiprox train: stopped by {name} after update {summary['updates']} of "
            f"{summary['num_updates']}; {kept}; continue with multiprox train --resume {run}",
            file=sys.stderr,
        )
        return 128 + getattr(signal, name, signal.SIGTERM)
    print(json.dumps(summary, indent=2))
    return 0


def main_eval(argv=None) -> int:
    from multiprox.config import load_config
    from multiprox.eval.runner import (
        REFERENCE_POLICIES,
        LearnedPolicy,
        DuplicateModelError,
        PairingError,
        _default_scenario_configs,
        _run_identity,
        check_run_overrides,
        evaluate,
    )
    import os

    ap = ArgParser(
        prog="multiprox eval",
        description="Evaluate trained runs or reference "
        "policies on a fixed, seeded episode set and print the paper's Table I.",
    )
    ap.add_argument("runs", nargs="*", help="run directories (or checkpoint files) from multiprox train")

    def policy_name(text: str) -> str:
        from multiprox import zoo

        if text in REFERENCE_POLICIES or zoo.is_zoo_spec(text):
            return text
        raise argparse.ArgumentTypeError(
            f"must be one of {', '.join(sorted(REFERENCE_POLICIES))} or zoo:NAME "
            f"(see multiprox zoo), got {text!r}"
        )

    ap.add_argument(
        "--policy",
        type=policy_name,
        action="append",
        default=[],
        help="a non-learned reference policy (straight, orca) or a trained policy of the model "
        "zoo, zoo:NAME (repeatable)",
    )
    ap.add_argument(
        "--config",
        action="append",
        default=[],
        help="env config for reference policies (default: both scenarios' configs)",
    )
    ap.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="episodes per model, >= 1 (default: eval.episodes)",
    )
    ap.add_argument(
        "--seed", type=nonneg_int, default=None, help="seed of the episode set (default: eval.seed)"
    )
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="config override key=value applied to every model, e.g. "
        "env.human_model=social_force (trained runs: env.* and eval.* keys, not "
        "env.num_humans / env.num_robots)",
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
    args = ap.parse_args(argv)
    if not args.runs and not args.policy:
        ap.error("give run directories and/or --policy straight|orca|zoo:NAME")
    from multiprox import zoo

    args.runs += [p for p in args.policy if zoo.is_zoo_spec(p)]  # learned: evaluated like a run
    args.policy = [p for p in args.policy if not zoo.is_zoo_spec(p)]
    from multiprox.config import ConfigError, parse_overrides
    from multiprox.utils import resolve_torch_device

    try:
        resolve_torch_device(args.device, "--device")
    except ValueError as e:
        raise ConfigError(str(e)) from None
    overrides = parse_overrides(args.overrides)
    if args.runs:
        check_run_overrides(overrides)
    models = []
    for run in args.runs:
        pol = LearnedPolicy(run, device=args.device)
        cfg = load_config(pol.cfg, overrides)
        ident = _run_identity(cfg, run, trained=pol.cfg)
        ident["env_overrides"] = {k: v for k, v in overrides.items() if k.startswith("env.")}
        models.append((ident, cfg, pol))
    if args.policy:
        cfgs = args.config or [str(p) for p in _default_scenario_configs()]
        for c in cfgs:
            base = (
                load_config(c, overrides)
                if os.path.exists(c)
                else load_config(None, {"env.scenario": c, **overrides})
            )
            for name in args.policy:
                ident = {
                    "scenario": base.env.scenario,
                    "method": name,
                    "reward": "-",
                    "run": name,
                    "seed": base.seed,
                }
                models.append((ident, base, REFERENCE_POLICIES[name]()))
    cfg0 = models[0][1]
    episodes = cfg0.eval.episodes if args.episodes is None else args.episodes
    seed = cfg0.eval.seed if args.seed is None else args.seed
    from multiprox.eval.runner import check_episode_count

    for _, cfg_m, _ in models:  # before any episode runs: a count whose results cannot fit
        try:
            check_episode_count(cfg_m, episodes, record=args.figures)
        except ConfigError as e:
            raise ConfigError(f"--episodes {episodes}: {e}") from None
    single = len(args.runs) == 1 and not args.policy and not zoo.is_zoo_spec(args.runs[0])
    out = args.out or (os.path.join(args.runs[0], "eval") if single else "eval_out")
    try:
        rows, md = evaluate(
            models,
            episodes,
            seed,
            out,
            figures=args.figures,
            title=f"{episodes} episodes, seed {seed}",
            paired_against=args.paired_against,
        )
    except PairingError as e:
        raise ConfigError(f"--paired-against: {e}") from None
    except DuplicateModelError as e:
        raise ConfigError(str(e)) from None
    print(md)
    print(f"\nwrote {out}/results.json, table.csv, table.md, table.tex")
    return 0


def main_render(argv=None) -> int:
    from multiprox.config import load_config
    from multiprox.env.world import World
    from multiprox.eval.runner import StraightPolicy, run_suite

    ap = ArgParser(
        prog="multiprox render",
        description="Pictures of a scene: a frame, "
        "the proxemic cost map of the paper's Figure 2, or an episode GIF.",
    )
    ap.add_argument("config", nargs="?", default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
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
        from multiprox.eval.plots import animate_episode

        out = run_suite(cfg, StraightPolicy(), episodes=1, seed=args.seed, record=True)
        ep = out["trajectories"][0]
        animate_episode(ep, args.gif, fov_range=ep["fov_range"], fov_angle=ep["fov_angle"])
        print(f"wrote {args.gif}")
        return 0
    world = World(cfg, 1)
    world.reset(args.seed)
    pol = StraightPolicy()
    for _ in range(args.steps):
        world.step(pol(world.observations(), world, None))
        if world.episode_done()[0]:
            break
    if args.costmap:
        from multiprox.env.render import save_costmap_figure

        maps = save_costmap_figure(world, args.out)
        print(f"wrote {args.out} (C_t = {float(maps['C']):.4f})")
    else:
        from PIL import Image

        from multiprox.env.render import render_frame

        Image.fromarray(render_frame(world, 0)).save(args.out)
        print(f"wrote {args.out}")
    return 0


def main_quickstart(argv=None) -> int:
    """Train a small AttnGraph with R_p on circle crossing (5 humans) for a short budget, then
    evaluate it beside the straight and ORCA reference policies and print the table."""
    from multiprox.config import CONFIG_DIR, load_config
    from multiprox.eval.runner import REFERENCE_POLICIES, LearnedPolicy, _run_identity, evaluate
    import os

    ap = ArgParser(prog="multiprox quickstart")
    ap.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="environment steps to train (default: configs/quickstart.yaml, 150k)",
    )
    ap.add_argument("--episodes", type=positive_int, default=50)
    ap.add_argument("--out", default="runs/quickstart")
    args = ap.parse_args(argv)
    from multiprox.mappo.trainer import run_outputs, train

    src = CONFIG_DIR / "quickstart.yaml"
    if not src.exists():
        raise FileNotFoundError(
            f"{src} not found: the package's configs are missing (a broken install?); reinstall multiprox"
        )
    ov = {} if args.steps is None else {"train.total_steps": args.steps}
    cfg = load_config(src, ov)
    args.steps = cfg.train.total_steps
    train(cfg, args.out, resume=bool(run_outputs(args.out)))  # a rerun continues (or restarts) its run
    models = [(_run_identity(cfg, args.out), cfg, LearnedPolicy(args.out))]
    for name in ("straight", "orca"):
        models.append(
            (
                {"scenario": cfg.env.scenario, "method": name, "reward": "-", "run": name, "seed": 0},
                cfg,
                REFERENCE_POLICIES[name](),
            )
        )
    rows, md = evaluate(
        models,
        args.episodes,
        cfg.eval.seed,
        os.path.join(args.out, "eval"),
        title=f"quickstart: {args.steps} training steps, {args.episodes} episodes",
    )
    print(md)
    return 0


def build_parser() -> argparse.ArgumentParser:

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
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override for every run (not a grid key), e.g. train.device=cuda",
    )
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="SUBSTRING",
        help="only the runs whose name contains SUBSTRING (repeatable: any of them); a substring "
        "starting with '-' needs the = form: --only=-s0",
    )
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
    from multiprox.config import ConfigError
    from multiprox.experiments.grid import expand, load_experiment
    from multiprox.experiments.sweep import (
        Manifest,
        _f,
        _parse_set,
        _resolve_experiment_path,
        cached_result,
        execute_run,
        failed_result,
        make_task,
        run_local,
        run_state,
        write_outputs,
    )
    from pathlib import Path
    import time

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    if args.episodes is not None and args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.address and args.backend != "ray":
        ap.error("--address needs --backend ray")
    try:
        exp = load_experiment(_resolve_experiment_path(args.experiment))
        runs = expand(exp, _parse_set(args.overrides), steps=args.steps)
    except ConfigError as e:
        print(f"multiprox sweep: error: {e}", file=sys.stderr)
        return 2
    selected = [r for r in runs if not args.only or any(s in r.name for s in args.only)]
    if args.only and not selected:
        print(
            f"multiprox sweep: error: no run name contains {' or '.join(map(repr, args.only))} "
            f"(e.g. {runs[0].name})",
            file=sys.stderr,
        )
        return 2
    suffix = f"-steps{args.steps}" if args.steps else ""
    out_dir = Path(args.out or (exp.out_dir + suffix))
    # run folders: <sweep>/runs, or the experiment's output.runs (shared between experiments)
    runs_root = out_dir / "runs" if (args.out or not exp.runs_dir) else Path(exp.runs_dir + suffix)
    run_dirs = {r.name: runs_root / r.name for r in runs}
    episodes = args.episodes or exp.eval_episodes or runs[0].config.eval.episodes
    eseed = (
        args.eval_seed
        if args.eval_seed is not None
        else exp.eval_seed
        if exp.eval_seed is not None
        else runs[0].config.eval.seed
    )

    if args.dry_run:
        for r in selected:
            print(f"{r.name}  [{run_state(run_dirs[r.name])}]  {r.describe()}")
        print(
            f"# {len(selected)} of {len(runs)} runs of {exp.name}; sweep folder {out_dir}; "
            f"eval {episodes} episodes, seed {eseed}; nothing trained (--dry-run)",
            file=sys.stderr,
        )
        return 0

    quiet = args.backend == "ray" or args.workers > 1
    tasks = [make_task(r, run_dirs[r.name], episodes, eseed, exp.eval_device, quiet) for r in selected]
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(
        out_dir / "sweep.json",
        exp,
        runs,
        run_dirs,
        {
            "sweep_dir": str(out_dir),
            "backend": args.backend,
            "argv": list(argv) if argv is not None else sys.argv[1:],
            "eval": {"episodes": episodes, "seed": eseed},
        },
    )
    results: dict[str, dict] = {}
    pending = []
    for r, t in zip(selected, tasks):
        hit = cached_result(t)
        if hit is not None:
            results[r.name] = hit
            manifest.set(r.name, status="done", trained="skipped", evaluated="cached")
        else:
            pending.append(t)
    selected_names = {r.name for r in selected}
    for r in runs:  # runs outside --only: report (and tabulate) what their folders already hold
        if r.name in selected_names:
            continue
        t = make_task(r, run_dirs[r.name], episodes, eseed, exp.eval_device, quiet)
        hit = cached_result(t)
        if hit is not None:
            results[r.name] = hit
        if hit is not None:
            manifest.set(r.name, status="done", trained="skipped", evaluated="cached")
        else:
            manifest.data["runs"][r.name]["status"] = "not_selected"
    manifest.write()
    print(
        f"multiprox sweep {exp.name}: {len(runs)} runs, {len(selected)} selected, "
        f"{len(selected) - len(pending)} already done, {len(pending)} to run "
        f"({args.backend}); folder {out_dir}",
        flush=True,
    )

    done_count = [0]

    def on_start(task, status="running"):
        manifest.update(task["name"], status=status, started=time.strftime("%Y-%m-%dT%H:%M:%S"))

    def on_result(task, res):
        done_count[0] += 1
        results[task["name"]] = res
        manifest.update(
            task["name"],
            **{k: v for k, v in res.items() if k != "aggregate"},
            finished=time.strftime("%Y-%m-%dT%H:%M:%S"),
        )
        head = f"[{done_count[0]}/{len(pending)}] {task['name']}"
        if res["status"] == "done":
            a = res["aggregate"] or {}
            secs = res["train_seconds"]
            tr = res["trained"] + (f" {secs:.1f}s" if secs is not None else "")
            print(
                f"{head}: trained {tr}, eval {res['evaluated']}: SR={_f(a.get('SR'))} "
                f"MD={_f(a.get('MD'))} SC_0.45={_f(a.get('SC_0.45'))}",
                flush=True,
            )
        elif res["status"] == "busy":
            print(f"{head}: left to another process: {res['error']}", flush=True)
        elif res["status"] == "interrupted":
            print(f"{head}: {res['error']}", file=sys.stderr, flush=True)
        else:
            print(f"{head}: FAILED in {res['stage']}: {res['error']}", file=sys.stderr, flush=True)

    from multiprox.mappo.trainer import signal_name, stop_on_signals, stop_requested

    stopped = None
    if pending:
        # SIGTERM / SIGINT: no further run starts, the running ones checkpoint and stop (in a pool
        # every worker is told), then the tables are written from what is done
        with stop_on_signals():
            if args.backend == "ray":
                from multiprox.experiments.ray_backend import run_ray

                try:
                    run_ray(
                        pending,
                        on_result,
                        execute_run,
                        failed_result,
                        address=args.address,
                        resources=exp.resources,
                        num_cpus=args.workers if args.workers > 1 else None,
                        on_start=on_start,
                    )
                except RuntimeError as e:  # ray missing, impossible resource request
                    print(f"multiprox sweep: error: {e}", file=sys.stderr)
                    return 2
            else:
                run_local(pending, on_result, workers=args.workers, on_start=on_start)
            stopped = stop_requested()

    for r in runs:  # runs other processes finished meanwhile (busy here, or outside --only)
        if results.get(r.name, {}).get("status") in (None, "busy"):
            hit = cached_result(make_task(r, run_dirs[r.name], episodes, eseed, exp.eval_device, quiet))
            if hit is not None:
                results[r.name] = hit
    out = write_outputs(exp, runs, results, out_dir, episodes, eseed)
    if out["markdown"]:
        print("\n" + out["markdown"])
    status = {n: results.get(n, {}).get("status") for n in (r.name for r in selected)}
    if stopped is not None:
        left = [n for n, st in status.items() if st not in ("done", "busy")]
        print(
            f"multiprox sweep: stopped by {signal_name(stopped)}: {len(left)} of {len(selected)} runs "
            "not finished (the running ones saved a checkpoint); rerun the same command to go on",
            file=sys.stderr,
        )
        return 128 + stopped
    failed = [n for n, st in status.items() if st not in ("done", "busy")]
    busy = [n for n, st in status.items() if st == "busy"]
    print(
        f"wrote {out_dir}/results.json, table.{{csv,md,tex}}"
        + (f", {', '.join(out['figures'])}" if out["figures"] else "")
        + ", sweep.json"
    )
    if busy:
        print(
            f"multiprox sweep: {len(busy)} of {len(selected)} runs are being trained by another "
            f"process ({', '.join(busy)}): rerun this command when it is done to tabulate them",
            file=sys.stderr,
        )
    if failed:
        print(f"multiprox sweep: {len(failed)} of {len(selected)} runs FAILED:", file=sys.stderr)
        for n in failed:
            res = results.get(n, {})
            where = run_dirs[n] / "error.txt"
            hint = f" (see {where})" if where.is_file() else ""
            print(f"  {n}: {res.get('stage')}: {res.get('error')}{hint}", file=sys.stderr)
        return 1
    return 3 if busy else 0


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
    ap.add_argument(
        "--metric",
        action="append",
        default=[],
        help="a progress.csv column (repeatable; default: success_rate, timeout_rate, mean_return)",
    )
    ap.add_argument("--smooth", type=positive_int, default=20, help="moving average over N log rows")
    ap.add_argument("--title", default=None)
    ap.add_argument("--out", default="curves.png")
    args = ap.parse_args(argv)
    metrics = args.metric or ["success_rate", "timeout_rate", "mean_return"]
    from multiprox.config import ConfigError
    from multiprox.eval.plots import CurveDataError

    try:
        plot_learning_curves(args.runs, args.out, metrics, args.smooth, args.title)
    except CurveDataError as e:  # a missing column, an empty or unreadable progress.csv
        raise ConfigError(str(e)) from None
    print(f"wrote {args.out}")
    return 0


def main_snapshots(argv=None) -> int:
    """``multiprox snapshots RUN_DIR... --out snapshots.png``: every snapshot of the runs
    evaluated on the shared episode set (cached), as curves of the paper's metrics."""
    import json
    from pathlib import Path

    from multiprox.eval.plots import plot_snapshot_curves
    from multiprox.experiments.snapshots import snapshot_curves
    from multiprox.utils import atomic_write_text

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
    ap.add_argument(
        "--metric",
        action="append",
        default=[],
        help="an aggregate metric (repeatable; default: SR, CR, TO, MD, SC_0.45)",
    )
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--title", default=None)
    ap.add_argument("--out", default="snapshots.png", help="the figure (the data go to OUT with .json)")
    args = ap.parse_args(argv)
    metrics = args.metric or ["SR", "CR", "TO", "MD", "SC_0.45"]
    from multiprox.eval.metrics import aggregate

    known = sorted(aggregate([]))
    bad = [m for m in metrics if m not in known]
    if bad:
        ap.error(f"--metric {bad[0][:40]!r} is not an aggregate metric (one of {', '.join(known)})")

    def progress(p):
        state = "cached" if p["cached"] else "evaluated"
        a = p["aggregate"]
        print(f"{p['file']}: {state}, update {p['update']}, SR={a.get('SR')}", flush=True)

    data = snapshot_curves(args.runs, args.episodes, args.eval_seed, metrics, args.device, progress)
    plot_snapshot_curves(data, args.out, metrics, args.title)
    out_json = str(Path(args.out).with_suffix(".json"))
    atomic_write_text(
        out_json, json.dumps({"episodes": args.episodes, "seed": args.eval_seed, "groups": data}, indent=1)
    )
    print(f"wrote {args.out} and {out_json}")
    return 0


def _dispatch(cmd: str, rest: list[str]) -> int | None:
    if cmd == "train":
        return main_train(rest)
    if cmd == "eval":
        return main_eval(rest)
    if cmd == "render":
        return main_render(rest)
    if cmd == "sweep":
        return main_sweep(rest)
    if cmd == "zoo":
        return main_zoo(rest)
    if cmd == "curves":
        return main_curves(rest)
    if cmd == "snapshots":
        return main_snapshots(rest)
    if cmd == "quickstart":
        return main_quickstart(rest)
    raise KeyError(cmd)


COMMANDS = ("train", "eval", "render", "sweep", "zoo", "curves", "snapshots", "quickstart")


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
        return _dispatch(cmd, rest) or 0
    except SystemExit as e:  # argparse: --help (0) or a usage error (2), already printed
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"multiprox {cmd}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if debug or not user_error(e):
            raise
        print(f"multiprox {cmd}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
