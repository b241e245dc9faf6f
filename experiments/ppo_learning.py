"""PPO alone at φ0 (the baseline, and WR²L's Phase II): learning curves per task and seed.

    python experiments/ppo_learning.py --tasks inverted_pendulum hopper --seeds 0 1 2 --budget 20000000 --out DIR

For each task the GPU preset (``wr2l_jax.ppo.presets``) runs in chunks of PPO iterations; after each chunk the
deterministic policy is evaluated on 16 whole episodes at φ0. Writes ``ppo_learning.json`` and one
``ppo_<task>.png`` per task (evaluation return against env steps, one line per seed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wr2l_jax.envs import make  # noqa: E402
from wr2l_jax.ppo import default_config, make_ppo  # noqa: E402


def learn(task_name: str, seed: int, budget: int, chunks: int, profile: str) -> dict:
    task = make(task_name) if task_name.startswith("cartpole") else make(task_name, profile=profile)
    config = default_config(task_name, "gpu")
    iterations = max(chunks, budget // config.static.batch_size)
    per_chunk = iterations // chunks
    config = dataclasses.replace(config, static=dataclasses.replace(config.static, num_iterations=iterations))
    ppo = make_ppo(config, task)
    model = task.base_model
    state = jax.jit(ppo.init)(jax.random.PRNGKey(seed), model)
    run = jax.jit(lambda s, k: ppo.run(s, model, k, per_chunk))
    evaluate = jax.jit(lambda s, k: ppo.evaluate(s, model, k, 16))
    t0 = time.perf_counter()
    run = run.lower(state, jax.random.PRNGKey(0)).compile()
    compile_s = time.perf_counter() - t0
    curve, train_s = [], 0.0
    for c in range(chunks):
        t0 = time.perf_counter()
        state, _ = run(state, jax.random.fold_in(jax.random.PRNGKey(seed), c))
        jax.block_until_ready(state)
        train_s += time.perf_counter() - t0
        returns = np.asarray(evaluate(state, jax.random.PRNGKey(1000 + c)))
        curve.append({"env_steps": int(state.env_steps), "return_mean": float(returns.mean()),
                      "return_std": float(returns.std()), "train_s": train_s})
        print(f"{task_name} seed {seed}: {curve[-1]['env_steps']:>10,d} steps  return {returns.mean():8.1f}"
              f"  {int(state.env_steps) / train_s:10,.0f} env-steps/s", flush=True)
    return {"task": task_name, "seed": seed, "compile_s": compile_s, "curve": curve,
            "final_return": curve[-1]["return_mean"], "env_steps": curve[-1]["env_steps"], "train_s": train_s,
            "env_steps_per_s": curve[-1]["env_steps"] / train_s, "batch": config.static.batch_size}


def plot(results: list[dict], out: str) -> None:
    for task in sorted({r["task"] for r in results}):
        fig, ax = plt.subplots(figsize=(6, 4))
        for r in (r for r in results if r["task"] == task):
            steps = [p["env_steps"] for p in r["curve"]]
            ax.plot(steps, [p["return_mean"] for p in r["curve"]], label=f"seed {r['seed']}")
        ax.set(title=f"PPO on {task} at φ0", xlabel="env steps", ylabel="return (16 episodes, deterministic)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"ppo_{task}.png"), dpi=110)
        plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", nargs="+", default=["inverted_pendulum", "hopper"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--budget", type=int, default=20_000_000, help="env steps per run")
    parser.add_argument("--chunks", type=int, default=10)
    parser.add_argument("--profile", default="fast")
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind}", flush=True)
    results = [learn(t, s, args.budget, args.chunks, args.profile) for t in args.tasks for s in args.seeds]
    with open(os.path.join(args.out, "ppo_learning.json"), "w") as f:
        json.dump({"device": jax.devices()[0].device_kind, "results": results}, f, indent=2)
    plot(results, args.out)
    for r in results:
        print(f"{r['task']:18s} seed {r['seed']}  return {r['final_return']:8.1f}  after {r['env_steps']:,d} steps"
              f"  {r['train_s']:6.0f} s  {r['env_steps_per_s']:10,.0f} env-steps/s  compile {r['compile_s']:.0f} s")


if __name__ == "__main__":
    main()
