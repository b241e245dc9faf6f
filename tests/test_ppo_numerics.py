"""PPO's numerics against values computed by hand (plain numpy / Python loops), and config validation."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.ppo import losses
from wr2l_jax.ppo.config import PPOConfig, PPOHyper, PPOStatic
from wr2l_jax.ppo.distributions import Categorical, DiagGaussian
from wr2l_jax.ppo.gae import gae_advantages
from wr2l_jax.ppo.normalization import init_stats, normalize, update_stats
from wr2l_jax.ppo.presets import default_config

GAMMA, LAM = 0.9, 0.8


def _gae_by_definition(rewards, values, next_values, terminated, done):
    """A_t = sum_l (γλ)^l δ_{t+l}, summed until (and including) the step that ends the episode or the rollout."""
    steps, worlds = rewards.shape
    advantages = np.zeros((steps, worlds))
    for b in range(worlds):
        for t in range(steps):
            total, weight = 0.0, 1.0
            for u in range(t, steps):
                bootstrap = 0.0 if terminated[u, b] else GAMMA * next_values[u, b]
                total += weight * (rewards[u, b] + bootstrap - values[u, b])
                if done[u, b]:
                    break
                weight *= GAMMA * LAM
            advantages[t, b] = total
    return advantages


def test_gae_matches_definition_with_termination_and_truncation():
    rng = np.random.default_rng(0)
    steps, worlds = 7, 3
    rewards = rng.normal(size=(steps, worlds))
    values = rng.normal(size=(steps, worlds))
    next_values = rng.normal(size=(steps, worlds))
    terminated = np.zeros((steps, worlds))
    truncated = np.zeros((steps, worlds))
    terminated[2, 0] = 1.0  # world 0 terminates mid-rollout: no bootstrap there
    truncated[4, 1] = 1.0  # world 1 is truncated mid-rollout: bootstraps from its terminal observation
    terminated[6, 2] = 1.0  # world 2 terminates on the last step
    done = np.maximum(terminated, truncated)

    adv, ret = gae_advantages(
        *(jnp.asarray(x, jnp.float32) for x in (rewards, values, next_values, terminated, done)), GAMMA, LAM
    )
    expected = _gae_by_definition(rewards, values, next_values, terminated, done)
    np.testing.assert_allclose(adv, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, expected + values, rtol=1e-5, atol=1e-5)
    # Spot value by hand: world 1's truncated step, δ = r + γ V(s'_terminal) − V(s).
    np.testing.assert_allclose(adv[4, 1], rewards[4, 1] + GAMMA * next_values[4, 1] - values[4, 1], rtol=1e-5)


def test_clipped_surrogate_by_hand():
    log_prob = jnp.log(jnp.array([1.5, 0.5, 1.1, 0.7]))
    old = jnp.zeros(4)
    adv = jnp.array([2.0, -1.0, -3.0, 1.0])
    # ratios 1.5, 0.5, 1.1, 0.7 with ε = 0.2:
    #   A>0, ρ=1.5: min(3.0, 1.2*2=2.4) = 2.4;   A<0, ρ=0.5: min(-0.5, 0.8*-1=-0.8) = -0.8
    #   A<0, ρ=1.1: min(-3.3, -3.3) = -3.3;       A>0, ρ=0.7: min(0.7, 0.8) = 0.7
    expected = -np.mean([2.4, -0.8, -3.3, 0.7])
    np.testing.assert_allclose(losses.clipped_surrogate_loss(log_prob, old, adv, 0.2), expected, rtol=1e-6)
    np.testing.assert_allclose(losses.clip_fraction(log_prob, old, 0.2), 0.75)


def test_value_loss_by_hand():
    values = jnp.array([1.0, 3.0, -1.0])
    old = jnp.array([0.0, 2.9, 0.0])
    returns = jnp.array([0.5, 0.0, 1.0])
    unclipped = 0.5 * np.mean([0.25, 9.0, 4.0])
    np.testing.assert_allclose(losses.value_loss(values, old, returns, 0.2, clip=False), unclipped, rtol=1e-6)
    # clipped values: 0.2, 3.0 (within ±0.2 of 2.9), -0.2; squared errors 0.09, 9.0, 1.44; max with unclipped.
    clipped = 0.5 * np.mean([max(0.25, 0.09), max(9.0, 9.0), max(4.0, 1.44)])
    np.testing.assert_allclose(losses.value_loss(values, old, returns, 0.2, clip=True), clipped, rtol=1e-6)
    values_far = jnp.array([2.0, 2.9, 0.0])  # the first moves 2.0 from old: clipped 0.2 is closer to 0.5
    expected = 0.5 * np.mean([max(2.25, 0.09), max(8.41, 8.41), max(1.0, 1.0)])
    np.testing.assert_allclose(losses.value_loss(values_far, old, returns, 0.2, clip=True), expected, rtol=1e-6)


def test_entropy_kl_and_standardize_by_hand():
    np.testing.assert_allclose(losses.entropy_bonus(jnp.array([0.5, 1.5])), 1.0)
    log_prob, old = jnp.array([0.1, -0.2]), jnp.zeros(2)
    kl = np.mean([math.exp(0.1) - 1 - 0.1, math.exp(-0.2) - 1 + 0.2])
    np.testing.assert_allclose(losses.approx_kl(log_prob, old), kl, rtol=1e-5)
    a = np.array([1.0, 2.0, 3.0, 6.0])
    np.testing.assert_allclose(losses.standardize(jnp.asarray(a)), (a - a.mean()) / a.std(), rtol=1e-5)


def test_gaussian_log_prob_and_entropy_by_hand():
    mean, log_std = np.array([[0.5, -1.0]]), np.array([0.2, -0.3])
    action = np.array([[0.0, 0.3]])
    dist = DiagGaussian(jnp.asarray(mean), jnp.asarray(log_std))
    std = np.exp(log_std)
    log_pdf = -0.5 * ((action - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    np.testing.assert_allclose(dist.log_prob(jnp.asarray(action)), log_pdf.sum(-1), rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), [np.sum(0.5 * np.log(2 * np.pi * np.e * std**2))], rtol=1e-5)


def test_categorical_log_prob_and_entropy_by_hand():
    logits = np.array([[0.0, 1.0, 2.0], [1.0, 1.0, 1.0]])
    p = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    dist = Categorical(jnp.asarray(logits))
    np.testing.assert_allclose(dist.log_prob(jnp.array([2, 0])), np.log([p[0, 2], p[1, 0]]), rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), -(p * np.log(p)).sum(-1), rtol=1e-5)
    np.testing.assert_array_equal(dist.mode(), [2, 0])


def test_running_stats_match_numpy_over_batches():
    rng = np.random.default_rng(1)
    chunks = [rng.normal(loc=3.0, scale=2.0, size=(n, 3)) for n in (5, 17, 40)]
    stats = init_stats(3)
    for chunk in chunks:
        stats = update_stats(stats, jnp.asarray(chunk, jnp.float32))
    everything = np.concatenate(chunks)
    np.testing.assert_allclose(stats.mean, everything.mean(0), rtol=1e-4)
    np.testing.assert_allclose(stats.var, everything.var(0), rtol=1e-3)
    x = jnp.asarray(everything[:2], jnp.float32)
    expected = np.clip((everything[:2] - everything.mean(0)) / everything.std(0), -0.5, 0.5)
    np.testing.assert_allclose(normalize(stats, x, 0.5), expected, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"num_envs": 3, "num_steps": 5, "num_minibatches": 4}, "3 \\* 5 = 15 is not divisible by num_minibatches = 4"),
        ({"num_envs": 0}, "num_envs = 0; allowed: an integer >= 1"),
        ({"activation": "sigmoid"}, "activation = 'sigmoid'; allowed: tanh, relu"),
        ({"actor_hidden": (64, 0)}, "actor_hidden = \\(64, 0\\)"),
    ],
)
def test_static_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PPOStatic(**kwargs)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"gamma": 1.5}, "gamma = 1.5; allowed: in \\[0, 1\\]"),
        ({"learning_rate": -1e-3}, "learning_rate = -0.001; allowed: > 0"),
        ({"clip_eps": 0.0}, "clip_eps = 0.0; allowed: > 0"),
    ],
)
def test_hyper_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PPOConfig(hyper=PPOHyper(**kwargs))


def test_hyper_validation_passes_traced_values():
    def check(lr):
        PPOHyper(learning_rate=lr).validate()
        return lr

    assert jax.jit(check)(-1.0) == -1.0  # only concrete values can be checked; traced ones pass through


@pytest.mark.parametrize(
    "task", ["cartpole", "cartpole_discrete", "inverted_pendulum", "hopper", "walker2d", "halfcheetah"]
)
@pytest.mark.parametrize("scale", ["paper", "gpu"])
def test_presets_exist_and_are_valid(task, scale):
    config = default_config(task, scale)
    assert config.static.batch_size % config.static.num_minibatches == 0
    assert config.static.actor_hidden == (64, 64) and config.static.activation == "tanh"
    if task not in ("cartpole", "cartpole_discrete") and scale == "paper":
        assert 5_000 <= config.static.batch_size <= 10_000  # the paper's transitions per update


def test_unknown_preset_names_the_allowed_ones():
    with pytest.raises(ValueError, match="no PPO preset for task 'ant'; allowed: cartpole"):
        default_config("ant")
    with pytest.raises(ValueError, match="unknown scale 'tpu'; allowed: paper, gpu"):
        default_config("hopper", "tpu")
