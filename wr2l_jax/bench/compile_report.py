"""The compile report: how big each program of a training run is, and how long XLA takes to compile it cold.

For one task and preset, every program a run compiles (``init``: the bucket, H0, the ball and its probe set, the PPO
state; the ball check's held-out bucket; the PPO baseline's init and training chunk; the WR²L training chunk; one
evaluation chunk) is lowered with ``jax.jit(...).lower`` and reported as:

- ``ops``: StableHLO operations after inlining every call (XLA inlines each call site, so a function called
  from three places counts three times: this is the size XLA compiles);
- ``mjx_steps``: copies of the MJX physics step after inlining (:data:`wr2l_jax.envs.mjx_tasks.MJX_STEP_NAME`
  marks it), the thing compile time grows with on MJX tasks;
- ``while_loops`` and ``solver_calls`` (LAPACK/cuSOLVER kernels: Cholesky, LU, eigh; the batched ones are
  what XLA:CPU's pool can deadlock on, :mod:`wr2l_jax.cpu_safety`), after inlining;
- ``lower_s`` and ``compile_s``: seconds to trace-and-lower (JAX's trace caches cleared first) and to compile,
  with JAX's persistent cache off; ``init`` compiles at the options a run gives it (``compiler_options``).

It runs on whatever device JAX finds, the CPU included, so a change to a jitted program is measured where it is
made. ``wr2l bench --compile ENV`` prints it and writes ``compile.json``.
"""

from __future__ import annotations

import collections
import dataclasses
import re
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from wr2l_jax.envs.mjx_tasks import MJX_STEP_NAME
from wr2l_jax.xla_cpu_options import run_once_options

_FUNC = re.compile(r"^\s*func\.func (?:public |private )?@([\w.$-]+)\(")
_CALL = re.compile(r"\bcall @([\w.$-]+)\(")
_OP = re.compile(r"\b(?:stablehlo|chlo|mhlo)\.[a-z_]+")
_SOLVER = re.compile(r"custom_call @\w*(?:lapack|cusolver|hipsolver)\w*")


class ProgramSize(NamedTuple):
    """One program's size after inlining (see the module docstring)."""

    ops: int
    mjx_steps: int
    while_loops: int
    solver_calls: int


def _functions(text: str) -> dict[str, list[str]]:
    """``{function name: its body's lines}`` of a StableHLO module's text."""
    bodies: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in text.splitlines():
        match = _FUNC.match(line)
        if match:
            current = bodies.setdefault(match.group(1), [])
        elif current is not None:
            current.append(line)
    return bodies


def program_size(text: str) -> ProgramSize:
    """The size of the StableHLO module ``text`` after inlining every call into ``main``."""
    bodies = _functions(text)
    own = {}
    for name, lines in bodies.items():
        body = "\n".join(lines)
        own[name] = (
            collections.Counter(
                ops=len(_OP.findall(body)),
                while_loops=body.count("stablehlo.while"),
                solver_calls=len(_SOLVER.findall(body)),
            ),
            collections.Counter(_CALL.findall(body)),
        )
    memo: dict[str, collections.Counter] = {}

    def inlined(name: str) -> collections.Counter:
        if name not in memo:
            counts, calls = own[name]
            total = collections.Counter(counts)
            for callee, n in calls.items():
                if callee in own:
                    for key, value in inlined(callee).items():
                        total[key] += n * value
                    if MJX_STEP_NAME in callee:
                        total["mjx_steps"] += n
            memo[name] = total
        return memo[name]

    total = inlined("main")
    return ProgramSize(
        ops=total["ops"],
        mjx_steps=total["mjx_steps"],
        while_loops=total["while_loops"],
        solver_calls=total["solver_calls"],
    )


@dataclasses.dataclass(frozen=True)
class ProgramReport:
    """One row of the report."""

    name: str
    size: ProgramSize
    lower_s: float
    compile_s: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.size._asdict(), "lower_s": self.lower_s, "compile_s": self.compile_s}


def measure(
    name: str, fn: Callable, args: tuple, compile: bool = True, compiler_options: dict[str, Any] | None = None
) -> ProgramReport:
    """Lower ``jax.jit(fn)(*args)``, count it, and (with ``compile``) compile it cold, with XLA's
    ``compiler_options`` (``{"xla_gpu_autotune_level": 0}``: the levers of the compile table) where given."""
    # Cold traces too: functions traced once per process (wr2l_jax.traced) would otherwise reuse the traces of
    # the rows before (and of building the arguments' shapes).
    jax.clear_caches()
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    lower_s = time.perf_counter() - t0
    size = program_size(lowered.as_text())
    compile_s = None
    if compile:
        t0 = time.perf_counter()
        lowered.compile(compiler_options=compiler_options)
        compile_s = time.perf_counter() - t0
    return ProgramReport(name, size, lower_s, compile_s)


def cold_compiles() -> None:
    """Turn JAX's persistent compilation cache off for this process, so every compile is measured cold."""
    jax.config.update("jax_enable_compilation_cache", False)


def format_table(rows: list[dict]) -> str:
    """The report as a markdown table."""
    head = "| program | StableHLO ops | MJX-step copies | while loops | LAPACK calls | lower s | compile s |"
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        compile_s = "—" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
        lines.append(
            f"| {r['name']} | {r['ops']:,} | {r['mjx_steps']} | {r['while_loops']} | {r['solver_calls']} | "
            f"{r['lower_s']:.1f} | {compile_s} |"
        )
    return "\n".join(lines)


class Program(NamedTuple):
    """One row of the report: ``fn(*args)`` as a run compiles it (``once_pairs``: a program that runs once, on its
    bucket of that many pairs, compiled at :func:`~wr2l_jax.xla_cpu_options.run_once_options` as a run's ``init``
    is; None for a training chunk)."""

    key: str  # as ``--programs`` names it
    name: str
    fn: Callable
    args: tuple
    once_pairs: int | None = None


def training_programs(env: str, preset_name: str = "smoke", **overrides) -> list[Program]:
    """Every program a run of ``env`` compiles: WR²L's ``init`` and its ball check's bucket, the PPO baseline's and
    WR²L's training chunks, and one evaluation chunk (Fig. 5's random systems). Arguments are shapes
    (``jax.ShapeDtypeStruct``), so nothing is simulated to build them."""
    from wr2l_jax.evaluation import Evaluator, deterministic_act, random_systems
    from wr2l_jax.evaluation.core import chunk_size_for
    from wr2l_jax.train.config import preset
    from wr2l_jax.train.trainer import make_train

    key = jax.random.PRNGKey(0)
    wr2l = make_train(preset(env, preset_name, algo="wr2l", **overrides))
    ppo = make_train(preset(env, preset_name, algo="ppo", **overrides))
    wr2l_state = jax.eval_shape(wr2l.init, key)
    ppo_state = jax.eval_shape(ppo.init, key)
    test_set = "high" if "high" in wr2l.task.param_spec.sets else "1d"
    systems = random_systems(wr2l.task, 1000, test_set, 0.5, seed=0, phi0=wr2l.config.phi0)
    episodes = 20
    evaluator = Evaluator(wr2l.task, systems.parameterization, deterministic_act(wr2l.learner), episodes, 1000)
    chunk = chunk_size_for(len(systems) + 1, episodes)
    phis = jax.ShapeDtypeStruct((chunk, systems.parameterization.size), jax.numpy.result_type(float))
    pairs = wr2l.bucket_pairs
    return [
        Program("init", "init (bucket, H0, ball, probe set, PPO state)", wr2l.init, (key,), once_pairs=pairs),
        Program("bucket", "the ball check's held-out bucket", wr2l.collect_bucket, (key,), once_pairs=pairs),
        Program("ppo_init", "PPO init (its resets; no bucket)", ppo.init, (key,), once_pairs=ppo.bucket_pairs),
        Program("ppo", "PPO chunk", ppo.train_chunk, (ppo_state,)),
        Program("wr2l", "WR²L chunk", wr2l.train_chunk, (wr2l_state,)),
        Program(
            "evaluation",
            f"evaluation chunk ({chunk} systems × {episodes} episodes)",
            evaluator._episodes,
            (wr2l_state.learner, phis, key),
        ),
    ]


PROGRAMS = ("init", "bucket", "ppo_init", "ppo", "wr2l", "evaluation")  # the keys of training_programs' rows, in order


def run_report(
    env: str,
    preset_name: str = "smoke",
    compile: bool = True,
    on_row=None,
    programs=PROGRAMS,
    compiler_options: dict[str, Any] | None = None,
) -> dict:
    """The compile report of ``env``'s ``programs`` (keys of :data:`PROGRAMS`, :func:`training_programs`), cold,
    with XLA's ``compiler_options`` where given; ``on_row(document)`` after each program, so a run cut off keeps
    what it measured."""
    unknown = [p for p in programs if p not in PROGRAMS]
    if unknown:
        raise ValueError(f"programs {', '.join(unknown)}: unknown; allowed: {', '.join(PROGRAMS)}")
    cold_compiles()
    device = jax.devices()[0]
    document = {
        "env": env,
        "preset": preset_name,
        "device": f"{device.platform} {device.device_kind}",
        "jax": jax.__version__,
        "persistent_cache": "off",
        "compiler_options": dict(compiler_options or {}),
        "programs": [],
    }
    for program in training_programs(env, preset_name):
        if program.key not in programs:
            continue
        print(f"[compile report] {program.name}: lowering{' and compiling' if compile else ''} ...", flush=True)
        once = {} if program.once_pairs is None else run_once_options(program.once_pairs)
        options = {**once, **(compiler_options or {})}
        row = measure(program.name, program.fn, program.args, compile, options).as_dict()
        document["programs"].append({**row, "compiler_options": options})
        if on_row is not None:
            on_row(document)
    return document
