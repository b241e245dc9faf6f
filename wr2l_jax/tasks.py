"""The table of tasks: everything the package knows about a task by its name, in one entry per task.

This module imports nothing heavy (the task classes are named, not imported), so the command line offers the
names before JAX loads. ``wr2l_jax.envs.make`` builds a task from its entry; every other place that needs a fact
of a task (its Gymnasium id, the paper's reference, RARL's forced bodies, ...) reads it here.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from typing import Any


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """One task.

    Attributes:
      name: what ``TrainConfig.env`` and ``--env`` call it.
      task_class: ``"module:Class"`` of its :class:`~wr2l_jax.envs.base.Task`, imported on first use.
      options: keyword arguments the class is built with, whatever the caller asks.
      gym_id: the Gymnasium environment it reproduces (exported policies drive it; the Gymnasium twin runs it).
      cpu_pipeline_id: the Gymnasium environment ``wr2l bench``'s CPU pipeline steps against it: the same task
        where one exists, else one of the same observation and action shapes (only the cost per step is compared
        then); None: no CPU comparison.
      solver_profiles: its physics has a constraint solver, so it takes a solver profile (MJX tasks).
      paper_params: the parameter set the paper's experiments perturb (Table 1), which the presets train on.
      paper_phi0: the paper's reference values where they are not the XML's own (Figs. 3, 4).
      paper_epsilon: the paper's ε (2D experiments, Fig. 4, in the units of W on raw successor states); None where
        the paper gives none.
      force_bodies: the bodies RARL's adversary pushes; empty: no RARL on this task.
      presets_of: the task whose per-task learner presets (PPO's and the baselines') this one takes.
    """

    name: str
    task_class: str
    gym_id: str
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    cpu_pipeline_id: str | None = None
    solver_profiles: bool = True
    paper_params: str = "2d"
    paper_phi0: Mapping[str, float] = dataclasses.field(default_factory=dict)
    paper_epsilon: float | None = None
    force_bodies: tuple[str, ...] = ()
    presets_of: str = ""

    def __post_init__(self):
        if not self.presets_of:
            object.__setattr__(self, "presets_of", self.name)

    @property
    def discrete_actions(self) -> bool:
        return bool(self.options.get("discrete", False))

    def load_class(self) -> type:
        module, _, attr = self.task_class.partition(":")
        return getattr(importlib.import_module(module), attr)


_MJX = "wr2l_jax.envs.mjx_tasks"
_CARTPOLE = "wr2l_jax.envs.cartpole:CartPole"
# The paper trains hopper and walker2d around a torso density of 1750 (Figs. 3, 4).
_TORSO_1750 = {"torso.density": 1750.0}

TASKS: dict[str, TaskEntry] = {
    t.name: t
    for t in (
        # Gymnasium's CartPole-v1 is discrete: the continuous cart-pole drives it with a push of |a| times the full
        # force (wr2l_jax.gym_twin). No CPU twin shares its dynamics; InvertedPendulum-v5 shares its shapes (4, 1),
        # so ``wr2l bench --quick`` exercises the CPU pipeline with the cart-pole's network.
        TaskEntry(
            "cartpole",
            _CARTPOLE,
            "CartPole-v1",
            options={"discrete": False},
            cpu_pipeline_id="InvertedPendulum-v5",
            solver_profiles=False,
            paper_params="1d",
            force_bodies=("cart",),
        ),
        TaskEntry(
            "cartpole_discrete",
            _CARTPOLE,
            "CartPole-v1",
            options={"discrete": True},
            solver_profiles=False,
            paper_params="1d",
            presets_of="cartpole",
        ),
        # The paper gives no ε for the pendulum: 0.4 is the radius of our measured-ball sweep (0.01-25) whose WR²L
        # was the most robust at the PPO budget, its measured ball reaching 0.38-0.91 m
        # (docs/results/fig2_inverted_pendulum.md).
        TaskEntry(
            "inverted_pendulum",
            f"{_MJX}:InvertedPendulum",
            "InvertedPendulum-v5",
            cpu_pipeline_id="InvertedPendulum-v5",
            paper_params="1d",
            paper_epsilon=0.4,
            force_bodies=("pole",),  # RARL: a 2-D force on the pole
        ),
        TaskEntry(
            "hopper",
            f"{_MJX}:Hopper",
            "Hopper-v5",
            cpu_pipeline_id="Hopper-v5",
            paper_phi0=_TORSO_1750,
            paper_epsilon=0.003,
            force_bodies=("foot",),  # RARL (Pinto et al. 2017, §5): a 2-D force on the foot
        ),
        TaskEntry(
            "walker2d",
            f"{_MJX}:Walker2d",
            "Walker2d-v5",
            cpu_pipeline_id="Walker2d-v5",
            paper_phi0=_TORSO_1750,
            paper_epsilon=0.1,
            force_bodies=("foot", "foot_left"),  # RARL: 2-D forces on both feet
        ),
        TaskEntry(
            "halfcheetah",
            f"{_MJX}:HalfCheetah",
            "HalfCheetah-v5",
            cpu_pipeline_id="HalfCheetah-v5",
            paper_epsilon=0.005,
            force_bodies=("torso", "bfoot", "ffoot"),  # RARL: torso and both feet
        ),
    )
}
TASK_NAMES = tuple(TASKS)
CPU_PIPELINE_TASKS = tuple(name for name, t in TASKS.items() if t.cpu_pipeline_id is not None)


def get(name: str) -> TaskEntry:
    """The entry called ``name``; a ``ValueError`` naming the known ones otherwise."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; allowed: {', '.join(TASK_NAMES)}")
    return TASKS[name]
