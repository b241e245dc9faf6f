"""Run by ``tests/test_sharding.py`` as ``python sharded_equivalence.py OUT_DIR`` in a fresh interpreter whose
``XLA_FLAGS`` give it 4 CPU devices (the flag is read when jax is first imported, hence a separate process).

Computes the same cart-pole smoke training (two ``train_chunk`` calls) and evaluation once without a mesh (device 0
alone) and once split over the 4 devices, and writes ``OUT_DIR/{single,sharded}.npz`` (leaves by path) plus
``OUT_DIR/report.json`` (layouts, partitioned shapes, error messages) for the test to compare.
"""

from __future__ import annotations

import json
import os
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax import sharding
from wr2l_jax.cli import main
from wr2l_jax.estimators import smoothed_value_and_gradient
from wr2l_jax.evaluation import Evaluator, Sweep, sweep_systems
from wr2l_jax.train.config import preset
from wr2l_jax.train.trainer import make_train

CONFIG = preset("cartpole", "smoke", outer_iterations=4, chunk=2)
EPISODES, MAX_STEPS = 3, 60


def layout(x: jax.Array) -> dict:
    return {"devices": len(x.sharding.device_set), "replicated": bool(x.sharding.is_fully_replicated)}


def run(mesh) -> tuple[dict[str, np.ndarray], dict]:
    """Two chunks of training, then the trained policy on 6 pole lengths (7 rows with φ0: padded on 4 devices),
    sampling its actions so that the returns differ between systems and episodes."""
    trainer = make_train(CONFIG, mesh)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(trainer.train_chunk)
    metrics = []
    for _ in range(2):
        state, chunk_metrics = chunk(state)
        metrics.append(chunk_metrics)
    systems = sweep_systems(trainer.task, [Sweep("pole.length", 0.2, 3.0, 6)])
    sampled = lambda ppo_state, obs, key: trainer.learner.act_fn(ppo_state, deterministic=False)(obs, key)  # noqa: E731
    evaluator = Evaluator(trainer.task, systems.parameterization, sampled, EPISODES, MAX_STEPS, mesh)
    result = evaluator(state.learner, systems.phis, systems.reference, jax.random.PRNGKey(1))
    leaves = {
        jax.tree_util.keystr(p): np.asarray(v)
        for p, v in jax.tree_util.tree_leaves_with_path({"state": state, "metrics": metrics})
        if np.size(v)
    }
    leaves |= {"eval.returns": result.returns, "eval.nominal": result.nominal, "eval.lengths": result.lengths}
    layouts = {
        "worlds": layout(state.learner.rollout.env.obs),
        "params": layout(jax.tree.leaves(state.learner.params)[0]),
        "x": layout(state.x),
    }
    if mesh is not None:
        with sharding.use_mesh(mesh):
            phis = sharding.shard_batch(jnp.asarray(np.repeat(systems.phis[:1], 4, axis=0)))
        layouts["eval_systems"] = layout(phis)
        layouts["eval_chunk"] = layout(evaluator._chunk(state.learner, phis, jax.random.PRNGKey(1)).returns)
    return leaves, layouts


def perturbation_shapes(mesh) -> list[str]:
    """Shapes of the ``sin`` inside ``f`` in the compiled gradient estimate: 6 samples + the baseline = 7 points
    of dimension 3, which XLA pads to 8 and runs as ``[2, 3]`` per device."""
    f = lambda x: jnp.sum(jnp.sin(x) ** 2)  # noqa: E731
    estimate = lambda x: smoothed_value_and_gradient(f, x, jax.random.PRNGKey(0), sigma=0.1, num_samples=6)  # noqa: E731
    with sharding.use_mesh(mesh):
        hlo = jax.jit(estimate).lower(jnp.ones(3)).compile().as_text()
    return sorted(set(re.findall(r"(f32\[[\d,]*\])\{[\d,]*\} sine", hlo)))


def errors(out: str) -> dict[str, str]:
    """The messages of the configurations that cannot be split (raised before anything compiles)."""
    task = make_train(CONFIG).task
    systems = sweep_systems(task, [Sweep("pole.length", 0.6, 1.4, 6)])
    evaluator = Evaluator(
        task, systems.parameterization, lambda params, obs, key: jnp.zeros(1), 1, 1, sharding.make_mesh(4)
    )
    messages = {}
    for name, call in {
        "too_many_devices": lambda: sharding.make_mesh(5),
        "worlds_indivisible": lambda: make_train(CONFIG, sharding.make_mesh(3)),
        "chunk_indivisible": lambda: evaluator(
            (), systems.phis, systems.reference, jax.random.PRNGKey(0), chunk_size=3
        ),
    }.items():
        try:
            call()
            messages[name] = ""
        except ValueError as err:
            messages[name] = str(err)
    messages["cli_rc"] = main(
        ["train", "--env", "cartpole", "--preset", "smoke", "--devices", "5", "--out", os.path.join(out, "cli")]
    )
    return messages


if __name__ == "__main__":
    out = sys.argv[1]
    mesh = sharding.make_mesh()
    single, _ = run(None)
    sharded, layouts = run(mesh)
    np.savez(os.path.join(out, "single.npz"), **single)
    np.savez(os.path.join(out, "sharded.npz"), **sharded)
    report = {
        "devices": len(jax.devices()),
        "layouts": layouts,
        "perturbation_shapes": perturbation_shapes(mesh),
        "errors": errors(out),
    }
    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump(report, f, indent=2)
