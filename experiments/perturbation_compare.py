"""Phase I with the return gradient's samples in normalised units (``isotropic``) or in the ball's own metric
(``ball``), on trained policies: which finds the lower worst-case return inside the same ball?

    python experiments/perturbation_compare.py runs/inverted_pendulum-1d-wr2l-eps0.4-paper-seed0 ... --out DIR
    python experiments/perturbation_compare.py runs/inverted_pendulum-1d-ppo-paper-seed0 --epsilon 1.5 --out DIR
    python experiments/perturbation_compare.py runs/cartpole-1d-ppo-paper-seed0 --params 2d --epsilon 0.12 --out DIR

For every run directory (its trained policy, its ball and ε), Phase I starts at φ0 with each setting and each of
``--repeats`` keys, with the run's own Phase I sizes and ``--iterations`` iterations; the worst case found is then
scored by ``--episodes`` fresh episodes (keys no Phase I saw) and its W measured on the run's bucket. Writes
``perturbation_compare.json`` and a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax import compile_cache
from wr2l_jax.episodes import return_objective
from wr2l_jax.evaluation.runs import load_run
from wr2l_jax.train.run import restore_checkpoint
from wr2l_jax.train.trainer import make_train

SETTINGS = (("isotropic", 0.05), ("ball", 0.1), ("ball", 0.3))


def compare_run(
    path: str, iterations: int, repeats: int, episodes: int, epsilon: float | None = None, params: str | None = None
) -> list[dict]:
    """The rows of one run: its policy against Phase I of each setting, in the run's ball (``epsilon`` replacing
    its ε; a run without a ball, e.g. PPO's, gets the ball WR²L would build from its config, over the parameter
    set ``params`` if given)."""
    run = load_run(path)
    # The policy, bucket and ball do not depend on the setting: restored (or built) once for all of them.
    trained = make_train(run.config)
    state = restore_checkpoint(path, jax.eval_shape(trained.init, jax.random.PRNGKey(0)))
    config = run.config
    if trained.algorithm.uses_ball and params is not None:
        raise ValueError(
            f"--params {params}: {path} was trained in its own ball over {config.params!r}; allowed: --params only "
            "with runs trained without a ball (ppo, dr, epopt, ...)"
        )
    if not trained.algorithm.uses_ball:
        config = dataclasses.replace(run.config, algo="wr2l", params=params or run.config.params)
        k_ball = trained.init_keys(jax.random.PRNGKey(run.config.seed))[0]
        ball, bucket, _ = jax.jit(make_train(config).initial_ball)(k_ball)
        state = state.replace(ball=ball, bucket=bucket)
    if epsilon is not None:
        state = state.replace(epsilon=jnp.asarray(epsilon, jnp.float32))
    state = state.replace(x=jnp.zeros_like(state.ball.center))
    rows = []
    for perturbation, sigma in SETTINGS:
        wr2l = dataclasses.replace(config.wr2l, perturbation=perturbation, sigma=sigma, adversary_iterations=iterations)
        trainer = make_train(dataclasses.replace(config, wr2l=wr2l))
        score = return_objective(
            trainer.task,
            trainer.parameterization,
            trainer.coords,
            trainer.learner.act_fn(state.learner, False),
            num_episodes=episodes,
            max_steps=wr2l.episode_steps,
        )

        @jax.jit
        def one(key, state=state, trainer=trainer, score=score):
            adversary = trainer.phase_one(state, key)  # W measured at its result: adversary.measured
            return adversary.x, score(adversary.x, jax.random.fold_in(key, 10_000)), adversary.measured

        xs, returns, measured = jax.vmap(one)(jax.random.split(jax.random.PRNGKey(1), repeats))
        phi = np.asarray(jax.vmap(trainer.coords.to_physical)(xs))  # [repeats, d]
        rows.append(
            {
                "run": os.path.basename(path),
                "epsilon": float(state.epsilon),
                "perturbation": perturbation,
                "sigma": sigma,
                "return_mean": float(np.mean(returns)),
                "return_std": float(np.std(returns)),
                "parameters": list(trainer.parameterization.names),
                "return_min": float(np.min(returns)),
                "phi_mean": np.mean(phi, axis=0).tolist(),
                "phi_std": np.std(phi, axis=0).tolist(),
                "w_measured_mean": float(np.mean(measured)),
                "repeats": repeats,
                "iterations": iterations,
                "episodes": episodes,
            }
        )
        r = rows[-1]
        print(
            f"{r['run']:48s} {perturbation:9s} σ={sigma:<5g} J(worst) {r['return_mean']:8.1f} ± "
            f"{r['return_std']:6.1f}  φ {_phi(r)}  W {r['w_measured_mean']:.3g}",
            flush=True,
        )
    return rows


def _phi(row: dict) -> str:
    """``name mean ± std`` of every parameter of the worst cases found."""
    parts = zip(row["parameters"], row["phi_mean"], row["phi_std"], strict=True)
    return ", ".join(f"{name} {m:.3f} ± {sd:.3f}" for name, m, sd in parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--epsilon", type=float, default=None, help="the ball's ε instead of each run's own")
    parser.add_argument(
        "--params", default=None, help="for runs trained without a ball: the parameter set of the ball (1d, 2d, ...)"
    )
    parser.add_argument("--out", default=".")
    args = parser.parse_args()
    compile_cache.enable()
    rows = [
        row
        for path in args.runs
        for row in compare_run(path, args.iterations, args.repeats, args.episodes, args.epsilon, args.params)
    ]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "perturbation_compare.json"), "w") as f:
        json.dump(rows, f, indent=2)
    lines = [
        "| run | ε | samples | σ | J at the worst case found (mean ± std; lowest) | φ found | measured W |",
        "|---|---:|---|---:|---|---|---:|",
    ]
    lines += [
        f"| {r['run']} | {r['epsilon']:g} | {r['perturbation']} | {r['sigma']:g} | {r['return_mean']:.1f} ± "
        f"{r['return_std']:.1f}; {r['return_min']:.1f} | {_phi(r)} | {r['w_measured_mean']:.3g} |"
        for r in rows
    ]
    with open(os.path.join(args.out, "perturbation_compare.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
