"""Every baseline of the paper through the same trainer, host loop and evaluation: ``wr2l train --algo X`` on the
cart-pole smoke preset writes a complete run directory, and ``wr2l_jax.evaluation`` scores its policy."""

import json
import os

import jax
import numpy as np
import pytest

from wr2l_jax import algorithm_table
from wr2l_jax.algorithm_table import ENTRIES
from wr2l_jax.cli import main
from wr2l_jax.evaluation import load_run, sweep_systems
from wr2l_jax.evaluation.runs import evaluate_runs
from wr2l_jax.evaluation.systems import Sweep
from wr2l_jax.train.config import preset

# Every baseline with a Phase II learner of its own.
ALGOS = [name for name in ENTRIES if algorithm_table.load(name).learner is not None]
FILES = ("config.json", "metrics.jsonl", "summary.json", "curves.png", "phi.png", "tb", "checkpoints")


@pytest.fixture(scope="module")
def ppo_summary(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ppo") / "run")
    assert (
        main(["--no-compile-cache", "train", "--env", "cartpole", "--algo", "ppo", "--preset", "smoke", "--out", out])
        == 0
    )
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


@pytest.mark.parametrize("algo", ALGOS)
def test_train_writes_a_complete_run_directory_and_the_policy_evaluates(algo, tmp_path, ppo_summary):
    out = str(tmp_path / algo)
    extra = {
        "pr-mdp": ["--alpha", "0.2"],
        "nr-mdp": ["--alpha", "0.2"],
        "rarl": ["--adv-force", "0.5"],
        "epopt-traj": ["--epopt-fraction", "0.5"],
    }
    assert (
        main(
            [
                "--no-compile-cache",
                "train",
                "--env",
                "cartpole",
                "--algo",
                algo,
                "--preset",
                "smoke",
                "--out",
                out,
                *extra.get(algo, []),
            ]
        )
        == 0
    )
    for name in FILES:
        assert os.path.exists(os.path.join(out, name)), name
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    assert set(summary) == set(ppo_summary) and summary["algo"] == algo
    config = preset("cartpole", "smoke", algo=algo)
    assert summary["env_steps"] == config.outer_iterations * config.env_steps_per_outer
    with open(os.path.join(out, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    assert [r["outer"] for r in rows] == list(range(1, config.outer_iterations + 1))
    run = load_run(out)
    if algo in ("pr-mdp", "nr-mdp"):
        assert float(run.config.learner.hyper.alpha) == pytest.approx(0.2)
    if algo == "rarl":
        assert run.config.learner.adv_force == pytest.approx(0.5)
    if algo == "epopt-traj":
        assert run.config.learner.fraction == pytest.approx(0.5)
    kept = []
    (evaluation,) = evaluate_runs(
        [run],
        lambda task, phi0: sweep_systems(task, [Sweep("pole.length", 0.5, 1.5, 2)], phi0),
        jax.random.PRNGKey(0),
        episodes=2,
        max_steps=50,
        on_result=lambda i, e: kept.append((i, e)),
    )
    assert np.all(np.isfinite(evaluation.result.mean)) and evaluation.meta["algo"] == algo
    assert len(kept) == 1 and kept[0][0] == 0 and kept[0][1] is evaluation  # handed over as soon as it was done
