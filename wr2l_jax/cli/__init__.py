"""The ``wr2l`` command line; each subcommand lives in its own module and registers itself in :data:`COMMANDS`.

Building the parser imports neither JAX nor the tasks (a command imports them when it runs), so ``--help`` and a
mistyped argument answer at once.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from wr2l_jax.cli.ball import add_ball
from wr2l_jax.cli.bench import add_bench
from wr2l_jax.cli.eval import add_eval
from wr2l_jax.cli.export import add_export, add_play
from wr2l_jax.cli.params import add_params
from wr2l_jax.cli.train import add_train

# Each entry adds one subcommand to the parser.
COMMANDS: list[Callable] = [add_params, add_train, add_eval, add_bench, add_ball, add_export, add_play]

# wr2l_jax.compile_cache.ENV, spelled out: that module imports JAX (tests/test_cli_behaviour.py holds them equal).
CACHE_ENV = "WR2L_COMPILE_CACHE"
INTERRUPTED = 130  # the shell's status for a process stopped by SIGINT (128 + 2)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wr2l", description="Wasserstein Robust RL on JAX + MuJoCo MJX")
    parser.add_argument(
        "--compile-cache",
        metavar="DIR",
        default=None,
        help=f"persistent compilation cache (default ${CACHE_ENV} or ~/.cache/wr2l_jax/xla)",
    )
    parser.add_argument("--no-compile-cache", action="store_true", help="compile every program afresh")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "check", None):  # a command's own argument checks, before anything slow is imported
            args.check(args)
        if not args.no_compile_cache:
            from wr2l_jax import compile_cache

            compile_cache.enable(args.compile_cache)
        return args.func(args)
    except ValueError as err:
        print(f"wr2l: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:
        if not str(interrupt):  # the training loop's interrupt has said where it stopped and how to continue
            print("wr2l: interrupted", file=sys.stderr)
        return _stopped()


def _stopped() -> int:
    """Leave after Ctrl-C with everything written out. A compile that Ctrl-C left running in a worker thread
    (wr2l_jax.progress) cannot be stopped, and a normal exit would wait for it or crash inside it: exit now."""
    sys.stdout.flush()
    sys.stderr.flush()
    progress = sys.modules.get("wr2l_jax.progress")
    if progress is not None and progress.busy():
        os._exit(INTERRUPTED)
    return INTERRUPTED
