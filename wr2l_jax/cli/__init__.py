"""The ``wr2l`` command line; each subcommand lives in its own module and registers itself in :data:`COMMANDS`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from wr2l_jax import compile_cache
from wr2l_jax.cli.ball import add_ball
from wr2l_jax.cli.bench import add_bench
from wr2l_jax.cli.eval import add_eval
from wr2l_jax.cli.export import add_export, add_play
from wr2l_jax.cli.params import add_params
from wr2l_jax.cli.train import add_train

# Each entry adds one subcommand to the parser.
COMMANDS: list[Callable] = [add_params, add_train, add_eval, add_bench, add_ball, add_export, add_play]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wr2l", description="Wasserstein Robust RL on JAX + MuJoCo MJX")
    parser.add_argument(
        "--compile-cache",
        metavar="DIR",
        default=None,
        help=f"persistent compilation cache (default ${compile_cache.ENV} or ~/.cache/wr2l_jax/xla)",
    )
    parser.add_argument("--no-compile-cache", action="store_true", help="compile every program afresh")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.no_compile_cache:
        compile_cache.enable(args.compile_cache)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"wr2l: error: {err}", file=sys.stderr)
        return 2
