"""Every Phase II learner keeps the one contract, and runs and evaluates by the contract's own code."""

import pytest

from wr2l_jax.algorithm_table import ENTRIES, load
from wr2l_jax.learner import Learner
from wr2l_jax.train.config import preset
from wr2l_jax.train.trainer import make_train

# Each distinct learner once: PPO (the algorithms without one of their own train it) and every baseline's.
LEARNERS = ["ppo"] + [name for name in ENTRIES if load(name).learner is not None]


@pytest.mark.parametrize("algo", LEARNERS)
def test_each_learner_is_a_learner_with_run_and_evaluate_written_once(algo):
    learner = make_train(preset("cartpole", "smoke", algo=algo)).learner
    assert isinstance(learner, Learner)
    assert type(learner).run is Learner.run and type(learner).evaluate is Learner.evaluate
