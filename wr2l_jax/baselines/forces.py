"""RARL's adversarial forces as tasks whose action is ``[protagonist action, adversary action]``.

The adversary's part lies in ``[-1, 1]^k`` and is scaled by the bound ``max_force`` (newtons), so every force
component is within ``±max_force`` whatever the policy emits. On the MJX tasks the adversary pushes named bodies
at their centres of mass through ``mjx.Data.xfrc_applied``, with a force in the plane the robot moves in (world x
and z; as in RARL's environments), held for the step's ``frame_skip`` simulator steps. The cart-pole's equations
take one horizontal force, so there the adversary's push on the cart adds to the motor's. Reset, observations,
rewards (the protagonist's action pays the control cost) and terminations are the task's own.

Per task, the bodies of RARL (Pinto, Davidson, Sukthankar, Gupta, "Robust Adversarial Reinforcement Learning",
ICML 2017, §5 "adversary's action space"), each pushed in the (x, z) plane with its environments' bound of 5 N
(``adv_max_force``): the ``force_bodies`` of the task's :mod:`wr2l_jax.tasks` entry. The paper's environments are
in its authors' gym fork (``lerrel/gym-adv``, ``gym/envs/adversarial/mujoco``), whose default
``HopperAdv``/``Walker2dAdv``/``HalfCheetahAdv`` push the torso alone; the variants with the paper's bodies are
``HopperHeelAdv`` (the foot), ``Walker2dHeelAdv`` (both feet) and ``HalfCheetahTorsoAdv`` (torso and both feet);
``InvertedPendulumAdv`` pushes the pole. The cart-pole is not a RARL task: its push is on the cart.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.cartpole import CartPole, CartPoleModel
from wr2l_jax.envs.mjx_tasks import MjxTask
from wr2l_jax.tasks import TASKS

FORCED_TASKS = tuple(name for name, entry in TASKS.items() if entry.force_bodies)
_PLANE = np.array([0, 2])  # xfrc_applied columns of the world x and z force components


@dataclasses.dataclass(frozen=True)
class ActionSpace:
    """A continuous action box: what :func:`wr2l_jax.ppo.networks.make_actor_critic` reads of a task."""

    action_size: int
    action_low: np.ndarray
    action_high: np.ndarray
    discrete_actions: bool = False
    num_actions: int = 0


def adversary_space(task: Task) -> ActionSpace:
    """The adversary's box ``[-1, 1]^k`` of a forced task."""
    ones = np.ones(task.adversary_size, np.float32)
    return ActionSpace(task.adversary_size, -ones, ones)


class ForcedMjxTask(Task):
    """An MJX task plus 2-D pushes on ``bodies``: action ``[task.action_size + 2 * len(bodies)]``."""

    def __init__(self, task: MjxTask, bodies: tuple[str, ...], max_force: float):
        ids = [mujoco.mj_name2id(task.mj_model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
        names = [mujoco.mj_id2name(task.mj_model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, task.mj_model.nbody)]
        for body, i in zip(bodies, ids, strict=True):
            if i < 1:
                raise ValueError(f"body {body!r} is not a body of {task.name}; allowed: {', '.join(names)}")
        self.inner, self.bodies, self.max_force = task, tuple(bodies), float(max_force)
        self.body_ids = np.asarray(ids)
        self.name, self.obs_size, self.max_steps = task.name, task.obs_size, task.max_steps
        self.param_spec = task.param_spec
        self.protagonist_size, self.adversary_size = task.action_size, 2 * len(bodies)
        self.action_size = self.protagonist_size + self.adversary_size
        ones = jnp.ones(self.adversary_size, task.action_low.dtype)
        self.action_low = jnp.concatenate([task.action_low, -ones])
        self.action_high = jnp.concatenate([task.action_high, ones])

    @property
    def base_model(self):
        return self.inner.base_model

    def reset(self, model, key: jax.Array) -> EnvState:
        return self.inner.reset(model, key)

    def forces(self, action: jax.Array) -> jax.Array:
        """``[len(bodies), 2]`` the (x, z) force on each body, newtons, within ``±max_force``."""
        push = jnp.clip(action[self.protagonist_size :], -1.0, 1.0)
        return self.max_force * push.reshape(len(self.bodies), 2)

    def step(self, model, state: EnvState, action: jax.Array) -> EnvState:
        data = state.physics
        xfrc = jnp.zeros_like(data.xfrc_applied).at[self.body_ids[:, None], _PLANE].set(self.forces(action))
        pushed = state.replace(physics=data.replace(xfrc_applied=xfrc))
        return self.inner.step(model, pushed, action[: self.protagonist_size])

    def state_vector(self, state: EnvState) -> jax.Array:
        return self.inner.state_vector(state)


class PushedCartPole(CartPole):
    """The continuous cart-pole with action ``[motor, push]``: the push, ``max_force · clip(push, −1, 1)``
    newtons on the cart, adds to the motor's ``force_mag · clip(motor, −1, 1)``."""

    def __init__(self, max_force: float):
        super().__init__(discrete=False)
        self.bodies, self.max_force = ("cart",), float(max_force)
        self.protagonist_size, self.adversary_size = 1, 1
        self.action_size = 2
        self.action_low = jnp.array([-1.0, -1.0])
        self.action_high = jnp.array([1.0, 1.0])

    def force(self, model: CartPoleModel, action: jax.Array) -> jax.Array:
        return super().force(model, action[:1]) + self.max_force * jnp.clip(action[1], -1.0, 1.0)


def forced_task(task: Task, bodies: tuple[str, ...] | None, max_force: float) -> Task:
    """``task`` with the adversary's pushes on ``bodies`` (``None``: its task entry's ``force_bodies``), bound
    ``max_force``.

    The result has ``protagonist_size``, ``adversary_size``, ``bodies`` and ``max_force`` besides the task API.
    """
    if task.discrete_actions:
        raise ValueError(
            f"rarl needs continuous actions; task {task.name!r} has discrete ones; allowed: {', '.join(FORCED_TASKS)}"
        )
    bodies = (TASKS[task.name].force_bodies or None) if bodies is None else tuple(bodies)
    if isinstance(task, CartPole):
        if bodies != ("cart",):
            raise ValueError(
                f"bodies = {bodies!r} on the cart-pole; allowed: ('cart',) (its equations take one horizontal force)"
            )
        return PushedCartPole(max_force)
    if not isinstance(task, MjxTask) or bodies is None:
        raise ValueError(f"no adversarial forces for task {task.name!r}; allowed: {', '.join(FORCED_TASKS)}")
    return ForcedMjxTask(task, bodies, max_force)
