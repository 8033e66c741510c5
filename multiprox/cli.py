"""Command line: ``multiprox {train,eval,render,sweep,quickstart} ...``.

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
    return ("usage: multiprox [--debug] {train,eval,render,sweep,quickstart} ...\n"
            "  train CONFIG --out runs/NAME [--set key=value ...] | train --resume runs/NAME\n"
            "  eval RUN_DIR... [--episodes 100] [--seed S] [--policy straight|orca] [--out DIR]\n"
            "  render [CONFIG] [--costmap] [--gif PATH] [--out PATH]\n"
            "  sweep EXPERIMENT.yaml [--backend local|ray] [--steps N] [--dry-run]\n"
            "  quickstart [--steps N] [--out runs/quickstart]\n"
            "  --debug: show the traceback of an error\n")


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
    return ck is not None and isinstance(e, ck.CheckpointError)


def _dispatch(cmd: str, rest: list[str]) -> int | None:
    if cmd == "train":
        from multiprox.mappo.trainer import main_train

        return main_train(rest)
    if cmd == "eval":
        from multiprox.eval.runner import main_eval

        return main_eval(rest)
    if cmd == "render":
        from multiprox.eval.runner import main_render

        return main_render(rest)
    if cmd == "sweep":
        from multiprox.experiments.sweep import main_sweep

        return main_sweep(rest)
    if cmd == "quickstart":
        from multiprox.eval.runner import main_quickstart

        return main_quickstart(rest)
    raise KeyError(cmd)


COMMANDS = ("train", "eval", "render", "sweep", "quickstart")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(f"multiprox: error: unknown command {cmd!r} (one of {', '.join(COMMANDS)}; see multiprox "
              "--help)", file=sys.stderr)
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
