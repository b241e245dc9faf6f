"""PPO alone at φ0 (the baseline, and WR²L's Phase II): learning curves per task, seeds vmapped in one program.

    python experiments/ppo_learning.py --tasks hopper walker2d --seeds 0 1 2 --budget 20000000 --out DIR
    python experiments/ppo_learning.py --tasks hopper --max-train-s 240    # stop a task after 4 training minutes

For each task the GPU preset (``wr2l_jax.ppo.presets``) trains every seed at once (``vmap`` over keys: one
compile, one program) in chunks of PPO iterations; after each chunk every seed's deterministic policy is
evaluated on 16 whole episodes at φ0. A task stops at its env-step ``--budget`` or once its training wall-clock
would pass ``--max-train-s`` before its next chunk ends, whichever comes first. Writes ``ppo_learning.json`` (rewritten
after every chunk, so a run cut off keeps what it finished) and one ``ppo_<task>.png`` per task.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax import compile_cache
from wr2l_jax.envs import make
from wr2l_jax.ppo import default_config, make_ppo

EVAL_EPISODES = 16


def _programs(ppo, model, per_chunk: int):
    """Compiled ``init [S]``, ``run [S]`` (``per_chunk`` iterations) and ``evaluate [S, episodes]`` over seeds."""
    init = jax.jit(jax.vmap(ppo.init, in_axes=(0, None)))
    run = jax.jit(jax.vmap(lambda s, k: ppo.run(s, model, k, per_chunk)))
    evaluate = jax.jit(jax.vmap(lambda s, k: ppo.evaluate(s, model, k, EVAL_EPISODES)))
    return init, run, evaluate


def learn(
    task_name: str, seeds: list[int], budget: int, chunks: int, profile: str, max_train_s: float | None, on_chunk=None
) -> dict:
    """Train ``seeds`` of PPO at φ0 on ``task_name`` in one vmapped program; returns the curves and timings."""
    task = make(task_name, profile=profile)
    config = default_config(task_name, "gpu")
    iterations = max(chunks, budget // config.static.batch_size)
    per_chunk = iterations // chunks
    config = dataclasses.replace(config, static=dataclasses.replace(config.static, num_iterations=iterations))
    model = task.base_model
    init, run, evaluate = _programs(make_ppo(config, task), model, per_chunk)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    state = init(keys, model)
    t0 = time.perf_counter()
    chunk_keys = jax.vmap(lambda k: jax.random.fold_in(k, 0))(keys)
    run = run.lower(state, chunk_keys).compile()
    compile_s = time.perf_counter() - t0
    result = {
        "task": task_name,
        "seeds": list(seeds),
        "compile_s": compile_s,
        "batch": config.static.batch_size,
        "worlds_per_seed": config.static.num_envs,
        "iterations_per_chunk": per_chunk,
        "budget": budget,
        "curve": [],
        "train_s": 0.0,
        "stopped_by": "budget",
    }
    for c in range(chunks):
        t0 = time.perf_counter()
        state, _ = run(state, jax.vmap(lambda k, c=c: jax.random.fold_in(k, c))(keys))
        jax.block_until_ready(state)
        chunk_s = time.perf_counter() - t0
        result["train_s"] += chunk_s
        eval_keys = jax.vmap(lambda k, c=c: jax.random.fold_in(k, 1000 + c))(keys)
        returns = np.asarray(evaluate(state, eval_keys))  # [S, episodes]
        steps = int(np.asarray(state.env_steps)[0])
        result["curve"].append(
            {
                "env_steps": steps,
                "return_mean": returns.mean(axis=1).tolist(),
                "return_std": returns.std(axis=1).tolist(),
                "train_s": result["train_s"],
            }
        )
        total_sps = steps * len(seeds) / result["train_s"]
        print(
            f"{task_name}: {steps:>11,d} steps/seed  returns {_fmt(returns.mean(axis=1))}"
            f"  {total_sps:11,.0f} env-steps/s (all seeds)",
            flush=True,
        )
        if on_chunk is not None:
            on_chunk(_finish(result, seeds))
        # Stop before a chunk that would end past the limit: the caller's wall-clock budget is set by it.
        if max_train_s is not None and result["train_s"] + chunk_s > max_train_s and c < chunks - 1:
            result["stopped_by"] = f"max_train_s={max_train_s:g}"
            break
    return _finish(result, seeds)


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.1f}" for v in values) + "]"


def _finish(result: dict, seeds: list[int]) -> dict:
    last = result["curve"][-1]
    return {
        **result,
        "final_return": last["return_mean"],
        "env_steps": last["env_steps"],
        "env_steps_per_s": last["env_steps"] * len(seeds) / result["train_s"],
    }


def plot(results: list[dict], out: str) -> None:
    """One ``ppo_<task>.png`` per task: the deterministic return of every seed against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for r in results:
        fig, ax = plt.subplots(figsize=(6, 4))
        steps = [p["env_steps"] for p in r["curve"]]
        for i, seed in enumerate(r["seeds"]):
            ax.plot(steps, [p["return_mean"][i] for p in r["curve"]], marker=".", label=f"seed {seed}")
        ax.set(
            title=f"PPO on {r['task']} at φ0 ({r['train_s']:.0f} s of training)",
            xlabel="env steps per seed",
            ylabel=f"return ({EVAL_EPISODES} episodes, deterministic)",
        )
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"ppo_{r['task']}.png"), dpi=110)
        plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["inverted_pendulum", "hopper"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--budget", type=int, default=20_000_000, help="env steps per seed")
    parser.add_argument("--chunks", type=int, default=10)
    parser.add_argument(
        "--max-train-s",
        type=float,
        default=None,
        help="stop a task before a chunk that would take its training past this many seconds",
    )
    parser.add_argument("--profile", default="fast")
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    parser.add_argument(
        "--plot", metavar="JSON", default=None, help="only draw the plots of an existing ppo_learning.json into --out"
    )
    args = parser.parse_args()
    if args.plot:
        with open(args.plot) as f:
            plot(json.load(f)["results"], args.out)
        return
    if args.chunks < 1 or args.budget < 1:
        raise SystemExit(f"--chunks = {args.chunks}, --budget = {args.budget}; allowed: integers >= 1")
    compile_cache.enable()
    os.makedirs(args.out, exist_ok=True)
    device = jax.devices()[0].device_kind
    print(f"device: {device}", flush=True)
    done: list[dict] = []

    def save(partial: dict | None = None) -> None:
        results = done + ([partial] if partial else [])
        with open(os.path.join(args.out, "ppo_learning.json"), "w") as f:
            json.dump({"device": device, "jax": jax.__version__, "results": results}, f, indent=2)

    for t in args.tasks:
        done.append(learn(t, args.seeds, args.budget, args.chunks, args.profile, args.max_train_s, on_chunk=save))
        save()
    try:
        plot(done, args.out)
    except ImportError as err:  # a machine without matplotlib still returns the numbers
        print(f"plots skipped ({err}); draw them with --plot ppo_learning.json", flush=True)
    for r in done:
        print(
            f"{r['task']:18s} seeds {r['seeds']}  returns {_fmt(r['final_return'])}  after "
            f"{r['env_steps']:,d} steps/seed  {r['train_s']:6.0f} s  {r['env_steps_per_s']:10,.0f} env-steps/s "
            f"(all seeds)  compile {r['compile_s']:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
