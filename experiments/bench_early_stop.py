"""What stopping a batch of episodes early saves: ``play_episodes`` with ``stop_early`` on and off.

    python experiments/bench_early_stop.py [--task hopper] [--worlds 1024] [--max-steps 1000] [--out DIR]

``W`` episodes of at most ``max_steps`` steps under φ0, vmapped as the evaluator and Phase I run them, with the
PPO initialisation's deterministic policy (an untrained policy: its episodes end early, as early in training).
Both programs are compiled before the clock starts; times are medians of 3 calls after a warm-up. The returns and
lengths of the two modes must agree (checked). Prints a table and writes ``bench_early_stop.json``.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import numpy as np

from wr2l_jax.bench.physics import median_seconds
from wr2l_jax.envs import make
from wr2l_jax.episodes import play_episodes
from wr2l_jax.ppo import default_config, make_ppo


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="hopper")
    parser.add_argument("--worlds", type=int, default=1024)
    parser.add_argument("--max-steps", type=int, default=1000)
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    args = parser.parse_args()
    task = make(args.task)
    ppo = make_ppo(default_config(args.task, "gpu"), task)
    state = ppo.init(jax.random.PRNGKey(0), task.base_model)
    policy = ppo.act_fn(state, deterministic=True)
    rows = []
    for stop_early in (False, True):
        program = jax.jit(
            lambda m, k, s=stop_early: play_episodes(
                task, m, policy, k, num_episodes=args.worlds, max_steps=args.max_steps, stop_early=s
            )
        )
        compiled = program.lower(task.base_model, jax.random.PRNGKey(1)).compile()
        seconds, episodes = median_seconds(compiled, (task.base_model, jax.random.PRNGKey(1)), repeats=3)
        lengths = np.asarray(episodes.lengths)
        stepped = args.worlds * (int(lengths.max()) if stop_early else args.max_steps)
        rows.append(
            {
                "stop_early": stop_early,
                "seconds": seconds,
                "live_world_steps": int(lengths.sum()),
                "stepped_world_steps": stepped,
                "live_env_steps_per_s": int(lengths.sum()) / seconds,
                "returns": np.asarray(episodes.returns),
                "lengths": lengths,
            }
        )
    fixed, early = rows
    np.testing.assert_allclose(early["returns"], fixed["returns"], rtol=1e-5)
    np.testing.assert_array_equal(early["lengths"], fixed["lengths"])
    device = jax.devices()[0].device_kind
    result = {
        "device": device,
        "jax": jax.__version__,
        "task": args.task,
        "worlds": args.worlds,
        "max_steps": args.max_steps,
        "policy": "PPO initialisation (untrained), deterministic",
        "mean_length": float(fixed["lengths"].mean()),
        "max_length": int(fixed["lengths"].max()),
        "rows": [{k: v for k, v in r.items() if k not in ("returns", "lengths")} for r in rows],
        "speedup": fixed["seconds"] / early["seconds"],
    }
    print(
        f"{device}, {args.task}, {args.worlds} worlds x <= {args.max_steps} steps; episode length mean "
        f"{result['mean_length']:.1f}, max {result['max_length']}"
    )
    print(f"{'stop_early':>10} {'seconds':>9} {'stepped':>12} {'live':>10} {'live steps/s':>13}")
    for r in result["rows"]:
        print(
            f"{r['stop_early']!s:>10} {r['seconds']:9.3f} {r['stepped_world_steps']:12,d} "
            f"{r['live_world_steps']:10,d} {r['live_env_steps_per_s']:13,.0f}"
        )
    print(f"speedup of stop_early: {result['speedup']:.1f}x (returns and lengths identical)")
    with open(os.path.join(args.out, "bench_early_stop.json"), "w") as f:
        json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
