"""A trained policy leaves the project: the numpy policy equals the JAX one, runs without JAX, and in Gymnasium's own
environments (the oracle) under the same φ it gets the returns and the dynamics MJX gives."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax import export
from wr2l_jax.cli import main
from wr2l_jax.envs import make
from wr2l_jax.evaluation import load_run
from wr2l_jax.export import NumpyPolicy
from wr2l_jax.gym_twin import make_env, model_with
from wr2l_jax.ppo import PPOConfig, PPOStatic, make_ppo
from wr2l_jax.ppo.normalization import RunningStats
from wr2l_jax.ppo.numpy_export import numpy_policy
from wr2l_jax.ppo.presets import default_config
from wr2l_jax.train.config import preset
from wr2l_jax.train.run import train_run
from wr2l_jax.transfer import gym_episodes, mjx_episodes

# 20 PPO iterations (20k steps): returns of ~180-215 of 500 that vary from episode to episode (std 9-14 over 30),
# so the comparison of the two simulators' returns has noise to be judged against. After 40, a policy may balance
# every episode to the limit, as it did where XLA ordered its sums differently (docs/benchmarks.md).
CARTPOLE = preset(
    "cartpole", "smoke", algo="ppo", outer_iterations=1, ppo_iterations=20, chunk=1, ppo=default_config("cartpole")
)
EPISODES = 30


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("runs") / "cartpole-ppo")
    train_run(CARTPOLE, out, progress=False)
    return load_run(out)


@pytest.fixture(scope="module")
def exported(run, tmp_path_factory):
    path = str(tmp_path_factory.mktemp("export") / "policy.npz")
    assert main(["export", run.path, "--out", path]) == 0
    return path


def _random_obs(n: int, size: int, seed: int = 0) -> np.ndarray:
    """Observations spread wide enough that normalisation and the action box both clip some of them."""
    return (np.random.default_rng(seed).normal(size=(n, size)) * 3).astype(np.float32)


def test_exported_policy_acts_as_the_jax_policy(run, exported):
    policy = NumpyPolicy.load(exported)
    obs = _random_obs(256, run.task.obs_size)
    expected = np.asarray(run.policy_fn()(jnp.asarray(obs), jax.random.PRNGKey(0)))
    np.testing.assert_allclose(policy(obs), expected, rtol=1e-5, atol=1e-6)
    assert np.any(np.abs(expected) == 1.0) and np.any(np.abs(expected) < 1.0)  # clipped and unclipped actions
    np.testing.assert_allclose(policy.value(obs), run.learner.value_fn(run.state)(obs), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(policy(obs[0]), expected[0], rtol=1e-5, atol=1e-6)  # one observation
    meta = policy.meta
    assert meta["task"] == "cartpole" and meta["gym_id"] == "CartPole-v1" and meta["algo"] == "ppo"
    assert meta["phi0"] == {} and meta["profile"] is None and meta["run"] == os.path.abspath(run.path)
    with np.load(exported) as f:
        about = json.loads(str(f["metadata"]))
    assert about["policy"]["actor_layers"] == [4, 64, 64, 1] and about["policy"]["activation"] == "tanh"
    assert about["policy"]["obs_eps"] == 1e-8 and about["policy"]["obs_clip"] == 10.0


@pytest.mark.parametrize(
    "name,activation", [("cartpole", "relu"), ("cartpole", "elu"), ("cartpole", "swish"), ("cartpole_discrete", "tanh")]
)
def test_every_activation_and_the_categorical_actor(name, activation, tmp_path):
    task = make(name)
    ppo = make_ppo(PPOConfig(PPOStatic(activation=activation, init_log_std=-0.5)), task)
    state = ppo.init(jax.random.PRNGKey(1), task.base_model)
    rng = np.random.default_rng(2)
    stats = RunningStats(
        mean=rng.normal(size=4).astype(np.float32), var=rng.uniform(0.5, 2, 4).astype(np.float32), count=np.float32(10)
    )
    state = state.replace(obs_stats=stats)
    path = str(tmp_path / "p.npz")
    numpy_policy(ppo, state).save(path)
    policy = NumpyPolicy.load(path)
    obs = _random_obs(64, 4, seed=3)
    expected = np.asarray(ppo.act_fn(state, deterministic=True)(jnp.asarray(obs), jax.random.PRNGKey(0)))
    if task.discrete_actions:
        np.testing.assert_array_equal(policy(obs), expected)
        assert len(np.unique(expected)) == 2
    else:
        np.testing.assert_allclose(policy(obs), expected, rtol=1e-5, atol=1e-6)
        sampled = policy.act(obs, np.random.default_rng(4))
        assert sampled.shape == expected.shape and np.all(np.abs(sampled) <= 1.0)
        assert not np.allclose(sampled, expected)


def test_the_numpy_policy_runs_without_jax(run, exported):
    """In a process where importing jax (or flax, mujoco, gymnasium) fails: the module, and the file on its own."""
    code = f"""
import importlib.util, sys
for blocked in ("jax", "jaxlib", "flax", "mujoco", "gymnasium"):
    sys.modules[blocked] = None  # importing any of them now raises ImportError
import numpy as np
from wr2l_jax.export import NumpyPolicy
spec = importlib.util.spec_from_file_location("standalone", {export.__file__!r})
standalone = sys.modules["standalone"] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(standalone)
obs = np.load(sys.argv[2])
for cls in (NumpyPolicy, standalone.NumpyPolicy):
    np.save(sys.argv[3] + cls.__module__ + ".npy", cls.load(sys.argv[1])(obs))
"""
    tmp = os.path.dirname(exported)
    obs = _random_obs(32, 4, seed=5)
    np.save(os.path.join(tmp, "obs.npy"), obs)
    prefix = os.path.join(tmp, "actions-")
    subprocess.run([sys.executable, "-c", code, exported, os.path.join(tmp, "obs.npy"), prefix], check=True)
    expected = NumpyPolicy.load(exported)(obs)
    for module in ("wr2l_jax.export", "standalone"):
        np.testing.assert_array_equal(np.load(f"{prefix}{module}.npy"), expected)


@pytest.mark.parametrize("phi", [{}, {"pole.length": 0.5, "cart.mass": 2.0}])
def test_gymnasium_returns_equal_the_jax_returns(run, exported, phi):
    """CartPole-v1 under the same φ: the mean returns agree within 3 standard errors of the episode noise."""
    policy, model = NumpyPolicy.load(exported), model_with(run.task, phi)
    jax_episodes = mjx_episodes(run.task, run.policy_fn(), model, EPISODES, seed=0)
    gym = gym_episodes(run.task, policy, model, EPISODES, seed=0)
    assert gym.returns.std() > 0 and jax_episodes.returns.std() > 0  # noise to be judged against
    np.testing.assert_array_equal(gym.returns, gym.lengths)  # 1 per step, the terminating one included
    error = np.sqrt((gym.returns.var(ddof=1) + jax_episodes.returns.var(ddof=1)) / EPISODES)
    assert abs(gym.returns.mean() - jax_episodes.returns.mean()) <= 3 * error, (gym.returns, jax_episodes.returns)


def _gym_step(env, start: np.ndarray, action) -> np.ndarray:
    """Gymnasium's observation after one step from ``start``: the cart-pole's 4 numbers, or MuJoCo's qpos, qvel."""
    env.reset(seed=0)
    inner = env.unwrapped
    if hasattr(inner, "set_state"):
        inner.set_state(start[: inner.model.nq], start[inner.model.nq :])
    else:
        inner.state = start
    return np.asarray(env.step(action)[0], np.float64)


def _task_step(task, model, start: np.ndarray, action) -> np.ndarray:
    """Our task's state vector after one step from ``start`` (one compile: the reset to ``start`` inside)."""

    def step(model, start, action):
        if hasattr(task, "reset_to"):
            state = task.reset_to(model, start[: model.nq], start[model.nq :])
        else:
            state = task.reset(model, jax.random.PRNGKey(0))
            state = state.replace(physics=state.physics.replace(state=start))
        return task.state_vector(task.step(model, state, action))

    return np.asarray(jax.jit(step)(model, jnp.asarray(start, jnp.float32), jnp.asarray(action)), np.float64)


@pytest.mark.parametrize(
    "name,phi",
    [
        ("cartpole", {"pole.length": 2.0, "cart.mass": 0.5}),
        ("cartpole_discrete", {"pole.length": 0.3}),
        ("inverted_pendulum", {"pole.length": 1.5, "hinge.damping": 3.0}),
    ],
)
def test_phi_changes_gymnasium_as_it_changes_the_task(name, phi):
    """The same first-step successor in Gymnasium and in our task under φ; in Gymnasium φ moves it measurably."""
    task = make(name)
    action = np.int32(1) if task.discrete_actions else np.array([0.7], np.float32)
    # Off the upright and moving, so that the pole's length, its mass and the damping all enter the first step.
    start = np.array([0.05, 0.1, -0.1, 0.3]) if name.startswith("cartpole") else np.array([0.05, -0.1, 0.1, 0.3])
    model = model_with(task, phi)
    ours = _task_step(task, model, start, action)
    gym = _gym_step(make_env(task, model), start, action)
    np.testing.assert_allclose(gym, ours, rtol=1e-5, atol=1e-5)
    reference = _gym_step(make_env(task, task.base_model), start, action)
    assert np.max(np.abs(gym - reference)) > 1e-3


def test_play_prints_both_simulators_and_rejects_bad_input(run, capsys):
    assert main(["play", run.path, "--gym", "--episodes", "3", "--phi", "pole.length=1.5"]) == 0
    out = capsys.readouterr().out
    assert "pole.length=1.5" in out and "CartPole-v1" in out and "JAX" in out and "mean return" in out
    for argv, message in (
        (["--phi", "pole.length"], "NAME=V"),
        (["--phi", "pole.length=long"], "NAME=V"),
        (["--phi", "pole.lenght=1.0"], "pole.lenght"),
        (["--phi", "pole.length=99"], "outside its physical bounds"),
        (["--episodes", "0"], "--episodes = 0"),
        (["--video", "x.mp4"], "--video"),
    ):
        assert main(["play", run.path, *argv]) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert main(["export", os.path.dirname(run.path)]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_video_records_or_says_what_is_missing(run, tmp_path, capsys):
    """With a rendering backend and an mp4 writer the file is written; without, a clear error and the returns
    printed before it are not lost."""
    path = tmp_path / "episode.mp4"
    code = main(["play", run.path, "--gym", "--episodes", "2", "--video", str(path)])
    out, err = capsys.readouterr()
    assert "CartPole-v1" in out and "mean return" in out
    if code == 0:
        assert path.stat().st_size > 0 and "wrote" in out
    else:
        assert code == 4 and "no video" in err and ("MUJOCO_GL" in err or "imageio" in err), err
