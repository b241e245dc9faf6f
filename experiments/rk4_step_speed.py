"""MJX's RK4 step against the rolled one (``wr2l_jax.envs.rk4``): compile seconds, StableHLO ops and env-steps/s
of the same vmapped rollout, in one process on one device.

    python experiments/rk4_step_speed.py --tasks hopper walker2d --worlds 4096 --steps 100 --out DIR

Each rollout is ``steps`` physics steps (one ``mjx.step`` each, no frame skip) of ``worlds`` worlds under random
controls, compiled cold (persistent cache off), then timed as the median of three calls.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax
import jax.numpy as jnp

from wr2l_jax.bench.compile_report import cold_compiles, program_size
from wr2l_jax.envs import make
from wr2l_jax.envs._mjx import mjx
from wr2l_jax.envs.rk4 import rolled_rk4_step

STEPPERS = {"mjx.step": mjx.step, "rolled RK4": rolled_rk4_step}


def measure(task_name: str, stepper_name: str, worlds: int, steps: int) -> dict:
    """One row: ``stepper_name``'s rollout of ``task_name``."""
    task, stepper = make(task_name), STEPPERS[stepper_name]
    model = task.base_model
    keys = jax.random.split(jax.random.PRNGKey(0), worlds)
    data = jax.vmap(lambda k: task.reset(model, k).physics)(keys)
    controls = jax.random.uniform(jax.random.PRNGKey(1), (steps, worlds, task.action_size), minval=-1.0, maxval=1.0)

    def rollout(d, ctrl):
        def body(d, c):
            d = jax.vmap(lambda di, ci: stepper(model, di.replace(ctrl=ci)))(d, c)
            return d, None

        return jax.lax.scan(body, d, ctrl)[0].qpos

    lowered = jax.jit(rollout).lower(data, controls)
    start = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(3):
        start = time.perf_counter()
        qpos = jax.block_until_ready(compiled(data, controls))
        times.append(time.perf_counter() - start)
    run_s = statistics.median(times)
    return {
        "task": task_name,
        "step": stepper_name,
        "worlds": worlds,
        "steps": steps,
        "ops": program_size(lowered.as_text()).ops,
        "compile_s": round(compile_s, 2),
        "run_s": round(run_s, 4),
        "env_steps_per_s": round(worlds * steps / run_s),
        "finite": bool(jnp.isfinite(qpos).all()),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["hopper"])
    p.add_argument("--worlds", type=int, default=4096)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--out", default=".")
    args = p.parse_args()
    cold_compiles()
    device = jax.devices()[0]
    document = {"device": f"{device.platform} {device.device_kind}", "jax": jax.__version__, "rows": []}
    rows = document["rows"]
    for task_name in args.tasks:
        for stepper_name in STEPPERS:
            rows.append(measure(task_name, stepper_name, args.worlds, args.steps))
            print(json.dumps(rows[-1]), flush=True)
            os.makedirs(args.out, exist_ok=True)
            with open(os.path.join(args.out, "rk4_step_speed.json"), "w") as f:
                json.dump(document, f)


if __name__ == "__main__":
    main()
