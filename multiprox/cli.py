"""Command line: ``multiprox {train,eval,render,sweep,bench} ...``.

Each subcommand is a thin shell over a library function; ``multiprox SUBCOMMAND --help`` lists
its options."""

from __future__ import annotations

import sys


def _usage() -> str:
    return ("usage: multiprox {train,eval,render,sweep,quickstart} ...\n"
            "  train CONFIG --out runs/NAME [--set key=value ...] | train --resume runs/NAME\n"
            "  eval RUN_DIR... [--episodes 100] [--seed S] [--policy straight|orca] [--out DIR]\n"
            "  render [CONFIG] [--costmap] [--gif PATH] [--out PATH]\n"
            "  sweep EXPERIMENT.yaml [--backend local|ray] [--steps N] [--dry-run]\n"
            "  quickstart [--steps N] [--out runs/quickstart]\n")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd == "train":
        from multiprox.mappo.trainer import main_train

        return main_train(rest) or 0
    if cmd == "eval":
        from multiprox.eval.runner import main_eval

        return main_eval(rest) or 0
    if cmd == "render":
        from multiprox.eval.runner import main_render

        return main_render(rest) or 0
    if cmd == "sweep":
        from multiprox.experiments.sweep import main_sweep

        return main_sweep(rest) or 0
    if cmd == "quickstart":
        from multiprox.eval.runner import main_quickstart

        return main_quickstart(rest) or 0
    print(f"multiprox: unknown command {cmd!r}\n" + _usage(), file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
