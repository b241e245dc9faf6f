"""What the CPU safety measure costs (:mod:`wr2l_jax.cpu_safety`): env-steps/s with JAX kept to one core (the
default on a CPU-only machine) against every core (``WR2L_CPU_PIN=off``), each in a fresh process given all cores.

    python experiments/cpu_pin_cost.py [--task hopper] [--batch 64] [--steps 50]

Measures the raw MJX step throughput of ``--task`` (random actions, one shared model, the training solver profile)
and the wall-clock of one cart-pole smoke training run (``make_train(preset("cartpole", "smoke"))``, vmapped over
two seeds: the ``docs/api.md`` idiom that deadlocked unpinned). Unpinned runs can hang: each is given ``--timeout``
seconds and reported as ``hung`` if it does not finish.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

PROGRAM = """
import json, sys, time
import jax
import wr2l_jax
from wr2l_jax.bench.physics import ThroughputCase, median_seconds, throughput_program
from wr2l_jax import make_train, preset

task, batch, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
case = ThroughputCase(task, "fast", batch, per_world_phi=False, steps=steps)
fn, args = throughput_program(case)
fn = jax.jit(fn)
seconds, _ = median_seconds(fn, args, 3)
train = jax.jit(jax.vmap(make_train(preset("cartpole", "smoke"))))
keys = jax.random.split(jax.random.PRNGKey(0), 2)
jax.block_until_ready(train(keys))
t0 = time.perf_counter()
jax.block_until_ready(train(jax.random.split(jax.random.PRNGKey(1), 2)))
print(json.dumps({"cores": len(__import__("os").sched_getaffinity(0)), "env_steps_per_s": batch * steps / seconds,
                  "cartpole_smoke_train_s": time.perf_counter() - t0}))
"""


def measure(pin: bool, args: argparse.Namespace) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("WR2L_CPU_PIN", "XLA_FLAGS")}
    env["JAX_PLATFORMS"] = "cpu"
    env["JAX_DEFAULT_MATMUL_PRECISION"] = "highest"
    if not pin:
        env["WR2L_CPU_PIN"] = "off"
    cores = os.sched_getaffinity(0)
    try:
        done = subprocess.run(
            [sys.executable, "-c", PROGRAM, args.task, str(args.batch), str(args.steps)],
            env=env,
            capture_output=True,
            text=True,
            timeout=args.timeout,
            preexec_fn=lambda: os.sched_setaffinity(0, cores),
        )
    except subprocess.TimeoutExpired:
        return {"pinned": pin, "hung": True}
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-2000:])
    return {"pinned": pin, **json.loads(done.stdout.strip().splitlines()[-1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="hopper")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--timeout", type=float, default=900.0)
    args = parser.parse_args()
    rows = [measure(pin, args) for pin in (True, False)]
    for row in rows:
        print(json.dumps(row))
    if all("env_steps_per_s" in r for r in rows):
        print(f"pinned / all cores: {rows[0]['env_steps_per_s'] / rows[1]['env_steps_per_s']:.2f}× env-steps/s")


if __name__ == "__main__":
    main()
