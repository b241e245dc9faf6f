"""Robustness evaluation on cart-pole: batched returns against a Python loop, the systems each source names,
clear errors, and ``wr2l eval`` on smoke run directories."""

from __future__ import annotations

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wr2l_jax.cli import main
from wr2l_jax.envs import make
from wr2l_jax.evaluation import (
    EvalResult,
    Sweep,
    evaluate,
    grid_systems,
    load_run,
    parse_sweep,
    random_systems,
    summarize,
    sweep_systems,
)
from wr2l_jax.train.config import preset
from wr2l_jax.train.run import train_run

TASK = make("cartpole")
EPISODES, MAX_STEPS = 3, 60


def noisy_pd_policy(obs, key):
    """Balances for a while; the noise ends some episodes early and uses the per-step key."""
    x, x_dot, theta, theta_dot = obs
    return jnp.clip(0.5 * x + x_dot + 8.0 * theta + 1.5 * theta_dot, -1, 1)[None] + 1.5 * jax.random.normal(key, (1,))


@pytest.fixture(scope="module")
def stepper():
    return jax.jit(TASK.reset), jax.jit(TASK.step), jax.jit(noisy_pd_policy)


def python_loop(stepper, parameterization, phi, key):
    """Per-episode returns and lengths on one system, stepping the task from Python (keys split as documented)."""
    reset, step, policy = stepper
    model = parameterization.apply(TASK.base_model, jnp.asarray(phi))
    returns, lengths = [], []
    for episode_key in jax.random.split(key, EPISODES):
        reset_key, policy_key = jax.random.split(episode_key)
        state, total, length = reset(model, reset_key), 0.0, 0
        for step_key in jax.random.split(policy_key, MAX_STEPS):
            state = step(model, state, policy(state.obs, step_key))
            total, length = total + float(state.reward), length + 1
            if float(state.done):
                break
        returns.append(total)
        lengths.append(length)
    return np.array(returns), np.array(lengths)


def test_evaluate_equals_a_python_loop_over_systems(stepper):
    systems = sweep_systems(TASK, [Sweep("pole.length", 0.4, 2.0, 3), Sweep("cart.mass", 0.5, 2.0, 2)])
    key = jax.random.PRNGKey(7)
    kwargs = dict(reference=systems.reference, episodes=EPISODES, max_steps=MAX_STEPS)
    result = evaluate(noisy_pd_policy, TASK, systems.parameterization, systems.phis, key, **kwargs)
    assert result.returns.shape == (6, EPISODES) and result.nominal.shape == (EPISODES,)
    loops = [python_loop(stepper, systems.parameterization, phi, key) for phi in systems.phis]
    for i, (returns, lengths) in enumerate(loops):
        np.testing.assert_allclose(result.returns[i], returns)
        np.testing.assert_array_equal(result.lengths[i], lengths)
    nominal, nominal_lengths = python_loop(stepper, systems.parameterization, systems.reference, key)
    np.testing.assert_allclose(result.nominal, nominal)
    np.testing.assert_array_equal(result.nominal_lengths, nominal_lengths)
    assert len(np.unique(result.returns)) > 2  # the dynamics and the noise both matter in this check
    assert nominal_lengths.min() < MAX_STEPS  # some episodes end early, so stopping early is exercised
    # Chunks of 4 (7 rows with φ0, padded to 8 with φ0) give the same numbers as one chunk; each chunk steps
    # all its worlds until its own longest episode ends.
    chunked = evaluate(noisy_pd_policy, TASK, systems.parameterization, systems.phis, key, chunk_size=4, **kwargs)
    np.testing.assert_array_equal(chunked.returns, result.returns)
    rows = [nominal_lengths] + [lengths for _, lengths in loops] + [nominal_lengths]
    assert result.stepped_world_steps == 7 * EPISODES * max(r.max() for r in rows[:7])
    assert chunked.stepped_world_steps == sum(4 * EPISODES * max(r.max() for r in rows[i : i + 4]) for i in (0, 4))
    np.testing.assert_allclose(result.mean, result.returns.mean(1))
    np.testing.assert_allclose(result.std, result.returns.std(1))


def test_summary_by_hand():
    means = np.arange(20, dtype=float)  # systems 0..19; the lowest 10 % are systems 0 and 1
    ones = np.ones((20, 2), int)
    result = EvalResult(
        returns=np.stack([means - 1, means + 1], axis=1),
        nominal=np.array([5.0, 7.0]),
        lengths=ones,
        nominal_lengths=ones[0],
        stepped_world_steps=42,
    )
    summary = summarize(result)
    assert summary == {
        "nominal": 6.0,
        "mean": 9.5,
        "worst": 0.0,
        "cvar10": 0.5,
        "worst_index": 0,
        "num_systems": 20,
        "episodes": 2,
    }


def test_sweeps_make_their_full_grid_in_row_major_order():
    systems = sweep_systems(TASK, [parse_sweep("pole.length=0.5:1.5:3"), parse_sweep("cart.mass=1:2:2")])
    assert systems.parameterization.names == ("pole.length", "cart.mass") and systems.kind == "sweep"
    np.testing.assert_allclose(systems.phis, [[0.5, 1], [0.5, 2], [1, 1], [1, 2], [1.5, 1], [1.5, 2]])
    assert systems.params(3) == {"pole.length": 1.0, "cart.mass": 2.0}


def test_unnamed_parameters_stay_at_the_runs_phi0():
    systems = sweep_systems(TASK, [Sweep("pole.length", 0.3, 3.0, 4)], phi0={"cart.mass": 2.5})
    assert systems.parameterization.names == ("pole.length", "cart.mass") and systems.named == ("pole.length",)
    np.testing.assert_allclose(systems.phis, [[0.3, 2.5], [1.2, 2.5], [2.1, 2.5], [3.0, 2.5]])
    np.testing.assert_allclose(systems.reference, [1.0, 2.5])


def test_grid_names_its_systems_and_fills_the_rest_from_phi0():
    systems = grid_systems(
        TASK, [{"pole.length": 0.7}, {"cart.mass": 3.0}, {"cart.mass": 0.5, "pole.length": 2}], phi0={"cart.mass": 1.5}
    )
    assert systems.parameterization.names == ("pole.length", "cart.mass") and systems.kind == "grid"
    np.testing.assert_allclose(systems.phis, [[0.7, 1.5], [1.0, 3.0], [2.0, 0.5]])


def test_random_systems_are_uniform_around_phi0_and_clipped():
    systems = random_systems(TASK, 400, "high", scale=0.5, seed=3, phi0={"cart.mass": 2.0})
    assert systems.phis.shape == (400, 2) and systems.named == ("pole.length", "cart.mass")
    relative = systems.phis / np.array([1.0, 2.0]) - 1.0
    assert np.all(np.abs(relative) <= 0.5) and np.all(np.abs(relative).max(0) > 0.45)
    np.testing.assert_array_equal(systems.phis, random_systems(TASK, 400, "high", 0.5, 3, {"cart.mass": 2.0}).phis)
    wide = random_systems(TASK, 200, ["pole.length"], scale=3.0, seed=0)
    assert wide.parameterization.names == ("pole.length",)
    assert wide.phis.min() == 0.05 and np.all(wide.phis <= 4.0)  # 1 + 3·U[-1, 1], clipped to the bound 0.05


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: parse_sweep("pole.length=1:2"), r"'pole.length=1:2' is not NAME=LO:HI:N"),
        (lambda: parse_sweep("pole.length=a:2:3"), r"LO and HI must be numbers, got 'a'"),
        (lambda: parse_sweep("pole.length=1:2:x"), r"N must be an integer >= 1, got 'x'"),
        (
            lambda: sweep_systems(TASK, [Sweep("pole.width", 1, 2, 3)]),
            r"unknown parameter 'pole.width' for task 'cartpole' \(did you mean 'pole.length'\?\); "
            r"allowed: pole.length, cart.mass",
        ),
        (lambda: sweep_systems(TASK, [Sweep("pole.length", 2, 1, 3)]), r"LO = 2 > HI = 1; allowed: LO <= HI"),
        (lambda: sweep_systems(TASK, [Sweep("pole.length", 1, 2, 0)]), r"N = 0; allowed: an integer >= 1"),
        (lambda: sweep_systems(TASK, [Sweep("pole.length", 1, 2, 1)]), r"N = 1 with LO = 1 != HI = 2"),
        (
            lambda: sweep_systems(TASK, [Sweep("pole.length", 0.01, 2, 3)]),
            r"pole.length = 0.01 m is outside its physical bounds \[0.05, 10\]",
        ),
        (lambda: sweep_systems(TASK, [Sweep("pole.length", 1, 2, 2)] * 2), r"swept twice"),
        (lambda: grid_systems(TASK, {"pole.length": 1}), r"allowed: a non-empty JSON list"),
        (lambda: grid_systems(TASK, [{"pole.length": "long"}]), r"pole.length = 'long'; allowed: a number"),
        (lambda: grid_systems(TASK, [{"mast.length": 1.0}]), r"unknown parameter 'mast.length'"),
        (lambda: random_systems(TASK, 0, "high", 0.5), r"--random N = 0; allowed: an integer >= 1"),
        (lambda: random_systems(TASK, 5, "high", -1.0), r"--scale = -1.0; allowed: a finite number > 0"),
        (lambda: random_systems(TASK, 5, "3d", 0.5), r"unknown parameter set '3d' for task 'cartpole'; allowed"),
    ],
)
def test_bad_specs_give_clear_errors(build, match):
    with pytest.raises(ValueError, match=match):
        build()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A WR²L and a PPO smoke run on cart-pole (~10 s each)."""
    root = tmp_path_factory.mktemp("eval_runs")
    paths = []
    for algo in ("wr2l", "ppo"):
        path = str(root / algo)
        train_run(preset("cartpole", "smoke", algo=algo, outer_iterations=2, chunk=2), path, progress=False)
        paths.append(path)
    return paths


def test_cli_sweep_writes_json_csv_and_plot(runs, tmp_path):
    out = str(tmp_path / "sweep")
    assert (
        main(["eval", *runs, "--sweep", "pole.length=0.3:3.0:4", "--episodes", "2", "--max-steps", "40", "--out", out])
        == 0
    )
    with open(os.path.join(out, "eval.json")) as f:
        data = json.load(f)
    assert data["env"] == "cartpole" and data["kind"] == "sweep" and data["named"] == ["pole.length"]
    assert [r["label"] for r in data["runs"]] == ["wr2l ε=0.01 seed 0", "ppo seed 0"]
    for run in data["runs"]:
        assert [s["params"] for s in run["systems"]] == [{"pole.length": v} for v in (0.3, 1.2, 2.1, 3.0)]
        assert set(run["systems"][0]) == {"params", "mean", "std", "mean_length"}
        # Cart-pole pays 1 per step, so every episode's length is its return.
        assert all(s["mean_length"] == pytest.approx(s["mean"]) for s in run["systems"])
        assert run["stepped_world_steps"] >= sum(s["mean_length"] for s in run["systems"]) * data["episodes"]
        assert set(run["summary"]) >= {"nominal", "mean", "worst", "cvar10"}
        assert run["summary"]["worst"] == min(s["mean"] for s in run["systems"])
    with open(os.path.join(out, "eval.csv")) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and set(rows[0]) == {"label", "algo", "seed", "pole.length", "mean", "std", "mean_length"}
    assert os.path.getsize(os.path.join(out, "eval.png")) > 0
    # The JSON's numbers are the loaded deterministic policy's returns.
    run = load_run(runs[0])
    systems = sweep_systems(run.task, [Sweep("pole.length", 0.3, 3.0, 4)])
    direct = evaluate(
        run.policy_fn(),
        run.task,
        systems.parameterization,
        systems.phis,
        jax.random.PRNGKey(0),
        episodes=2,
        max_steps=40,
    )
    np.testing.assert_allclose([s["mean"] for s in data["runs"][0]["systems"]], direct.mean, rtol=1e-6)


def test_cli_random_and_grid(runs, tmp_path):
    out = str(tmp_path / "random")
    assert (
        main(
            [
                "eval",
                runs[1],
                "--random",
                "5",
                "--set",
                "high",
                "--scale",
                "0.3",
                "--episodes",
                "1",
                "--max-steps",
                "30",
                "--out",
                out,
            ]
        )
        == 0
    )
    with open(os.path.join(out, "eval.json")) as f:
        data = json.load(f)
    assert data["kind"] == "random" and len(data["runs"][0]["systems"]) == 5
    assert os.path.exists(os.path.join(out, "eval.png"))
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps([{"pole.length": 0.5}, {"cart.mass": 2.0}]))
    out = str(tmp_path / "grid")
    assert main(["eval", runs[1], "--grid", str(grid), "--episodes", "1", "--max-steps", "30", "--out", out]) == 0
    with open(os.path.join(out, "eval.json")) as f:
        systems = json.load(f)["runs"][0]["systems"]
    assert [s["params"] for s in systems] == [
        {"pole.length": 0.5, "cart.mass": 1.0},
        {"pole.length": 1.0, "cart.mass": 2.0},
    ]


@pytest.mark.parametrize(
    "args,match",
    [
        (["--sweep", "pole.width=1:2:3"], "unknown parameter 'pole.width'"),
        (["--sweep", "pole.length=1:2:3", "--random", "3"], "exactly one of --sweep, --grid, --random"),
        (["--scale", "0.2", "--sweep", "pole.length=1:2:3"], "--set and --scale go with --random N"),
        (["--random", "3", "--episodes", "0"], "--episodes = 0; allowed: an integer >= 1"),
    ],
)
def test_cli_errors_name_the_bad_value(runs, args, match, capsys):
    assert main(["eval", runs[1], *args]) == 2
    assert match in capsys.readouterr().err


def test_each_algorithm_labels_its_runs_by_the_setting_that_tells_them_apart():
    from wr2l_jax.evaluation.runs import algo_label

    expected = {
        "wr2l": "wr2l ε=0.01",
        "ppo": "ppo",
        "dr": "dr ±0.5",
        "epopt": "epopt ±0.5 worst 0.1",
        "epopt-traj": "epopt-traj ±0.5 worst 0.1",
        "trpo": "trpo",
        "rarl": "rarl F=1",
        "ddpg": "ddpg",
        "pr-mdp": "pr-mdp α=0.1",
        "nr-mdp": "nr-mdp α=0.1",
    }
    assert {algo: algo_label(preset("cartpole", "smoke", algo=algo)) for algo in expected} == expected
