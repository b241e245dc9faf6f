"""EPOpt's trajectory-level CVaR counts the env steps it uses, and warms up as published by default."""

import dataclasses

import jax
import numpy as np

from wr2l_jax.baselines.config import TrajectoryCVaRConfig
from wr2l_jax.baselines.epopt import (
    PUBLISHED_WARMUP_SHARE,
    make_trajectory_cvar,
    step_counts,
    update_weights,
    warmup_iterations,
    worst_trajectory_weights,
)
from wr2l_jax.envs import make
from wr2l_jax.ppo import default_config
from wr2l_jax.ppo.rollout import Transition
from wr2l_jax.train.config import preset


def _batch(reward, done) -> Transition:
    reward, done = np.asarray(reward, np.float32), np.asarray(done, np.float32)
    zeros = np.zeros_like(reward)
    return Transition(zeros[..., None], zeros[..., None], zeros, zeros, reward, done, done, zeros)


def test_the_used_steps_are_the_first_episodes_and_the_trained_ones_the_worst_of_them():
    # [T = 4, B = 3]: world 0's first episode is 2 steps (return 2), world 1's 4 (return 4), world 2 never ends
    # (4 steps, return 1). The worst ceil(0.5 * 3) = 2 are worlds 2 and 0: 4 + 2 steps.
    batch = _batch(
        [[1, 1, 0.25], [1, 1, 0.25], [9, 1, 0.25], [9, 1, 0.25]], [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0]]
    )
    used, trained = step_counts(batch, worst_trajectory_weights(batch, 0.5))
    assert (int(used), int(trained)) == (2 + 4 + 4, 4 + 2)
    used, trained = step_counts(batch, update_weights(batch, 0.5, np.array(True)))  # warming up: every one
    assert int(used) == int(trained) == 10


def test_the_learner_state_accumulates_the_steps_of_its_rollouts_first_episodes():
    task = make("cartpole")
    ppo = default_config("cartpole")
    static = dataclasses.replace(ppo.static, num_envs=4, num_steps=task.max_steps, num_minibatches=4, update_epochs=1)
    learner = make_trajectory_cvar(TrajectoryCVaRConfig(static, ppo.hyper, fraction=0.25, warmup_iterations=0), task)
    state = learner.init(jax.random.PRNGKey(0), task.base_model)
    total_used = total_trained = 0
    for i in range(2):
        k_collect, k_update = jax.random.split(jax.random.PRNGKey(i + 1))
        state, batch, _ = jax.jit(learner.collect)(state, task.base_model, k_collect)
        done = np.asarray(batch.done) > 0  # [T, B]
        T = done.shape[0]
        lengths = [int(np.argmax(done[:, b])) + 1 if done[:, b].any() else T for b in range(done.shape[1])]
        returns = [float(np.asarray(batch.reward)[:n, b].sum()) for b, n in enumerate(lengths)]
        total_used += sum(lengths)
        total_trained += lengths[int(np.argmin(returns))]  # ceil(0.25 * 4) = 1 trajectory: the lowest return
        state, metrics = jax.jit(learner.update)(state, batch, k_update)
        assert int(metrics["used_steps"]) == sum(lengths)
    assert int(state.used_steps) == total_used < 2 * 4 * T
    assert int(state.update_steps) == total_trained


def test_the_default_warm_up_is_the_published_share_of_the_run():
    ppo = default_config("cartpole")
    static = dataclasses.replace(ppo.static, num_iterations=30)
    assert warmup_iterations(TrajectoryCVaRConfig(static, ppo.hyper)) == round(30 * 100 / 150) == 20
    assert warmup_iterations(TrajectoryCVaRConfig(static, ppo.hyper, warmup_iterations=3)) == 3
    learner = preset("inverted_pendulum", "paper", algo="epopt-traj").learner
    assert learner.warmup_iterations is None
    assert warmup_iterations(learner) == round(PUBLISHED_WARMUP_SHARE * learner.static.num_iterations)
    # A --set override gives the count, parsed as an integer although the default is None.
    changed = preset("cartpole", "paper", algo="epopt-traj").override({"learner.warmup_iterations": "3"})
    assert changed.learner.warmup_iterations == 3
