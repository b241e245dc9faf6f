"""Each baseline learns the continuous cart-pole (pure JAX, fast) with its preset (:mod:`wr2l_jax.baselines.presets`
records the seed sweeps behind the budgets and thresholds).

A run is split into chunks of one compiled ``run``, with the greedy policy (the adversaries off) evaluated on 16
episodes after every chunk. These learners' greedy returns on this task still swing late in training (the sweeps
saw seeds at 500 fall back to ~150 a chunk later), so the claim is that every seed reaches the threshold within
the preset's budget: a seed stops at the first checkpoint that clears it.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from wr2l_jax import algorithm_table
from wr2l_jax.algorithm_table import ENTRIES
from wr2l_jax.envs import make

pytestmark = pytest.mark.slow  # learning tests: `make test` runs them, `make test-fast` does not

# Every algorithm with a learner of its own that trains at φ0; EPOpt's trajectory CVaR learns under random systems
# (tests/test_baselines_epopt.py).
LEARNERS = [name for name in ENTRIES if algorithm_table.load(name).learner is not None and name != "epopt-traj"]
CHUNKS = 10
THRESHOLD = 450.0  # of the cart-pole's 500


@pytest.mark.parametrize("algo", LEARNERS)
def test_baseline_reaches_the_threshold_on_the_cartpole(algo):
    task = make("cartpole")
    model = task.base_model
    algorithm = algorithm_table.load(algo)
    config = algorithm.default("cartpole")
    learner = algorithm.learner(config, task)
    run = jax.jit(lambda state, key: learner.run(state, model, key, config.static.num_iterations // CHUNKS))
    evaluate = jax.jit(lambda state, key: learner.evaluate(state, model, key, num_episodes=16).mean())
    for seed in range(2):
        k_init, k_run, k_eval = jax.random.split(jax.random.key(seed), 3)
        state, returns = learner.init(k_init, model), []
        for chunk in range(CHUNKS):
            state, _ = run(state, jax.random.fold_in(k_run, chunk))
            returns.append(float(evaluate(state, jax.random.fold_in(k_eval, chunk))))
            if returns[-1] >= THRESHOLD:
                break
        print(algo, seed, int(state.env_steps), np.round(returns, 1).tolist())
        assert returns[-1] >= THRESHOLD, (algo, seed, returns)
