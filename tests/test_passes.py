"""The trainer's Phase I simulator (one loop, one step) against the vmapped J and the paired W it replaces."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.adversary import Pass, evaluation_width, phase_one, survey_rides_the_line_search
from wr2l_jax.episodes import play_episodes
from wr2l_jax.train.algorithms import wr2l_survey
from wr2l_jax.train.config import preset
from wr2l_jax.train.trainer import make_train


def _trainer(env: str, **wr2l):
    config = preset(env, "smoke")
    return make_train(dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, **wr2l)))


@pytest.fixture(scope="module", params=["cartpole", "inverted_pendulum"])
def fresh(request):
    """A trainer and its initial state (the fresh policy's mode and samples differ)."""
    trainer = _trainer(request.param, starts=2)
    return trainer, jax.jit(trainer.init)(jax.random.PRNGKey(0))


def _pass_inputs(trainer, state, seed: int, every: int):
    """``(points [width, d], keys [width], modes [width], d)`` of one pass: points uniform within ±0.3 of φ0, every
    ``every``-th point played by the policy's mode."""
    adversary = trainer.config.wr2l.adversary(state.epsilon)
    width = evaluation_width(adversary.grad_samples, adversary.num_step_sizes)
    d = state.x.shape[0]
    k_points, k_keys = jax.random.split(jax.random.PRNGKey(seed))
    points = jax.random.uniform(k_points, (width, d), minval=-0.3, maxval=0.3)
    return points, jax.random.split(k_keys, width), jnp.arange(width) % every == 0, d


def test_a_pass_returns_what_the_vmapped_objective_and_the_paired_w_return(fresh):
    trainer, state = fresh
    points, keys, modes, d = _pass_inputs(trainer, state, seed=1, every=2)
    at = jnp.full((d,), 0.2)

    # One compiled pass for both kinds (``measure`` traced), and each truth in a program of its own: the pendulum's
    # step compiles once per program.
    simulate = jax.jit(
        lambda state, measure: trainer.phase_one_simulator(state)(Pass(points, keys, modes, measure, at))
    )
    played, measured = simulate(state, jnp.asarray(False)), simulate(state, jnp.asarray(True))
    values, w = played.values, measured.wasserstein
    truth_j = jax.jit(lambda s: jax.vmap(trainer.objective(s.learner))(points, keys, modes))(state)
    truth_w = jax.jit(lambda s: trainer.wasserstein(s.bucket)(at))(state)
    np.testing.assert_allclose(values, truth_j, rtol=1e-5, atol=1e-4)
    assert len(set(np.round(np.asarray(truth_j), 3))) > 1  # the points are told apart
    assert float(truth_w) > 0.0
    np.testing.assert_allclose(w, truth_w, rtol=1e-5)


def test_a_j_pass_stops_when_its_longest_episode_ends():
    """The steps a J pass reports are its longest episode's, each episode's length taken from
    :func:`~wr2l_jax.episodes.play_episodes` at the same point and key; under a cap of 200 steps the fresh
    cart-pole policy's episodes all end before it, so the pass stops early (its returns are those of the capped
    episodes: the test above)."""
    trainer = _trainer("cartpole", episode_steps=200)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    cfg = trainer.config.wr2l
    points, keys, modes, d = _pass_inputs(trainer, state, seed=4, every=3)
    at = jnp.zeros((d,))
    result = jax.jit(lambda s: trainer.phase_one_simulator(s)(Pass(points, keys, modes, jnp.asarray(False), at)))(state)

    def lengths(s):
        def one(x, key, mode):
            policy = trainer.learner.act_fn(s.learner, mode)
            model = trainer.model_at(x)
            return play_episodes(
                trainer.task, model, policy, key, num_episodes=cfg.episodes, max_steps=cfg.episode_steps
            ).lengths

        return jax.vmap(one)(points, keys, modes)

    longest = int(jnp.max(jax.jit(lengths)(state)))
    assert int(result.steps) == longest < cfg.episode_steps


@pytest.mark.parametrize(
    "wr2l",
    [{"starts": 2}, {"grad_samples": 8}],
    ids=["survey-before-the-starts", "survey-riding-the-first-line-search"],
)
def test_phase_one_through_the_simulator_is_phase_one_through_j_and_w(wr2l):
    """The task enters the search only through its passes (the test above, on both tasks): the whole Phase I is
    compared on the cart-pole, whose programs compile in seconds; the survey's returns (the return at φ0 and the
    probe set) against the vmapped objective at its points, and the steps of the pass it ran in (the return at φ0's,
    ``first_lane_steps``) against its episodes' lengths. With 8 gradient samples a pass has 9 lanes, the line
    search 3 of them: the survey's 4 ride its first pass."""
    trainer = _trainer("cartpole", **wr2l)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    cfg = trainer.config.wr2l
    survey = wr2l_survey(trainer.context, state)
    assert survey_rides_the_line_search(survey.points.shape[0], cfg) == ("grad_samples" in wr2l)
    key = jax.random.PRNGKey(3)

    def closures(state):
        adversary = cfg.adversary(state.epsilon)
        objective, wasserstein = trainer.objective(state.learner), trainer.wasserstein(state.bucket)
        return phase_one(objective, state.ball, state.x, key, adversary, wasserstein, True, survey)

    found = jax.jit(lambda s: trainer.phase_one(s, key, survey))(state)
    truth = jax.jit(closures)(state)
    assert int(found.iteration) == int(truth.iteration) >= 1
    assert int(found.evaluations) == int(truth.evaluations)
    for name in ("x", "objective", "measured", "survey", "grad_norm", "step_size"):
        np.testing.assert_allclose(getattr(found, name), getattr(truth, name), rtol=1e-5, atol=1e-5, err_msg=name)
    assert np.isfinite(float(found.measured))

    def brute(s):
        policy = lambda mode: trainer.learner.act_fn(s.learner, mode)  # noqa: E731

        def one(x, k, mode):
            played = play_episodes(
                trainer.task,
                trainer.model_at(x),
                policy(mode),
                k,
                num_episodes=cfg.episodes,
                max_steps=cfg.episode_steps,
            )
            return jnp.mean(played.returns), jnp.max(played.lengths)

        return jax.vmap(one)(survey.points, survey.keys, survey.deterministic)

    returns, lengths = jax.jit(brute)(state)
    np.testing.assert_allclose(found.survey, returns, rtol=1e-5, atol=1e-4)
    assert int(jnp.max(lengths)) <= int(found.first_lane_steps) <= cfg.episode_steps
