"""Every simulated env step of a run, by purpose, against a hand count; the budget mode that charges Phase I's and
EPOpt's scoring steps to the same total (:mod:`wr2l_jax.train.budget`)."""

import dataclasses
import json
import math
import os
import types

import jax
import pytest

from wr2l_jax.train.budget import charge_budget, charged_steps_per_outer, simulated_steps
from wr2l_jax.train.config import preset
from wr2l_jax.train.run import train_run
from wr2l_jax.train.trainer import make_train

# The cart-pole smoke preset, by hand: 8 worlds x 32 steps per PPO iteration; Phase I's batched J evaluations
# each of max(4 gradient samples, 2 step sizes) + 1 = 5 points of 2 episodes of 50 steps: one survey pass (the
# return at phi0 and the 2d + 1 = 3 probes fill 4 of its 5 lanes), then 1 iteration of 2 passes; of those steps
# the phi0 lane's 2 x 50 are the evaluation; a bucket of 4 worlds x 4 steps; 4 outer iterations.
PPO_ITERATION = 8 * 32
EVALUATION = 2 * 50
PHASE_ONE = (1 + 2 * 1) * 5 * 2 * 50 - EVALUATION
BUCKET = 4 * 4
OUTER = 4
SCORING = 64 * 2 * 50  # EPOpt: 64 candidate systems, each scored by 2 episodes of 50 steps


def test_total_budget_takes_the_charged_steps_off_the_learner_in_whole_iterations():
    config = preset("cartpole", "smoke", algo="wr2l", ppo_iterations=10)
    charged = charge_budget(config, "total")
    assert charged.budget == "total"
    assert charged.ppo_iterations == 10 - math.ceil(PHASE_ONE / PPO_ITERATION) == 4
    learning = charged.ppo_iterations * PPO_ITERATION
    assert learning + PHASE_ONE <= 10 * PPO_ITERATION < learning + PPO_ITERATION + PHASE_ONE
    # Everything but the budget and the iteration count is as it was.
    assert dataclasses.replace(charged, budget="learning", ppo_iterations=10) == config
    assert charge_budget(config, "learning") == config


def test_total_budget_charges_epopt_its_scoring_episodes_and_nothing_to_ppo():
    epopt = charge_budget(preset("cartpole", "smoke", algo="epopt", ppo_iterations=30), "total")
    assert epopt.ppo_iterations == 30 - math.ceil(SCORING / PPO_ITERATION) == 5
    ppo = preset("cartpole", "smoke", algo="ppo", ppo_iterations=30)
    assert charge_budget(ppo, "total") == dataclasses.replace(ppo, budget="total")


def test_a_baseline_learner_keeps_its_iteration_count_in_step_with_the_budget():
    rarl = preset("cartpole", "smoke", algo="rarl")
    charged = charge_budget(rarl, "total")  # RARL simulates nothing to choose its systems: nothing charged
    assert charged.learner.static.num_iterations == rarl.learner.static.num_iterations
    assert charged.ppo_iterations == rarl.ppo_iterations


def test_a_budget_phase_one_would_exhaust_is_refused_with_what_is_allowed():
    with pytest.raises(ValueError, match="allowed: a larger ppo_iterations"):
        charge_budget(preset("cartpole", "smoke", algo="wr2l"), "total")  # 2 x 256 steps < Phase I's 1,400
    with pytest.raises(ValueError, match="already charged"):
        charge_budget(charge_budget(preset("cartpole", "smoke", algo="wr2l", ppo_iterations=10), "total"), "total")
    with pytest.raises(ValueError, match="budget = 'all'; allowed: learning, total"):
        preset("cartpole", "smoke", budget="all")


def test_summary_and_metrics_count_every_simulated_step_as_a_hand_count_does(tmp_path):
    # Phase I's passes stop once all their episodes have ended: with 5-step episodes no cart-pole episode ends
    # before its cap (the pole cannot fall 12° in 0.1 s), so every pass runs its whole length and the count is
    # the hand count of the full-length passes (the early stop itself: tests/test_passes.py).
    config = preset("cartpole", "smoke", algo="wr2l", ppo_iterations=10)
    config = charge_budget(dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, episode_steps=5)), "total")
    evaluation, phase_one = 2 * 5, (1 + 2 * 1) * 5 * 2 * 5 - 2 * 5
    kept = 10 - math.ceil(phase_one / PPO_ITERATION)
    assert config.ppo_iterations == kept == 9
    out = str(tmp_path / "run")
    summary = train_run(config, out, progress=False)
    learning = OUTER * kept * PPO_ITERATION
    expected = {
        "learning": learning,
        "phase_one": OUTER * phase_one,
        "evaluation": OUTER * evaluation,
        "bucket": BUCKET,
        "total": learning + OUTER * (phase_one + evaluation) + BUCKET,
    }
    assert summary["simulated_steps"] == expected
    assert summary["env_steps"] == learning
    assert summary["budget"] == {
        "mode": "total",
        "learning_per_outer": kept * PPO_ITERATION,
        "charged_per_outer": phase_one,
    }
    with open(os.path.join(out, "summary.json")) as f:
        assert json.load(f)["simulated_steps"] == expected
    with open(os.path.join(out, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    per_outer = kept * PPO_ITERATION + phase_one + evaluation
    assert [r["simulated_env_steps"] for r in rows] == [BUCKET + i * per_outer for i in range(1, OUTER + 1)]
    assert [r["evaluation_env_steps"] for r in rows] == [evaluation] * OUTER


def test_a_figure_run_set_to_the_total_budget_has_its_iterations_charged(monkeypatch, tmp_path):
    """``--set budget=total`` in the figure scripts charges the steps, as charge_budget does, before training."""
    from wr2l_jax.evaluation import figures

    trained = []
    monkeypatch.setattr(figures, "train_runs", lambda configs, paths, resume: trained.extend(configs))
    overrides = (("budget", "total"), ("ppo_iterations", "10"))
    s = figures.Setup(
        "smoke", (0,), str(tmp_path / "runs"), str(tmp_path), figures.EVAL_SIZES["smoke"], overrides=overrides
    )
    figures.ensure_runs(s, "cartpole", "wr2l", (0,))
    (config,) = trained
    assert (config.budget, config.ppo_iterations) == ("total", 10 - math.ceil(PHASE_ONE / PPO_ITERATION))


def test_a_registered_algorithms_own_steps_are_counted_as_choosing():
    wr2l = preset("cartpole", "smoke").wr2l
    config = types.SimpleNamespace(algo="plus10", wr2l=wr2l)
    trainer = types.SimpleNamespace(config=config, eval_env_steps=EVALUATION, bucket_pairs=wr2l.bucket_pairs)
    steps = simulated_steps(trainer, learning=1_000, outer=2, adversary=300)
    assert steps == {
        "learning": 1_000,
        "choosing": 300,
        "evaluation": 2 * EVALUATION,
        "bucket": BUCKET,
        "total": 1_000 + 300 + 2 * EVALUATION + BUCKET,
    }
    assert "choosing" not in simulated_steps(trainer, learning=1_000, outer=2, adversary=0)


def test_a_builtin_without_a_ball_collects_no_bucket_and_counts_none():
    """PPO reports W (0, at the reference) itself: its runs collect no bucket. An algorithm with a ball needs one,
    and one that leaves W to the trainer (the toy's default) gets one (tests/test_toy_algorithm.py)."""
    from wr2l_jax.train.algorithms import Algorithm

    ppo, wr2l = (make_train(preset("cartpole", "smoke", algo=a)) for a in ("ppo", "wr2l"))
    assert (ppo.bucket_pairs, wr2l.bucket_pairs) == (0, BUCKET)
    assert ppo.collect_bucket(jax.random.PRNGKey(0)).actions.shape[0] == 0
    assert simulated_steps(ppo, learning=1_000, outer=2, adversary=0)["bucket"] == 0
    assert Algorithm(lambda context, state, key: None).uses_bucket
    with pytest.raises(ValueError, match="uses_bucket = False with uses_ball = True"):
        Algorithm(lambda context, state, key: None, uses_ball=True, uses_bucket=False)


def test_phase_ones_charge_grows_with_the_candidate_starts_by_whole_survey_passes():
    config = preset("cartpole", "smoke", algo="wr2l", ppo_iterations=10)
    starts = dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, starts=4))
    # The survey now holds phi0, 3 probes, x and 4 candidates: 9 lanes, 2 passes of 5.
    assert charged_steps_per_outer(make_train(starts)) == (2 + 2 * 1) * 5 * 2 * 50 - EVALUATION
    assert charged_steps_per_outer(make_train(config)) == PHASE_ONE
    # 8 gradient samples: 9 lanes a pass, the line search's 3 leave 6, and the survey's 4 ride its first pass.
    riding = dataclasses.replace(config, wr2l=dataclasses.replace(config.wr2l, grad_samples=8))
    assert charged_steps_per_outer(make_train(riding)) == (0 + 2 * 1) * 9 * 2 * 50 - EVALUATION


def test_wr2l_train_set_to_the_total_budget_has_its_iterations_charged(tmp_path):
    """``wr2l train --set budget=total`` charges the steps before training, as the figure scripts do."""
    from wr2l_jax.cli import build_parser
    from wr2l_jax.cli.train import _config

    argv = ["train", "--env", "cartpole", "--out", str(tmp_path / "run"), "--set", "budget=total"]
    config, _ = _config(build_parser().parse_args([*argv, "--set", "ppo_iterations=10"]), "cpu")
    assert (config.budget, config.ppo_iterations) == ("total", 10 - math.ceil(PHASE_ONE / PPO_ITERATION))


@pytest.mark.parametrize("algo", ["trpo", "rarl", "ddpg", "pr-mdp", "epopt"])
def test_a_figures_budget_change_gives_every_learner_ppos_env_steps_and_ppos_settings(monkeypatch, tmp_path, algo):
    """A figure's ``--set ppo_iterations=20`` is PPO's budget: a learner of its own (DDPG's 100-step iterations,
    RARL's two agents) gets as many iterations as spend the same env steps, to within one of its iterations, and
    one on PPO's shapes takes ``--set ppo.*`` as PPO does. Before, the 20 replaced the learner's own count: DDPG
    got 2,000 env steps per outer iteration against PPO's 5,120, RARL 10,240, and RARL and TRPO kept 2 epochs."""
    from wr2l_jax.evaluation import figures

    trained = []
    monkeypatch.setattr(figures, "train_runs", lambda configs, paths, resume: trained.extend(configs))
    overrides = (("outer_iterations", "20"), ("ppo.static.update_epochs", "10"), ("ppo_iterations", "20"))
    s = figures.Setup(
        "smoke", (0,), str(tmp_path / "runs"), str(tmp_path), figures.EVAL_SIZES["smoke"], overrides=overrides
    )
    for name in ("ppo", algo):
        figures.ensure_runs(s, "hopper", name, (0,))
    ppo, learner = trained
    assert ppo.env_steps_per_outer == 20 * 8 * 32
    per_iteration = learner.env_steps_per_outer // learner.ppo_iterations
    assert abs(learner.env_steps_per_outer - ppo.env_steps_per_outer) <= per_iteration / 2, learner
    assert learner.outer_iterations == 20
    if learner.learner is not None:
        assert learner.learner.static.num_iterations == 20 * learner.ppo_iterations
    if algo in ("trpo", "rarl"):
        assert learner.learner.static.update_epochs == 10


def test_ppo_iterations_given_to_a_learner_directly_is_its_own_count():
    """Outside a comparison's changes, ``ppo_iterations`` names the learner's iterations, as the field says."""
    assert preset("hopper", "smoke", algo="ddpg", ppo_iterations=7).ppo_iterations == 7
    compared = preset("hopper", "smoke", algo="ddpg", changes={"ppo_iterations": 20})
    assert compared.ppo_iterations == round(20 * 8 * 32 / compared.learner.steps_per_iteration)


def test_a_figure_refuses_a_run_directory_made_with_another_config(monkeypatch, tmp_path):
    """A run's name carries its ``--set`` list, not the config the code made of it: a figure that finds a run of
    another config under that name (a budget rule changed since) says which fields differ and trains nothing."""
    from wr2l_jax.evaluation import figures

    monkeypatch.setattr(figures, "train_runs", lambda *args, **kwargs: pytest.fail("nothing may be trained"))
    s = figures.Setup("smoke", (0,), str(tmp_path / "runs"), str(tmp_path), figures.EVAL_SIZES["smoke"])
    config = figures._with_overrides(s, "cartpole", "ddpg")[0]
    path = figures.run_path(s, config)
    os.makedirs(path)
    with open(os.path.join(path, "config.json"), "w") as f:
        f.write(dataclasses.replace(config, ppo_iterations=config.ppo_iterations + 1).dumps())
    with pytest.raises(ValueError, match=rf"ppo_iterations {config.ppo_iterations + 1} there, "):
        figures.ensure_runs(s, "cartpole", "ddpg", (0,))
