"""Multi-device scaling (issue 8): WR²L training and evaluation throughput on 1, 2, 4, 8 devices of one host.

    python experiments/scaling.py [--env hopper] [--devices 1,2,4,8] [--systems 1000] [--quick] [--out DIR]

For each device count: one outer iteration of the ``paper`` preset (``train_chunk`` with ``chunk=1``, compiled
first; median of ``--repeats`` calls after a warm-up call) and the ``--systems`` random-system evaluation
(``--episodes`` episodes of ``--max-steps`` steps each, one call after an untimed one). Writes ``scaling.json``
with env-steps/s and the scaling efficiency ``throughput(n) / (n · throughput(1))``. ``--quick`` is a CPU check of
the script (cart-pole smoke sizes; run it with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``), not a
measurement.
"""

from __future__ import annotations

import argparse
import json
import os

import jax

from wr2l_jax import sharding
from wr2l_jax.bench.physics import median_seconds
from wr2l_jax.evaluation import Evaluator, deterministic_act, random_systems
from wr2l_jax.train.config import preset
from wr2l_jax.train.trainer import make_train


def measure(args: argparse.Namespace, devices: int) -> dict:
    mesh = sharding.make_mesh(devices)
    config = preset(args.env, "smoke" if args.quick else "paper", outer_iterations=1, chunk=1)
    trainer = make_train(config, mesh)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(trainer.train_chunk)
    train_s, _ = median_seconds(chunk, (state,), args.repeats)
    simulated = (
        config.env_steps_per_outer
        + trainer.eval_env_steps
        + config.wr2l.adversary_iterations * trainer.adversary_steps_per_iteration
    )  # Phase I at its iteration cap

    systems = random_systems(trainer.task, args.systems, "2d", 0.5, 0, dict(config.phi0))
    evaluator = Evaluator(
        trainer.task, systems.parameterization, deterministic_act(trainer.learner), args.episodes, args.max_steps, mesh
    )
    run_eval = lambda: evaluator(state.learner, systems.phis, systems.reference, jax.random.PRNGKey(1))  # noqa: E731
    eval_s, _ = median_seconds(run_eval, (), 1)
    eval_steps = (args.systems + 1) * args.episodes * args.max_steps  # φ0 rides along
    return {
        "devices": devices,
        "train_outer_s": train_s,
        "train_env_steps_per_s": config.env_steps_per_outer / train_s,
        "train_simulated_steps_per_s": simulated / train_s,
        "eval_s": eval_s,
        "eval_env_steps_per_s": eval_steps / eval_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=None, help="task (default hopper; cartpole with --quick)")
    parser.add_argument("--devices", default=None, help="comma-separated counts (default 1,2,4,8 up to the devices)")
    parser.add_argument("--systems", type=int, default=None, help="test systems (default 1000; 8 with --quick)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per system (default 20; 2 with --quick)")
    parser.add_argument("--max-steps", type=int, default=None, help="episode cap (default 1000; 50 with --quick)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="tiny sizes: checks the script on a CPU")
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    args = parser.parse_args()
    quick = args.quick
    args.env = args.env or ("cartpole" if quick else "hopper")
    args.systems = args.systems or (8 if quick else 1000)
    args.episodes = args.episodes or (2 if quick else 20)
    args.max_steps = args.max_steps or (50 if quick else 1000)
    available = len(jax.devices())
    counts = [int(n) for n in args.devices.split(",")] if args.devices else [n for n in (1, 2, 4, 8) if n <= available]
    rows = []
    for n in counts:
        rows.append(measure(args, n))
        base = rows[0]
        for key in ("train_env_steps_per_s", "eval_env_steps_per_s"):
            rows[-1][key.replace("env_steps_per_s", "efficiency")] = rows[-1][key] / (n / base["devices"] * base[key])
        print(json.dumps(rows[-1]), flush=True)
    result = {
        "env": args.env,
        "quick": quick,
        "device_kind": jax.devices()[0].device_kind,
        "systems": args.systems,
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "rows": rows,
    }
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "scaling.json"), "w") as f:
        json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
