"""Config by dotted path (``TrainConfig.override``, ``wr2l train --set``) and the config.json round trip."""

import dataclasses

import pytest

from wr2l_jax import algorithm_table
from wr2l_jax.adversary import AdversaryConfig
from wr2l_jax.algorithm_table import ENTRIES
from wr2l_jax.cli import build_parser
from wr2l_jax.cli.train import train_overrides
from wr2l_jax.config_paths import parse_assignments
from wr2l_jax.train.config import TrainConfig, WR2LConfig, preset


def test_override_sets_nested_fields_and_parses_strings():
    config = preset("hopper", "smoke").override(
        {
            "wr2l.epsilon": "0.05",
            "ppo.hyper.learning_rate": 1e-3,
            "phi0.torso.density": "1500",
            "ppo.static.actor_hidden": "32,32",
            "ppo.static.anneal_lr": "true",
            "wr2l.hessian": "zero_order",
        }
    )
    assert config.wr2l.epsilon == 0.05 and config.ppo.hyper.learning_rate == 1e-3
    assert config.phi0 == {"torso.density": 1500.0} and config.ppo.static.actor_hidden == (32, 32)
    assert config.ppo.static.anneal_lr is True and config.wr2l.hessian == "zero_order"


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"wr2l.epsilonn": 1}, r"unknown config key 'wr2l.epsilonn'; did you mean 'wr2l.epsilon'"),
        ({"wr2l": 3}, r"unknown config key 'wr2l'"),
        ({"wr2l.epsilon": "abc"}, r"wr2l.epsilon = 'abc'; allowed: a float"),
        ({"ppo.static.num_envs": "2.5"}, r"ppo.static.num_envs = '2.5'; allowed: a integer"),
        ({"ppo.static.anneal_lr": "maybe"}, r"allowed: a bool \(true or false\)"),
        ({"wr2l.epsilon": -1.0}, r"epsilon = -1.0; allowed: a finite float >= 0"),  # the dataclass's own check
        ({"ppo.hyper.gamma": "2"}, r"gamma = 2.0; allowed: in \[0, 1\]"),
        ({"wr2l.hessian": "exact"}, r"hessian = 'exact'; allowed: gauss_newton, zero_order"),
    ],
)
def test_override_errors_name_the_key_and_what_is_allowed(changes, match):
    with pytest.raises(ValueError, match=match):
        preset("hopper", "smoke").override(changes)


def test_set_on_the_command_line_wins_over_the_flags():
    args = build_parser().parse_args(
        ["train", "--env", "cartpole", "--epsilon", "0.1", "--set", "wr2l.epsilon=0.2", "--set", "seed=3"]
    )
    changes = train_overrides(args)
    assert changes["wr2l.epsilon"] == "0.2" and changes["seed"] == "3"
    config = preset("cartpole", "smoke").override(changes)
    assert config.wr2l.epsilon == 0.2 and config.seed == 3
    with pytest.raises(ValueError, match="allowed: KEY=VALUE"):
        parse_assignments(["wr2l.epsilon"])


@pytest.mark.parametrize("algo", sorted(ENTRIES))
def test_config_json_round_trips_for_every_algorithm(algo):
    config = preset("hopper", "smoke", algo=algo)
    assert TrainConfig.from_json(config.to_json()) == config
    wanted = algorithm_table.load(algo).learner_config
    if wanted is not None:  # a baseline's own learner, at the PPO budget
        ppo = preset("hopper", "smoke", algo="ppo")
        assert isinstance(config.learner, wanted)
        # Budgets round to the nearest whole unit of an iteration: for EPOpt's whole episodes, a batch of them.
        unit = config.learner.static.num_steps if algo == "epopt-traj" else ppo.env_steps_per_outer
        assert abs(config.env_steps_per_outer - ppo.env_steps_per_outer) <= 0.5 * max(unit, ppo.env_steps_per_outer)


def test_every_adversary_setting_has_one_name_and_wr2l_train_set_reaches_it():
    """Each field of AdversaryConfig is the WR2LConfig field of the same name, and ``--set wr2l.NAME=VALUE``
    reaches Phase I's own config with it (the five below once had no way in)."""
    args = ["train", "--env", "cartpole"]
    wanted = {"grad_tol": 0.01, "armijo": 0.2, "backtrack": 0.25, "antithetic": False, "max_halvings": 3}
    wanted |= {"grad_samples": 3, "adversary_iterations": 5, "num_step_sizes": 3, "sigma": 0.1, "starts": 2}
    for name, value in wanted.items():
        args += ["--set", f"wr2l.{name}={str(value).lower()}"]
    config = preset("cartpole", "smoke").override(train_overrides(build_parser().parse_args(args)))
    adversary = config.wr2l.adversary(0.05)
    assert {f.name for f in dataclasses.fields(AdversaryConfig)} <= {f.name for f in dataclasses.fields(WR2LConfig)}
    assert {name: getattr(adversary, name) for name in wanted} == wanted and adversary.epsilon == 0.05
    with pytest.raises(ValueError, match="armijo = 1.5; allowed: a float in"):
        config.override({"wr2l.armijo": "1.5"})
    with pytest.raises(ValueError, match="grad_samples = 3; allowed: an even integer"):
        config.override({"wr2l.antithetic": "true"})


def test_a_config_json_written_before_the_rename_of_step_sizes_still_reads():
    config = preset("cartpole", "smoke")
    old = config.to_json()
    old["wr2l"] = {("step_sizes" if k == "num_step_sizes" else k): v for k, v in old["wr2l"].items()}
    assert TrainConfig.from_json(old) == config
