"""The compile report's counts (:mod:`wr2l_jax.bench.compile_report`) against programs whose sizes are known."""

import jax
import jax.numpy as jnp

from wr2l_jax.bench.compile_report import program_size
from wr2l_jax.envs.mjx_tasks import MJX_STEP_NAME


def _body(x):
    return jnp.sin(x) * 2.0 + jnp.cos(x)


def _program(step):
    def fn(x):
        x = step(step(x))
        return jax.lax.while_loop(lambda v: v[0] < 10.0, lambda v: step(v) + 1.0, x)

    return fn


def test_every_call_site_is_counted_once_per_copy_after_inlining():
    def mjx_physics_step(x):
        return _body(x)

    assert mjx_physics_step.__name__ == MJX_STEP_NAME  # the name the report looks for
    step = jax.jit(mjx_physics_step)
    x = jnp.ones(3)
    with_calls = program_size(jax.jit(_program(step)).lower(x).as_text())
    inline = program_size(jax.jit(_program(_body)).lower(x).as_text())
    # Three call sites (two in a row, one in the loop body): three copies once XLA inlines them.
    assert with_calls.mjx_steps == 3
    assert inline.mjx_steps == 0
    # Inlining the calls gives exactly the program traced without them.
    assert with_calls.ops == inline.ops > 0
    assert with_calls.while_loops == inline.while_loops == 1


def test_solver_calls_are_counted():
    def solve(a, b):
        return jnp.linalg.solve(a, b)

    a = jnp.eye(3) * 2.0
    size = program_size(jax.jit(jax.vmap(solve, in_axes=(None, 0))).lower(a, jnp.ones((4, 3))).as_text())
    assert size.solver_calls >= 1


def test_compiler_options_are_parsed_and_reach_xla():
    """``--xla`` values become typed XLA options; an option XLA does not know fails its compile (so they are passed
    through, not dropped); a malformed one is refused naming itself."""
    import jax
    import jax.numpy as jnp
    import pytest

    from wr2l_jax.bench.compile_report import measure
    from wr2l_jax.cli.bench import compiler_options

    parsed = compiler_options(["xla_gpu_autotune_level=0", "xla_llvm_disable_expensive_passes=true", "xla_x=1e-3"])
    assert parsed == {"xla_gpu_autotune_level": 0, "xla_llvm_disable_expensive_passes": True, "xla_x": 1e-3}
    assert compiler_options(["xla_gpu_enable_command_buffer="]) == {"xla_gpu_enable_command_buffer": ""}
    for bad in ("gpu_autotune_level=0", "xla_gpu_autotune_level"):
        with pytest.raises(ValueError, match=bad):
            compiler_options([bad])
    x = jax.ShapeDtypeStruct((3,), jnp.float32)
    report = measure("sin", jnp.sin, (x,), compiler_options={"xla_backend_optimization_level": 0})
    assert report.compile_s is not None and report.size.ops >= 1
    with pytest.raises(Exception, match="xla_no_such_option"):
        measure("sin", jnp.sin, (x,), compiler_options={"xla_no_such_option": 1})


def test_the_report_compiles_init_as_a_run_does_and_names_each_rows_options():
    """The report's rows are the programs ``--programs`` names, in its order of rows; init (which a run compiles at
    :func:`~wr2l_jax.xla_cpu_options.run_once_options`) records those options, a training chunk only the user's."""
    import pytest

    from wr2l_jax.bench.compile_report import PROGRAMS, run_report, training_programs
    from wr2l_jax.xla_cpu_options import run_once_options

    programs = training_programs("cartpole")
    assert [p.key for p in programs] == list(PROGRAMS)
    from wr2l_jax.cli import build_parser

    assert build_parser().parse_args(["bench"]).programs == ",".join(PROGRAMS)  # the CLI's default: every program
    (init,) = [p for p in programs if p.key == "init"]
    rows = []
    document = run_report(
        "cartpole", compile=False, programs=("ppo", "init"), compiler_options={"xla_x": 1}, on_row=rows.append
    )
    names = [row["name"] for row in document["programs"]]
    assert names[0].startswith("init") and names[1] == "PPO chunk" and len(rows) == 2
    assert document["programs"][0]["compiler_options"] == {**run_once_options(init.once_pairs), "xla_x": 1}
    assert document["programs"][1]["compiler_options"] == {"xla_x": 1}
    assert all(row["compile_s"] is None and row["ops"] > 0 for row in document["programs"])
    with pytest.raises(ValueError, match="evalution: unknown; allowed: init, bucket, ppo_init, ppo, wr2l, evaluation"):
        run_report("cartpole", compile=False, programs=("evalution",))
