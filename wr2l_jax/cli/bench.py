"""``wr2l bench``: the speed benchmark of issue 7 (``make bench``), see :mod:`wr2l_jax.bench.harness`."""

from __future__ import annotations

import argparse
import json
import os
import shlex

from wr2l_jax.tasks import CPU_PIPELINE_TASKS, TASK_NAMES


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (rebuilt from the parsed flags, so in-process calls record it too)."""
    words = ["wr2l", "bench"] + (["--quick"] if args.quick else []) + ["--out", args.out]
    if args.compile is not None:
        words += ["--compile", args.compile, "--preset", args.preset, "--programs", args.programs]
        words += ["--no-compile"] if args.no_compile else []
        words += [w for option in args.xla or () for w in ("--xla", option)]
    words += [
        w
        for flag, value in (("--env", args.env), ("--batch", args.batch))
        if value is not None
        for w in (flag, str(value))
    ]
    return shlex.join(words)


def compiler_options(assignments) -> dict[str, bool | int | float | str]:
    """``["xla_gpu_autotune_level=0", ...]`` as XLA compiler options: ``true``/``false`` as booleans, numbers as
    numbers, the rest as strings."""
    options: dict[str, bool | int | float | str] = {}
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        if not sep or not key.startswith("xla_"):
            raise ValueError(f"--xla {assignment!r}; allowed: xla_NAME=VALUE (an XLA flag without its dashes)")
        lowered = text.lower()
        if lowered in ("true", "false"):
            options[key] = lowered == "true"
            continue
        for kind in (int, float):
            try:
                options[key] = kind(text)
                break
            except ValueError:
                continue
        else:
            options[key] = text
    return options


def _check(args: argparse.Namespace) -> None:
    if args.xla and args.compile is None:
        raise ValueError(f"--xla {args.xla[0]} without --compile ENV; allowed: only with the compile report")
    compiler_options(args.xla or ())


def _compile_report(args: argparse.Namespace) -> int:
    """``--compile ENV``: the sizes and cold compile seconds of a run's programs, into bench.json's ``compile``."""
    from wr2l_jax.bench.compile_report import format_table, run_report

    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "bench.json")
    kept = {}
    if os.path.exists(path):
        with open(path) as f:
            kept = json.load(f)

    def write(report: dict) -> None:  # after every program: a run cut off keeps what it measured
        with open(path, "w") as f:
            json.dump({**kept, "compile": {**report, "command": _command(args)}}, f, indent=2)

    options = compiler_options(args.xla or ())
    report = run_report(args.compile, args.preset, not args.no_compile, write, args.programs.split(","), options)
    with_options = "".join(f", {k}={v}" for k, v in options.items())
    print(f"{report['env']} ({report['preset']} preset) on {report['device']}, persistent cache off{with_options}:")
    print(format_table(report["programs"]))
    print(f"wrote {path}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    if args.compile is not None:
        return _compile_report(args)
    if args.env is not None and args.env not in CPU_PIPELINE_TASKS:
        raise ValueError(
            f"--env {args.env}: no Gymnasium twin to compare with; allowed: {', '.join(CPU_PIPELINE_TASKS)}"
        )
    # Imported here so that `wr2l --help` and the other commands do not pay for JAX and the tasks.
    from wr2l_jax.bench.harness import bench_config, format_table, run_bench

    cfg = bench_config(args.env, quick=args.quick, batch=args.batch)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "bench.json")

    def write(document: dict) -> None:  # after every measurement: a run cut off keeps what it measured
        with open(path, "w") as f:
            json.dump(document, f, indent=2)

    result = run_bench(cfg, command=_command(args), on_part=write)
    print(format_table(result))
    print(f"wrote {path}")
    return 0


def add_bench(sub) -> None:
    p = sub.add_parser("bench", help="measure raw MJX, training, evaluation and CPU-pipeline speed; write bench.json")
    p.add_argument("--quick", action="store_true", help="tiny sizes (default env cartpole): checks the harness on CPU")
    p.add_argument("--out", default=os.environ.get("OUT", "."), help="directory of bench.json (default $OUT or .)")
    p.add_argument(
        "--env",
        default=None,
        choices=TASK_NAMES,
        help="task trained and evaluated, one with a Gymnasium twin (default hopper; cartpole with --quick)",
    )
    p.add_argument("--batch", type=int, default=None, help="training batch (parallel worlds) instead of the preset's")
    p.add_argument(
        "--compile",
        metavar="ENV",
        default=None,
        choices=TASK_NAMES,
        help="instead: the compile report of ENV's programs (StableHLO ops, MJX-step copies, cold compile seconds)",
    )
    p.add_argument("--preset", default="smoke", choices=("smoke", "paper"), help="with --compile: the preset's sizes")
    p.add_argument("--no-compile", action="store_true", help="with --compile: count the programs, do not compile")
    p.add_argument(
        "--programs",
        default="init,bucket,ppo_init,ppo,wr2l,evaluation",  # compile_report.PROGRAMS, without importing jax here
        help="with --compile: which programs, comma-separated (default: init,bucket,ppo_init,ppo,wr2l,evaluation)",
    )
    p.add_argument(
        "--xla",
        action="append",
        metavar="xla_NAME=VALUE",
        help="with --compile: an XLA compiler option for every program's compile, e.g. --xla "
        "xla_gpu_autotune_level=0 (repeatable): the compile table's levers, measured one process each",
    )
    p.set_defaults(func=cmd_bench, check=_check)
