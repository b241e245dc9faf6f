"""Classic cart-pole (Barto, Sutton & Anderson 1983) in pure JAX, with its pole length as a dynamics parameter.

The equations, constants, reset distribution and terminations follow Gymnasium's ``CartPole-v1`` (explicit
Euler with ``tau = 0.02``). The pole is a uniform rod: when its length changes its mass changes in
proportion (constant linear density), so geometry, mass and inertia move together. ``cartpole`` takes a continuous
action in ``[-1, 1]`` scaled to ``±force_mag``; ``cartpole_discrete`` takes Gymnasium's two actions (0 push left,
1 push right). Reward is 1 per step, including the terminating one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.params import ParamEntry, ParamSpec

_REF_POLE_LENGTH = 1.0  # full length; Gymnasium stores the half length 0.5
_REF_POLE_MASS = 0.1
_REF_CART_MASS = 1.0


@struct.dataclass
class CartPoleModel:
    """Physical constants; every field is a ``[]`` array so a batch of models is a ``vmap`` axis."""

    gravity: jax.Array
    cart_mass: jax.Array
    pole_mass: jax.Array
    pole_half_length: jax.Array
    force_mag: jax.Array
    tau: jax.Array


@struct.dataclass
class CartPolePhysics:
    """``[4]`` state ``(x, x_dot, theta, theta_dot)``."""

    state: jax.Array


def _apply(model: CartPoleModel, values) -> CartPoleModel:
    if "pole.length" in values:
        length = values["pole.length"]
        model = model.replace(pole_half_length=0.5 * length, pole_mass=_REF_POLE_MASS * length / _REF_POLE_LENGTH)
    if "cart.mass" in values:
        model = model.replace(cart_mass=values["cart.mass"])
    return model


PARAM_SPEC = ParamSpec(
    task="cartpole",
    entries=(
        ParamEntry("pole.length", "length", "pole", "m", _REF_POLE_LENGTH, 0.05, 10.0),
        ParamEntry("cart.mass", "mass", "cart", "kg", _REF_CART_MASS, 0.05, 20.0),
    ),
    sets={"1d": ("pole.length",), "2d": ("pole.length", "cart.mass"), "high": ("pole.length", "cart.mass")},
    apply_fn=_apply,
)


class CartPole(Task):
    """Cart-pole balancing; terminates when ``|theta| > 12°`` or ``|x| > 2.4``; 500 steps at most."""

    obs_size = 4
    max_steps = 500
    param_spec = PARAM_SPEC
    theta_threshold = 12 * 2 * jnp.pi / 360
    x_threshold = 2.4

    def __init__(self, discrete: bool = False):
        self.discrete_actions = discrete
        self.name = "cartpole_discrete" if discrete else "cartpole"
        self.action_size = 1
        self.num_actions = 2 if discrete else 0
        self.action_low = jnp.array([-1.0])
        self.action_high = jnp.array([1.0])

    @property
    def base_model(self) -> CartPoleModel:
        f = lambda v: jnp.asarray(v, dtype=jnp.result_type(float))
        return CartPoleModel(
            gravity=f(9.8),
            cart_mass=f(_REF_CART_MASS),
            pole_mass=f(_REF_POLE_MASS),
            pole_half_length=f(0.5 * _REF_POLE_LENGTH),
            force_mag=f(10.0),
            tau=f(0.02),
        )

    def reset(self, model: CartPoleModel, key: jax.Array) -> EnvState:
        state = jax.random.uniform(key, (4,), minval=-0.05, maxval=0.05, dtype=model.tau.dtype)
        zero = jnp.zeros((), state.dtype)
        return EnvState(
            physics=CartPolePhysics(state=state),
            obs=state,
            reward=zero,
            terminated=zero,
            truncated=zero,
            steps=jnp.zeros((), jnp.int32),
            metrics={"x_position": state[0], "pole_angle": state[2]},
        )

    def state_vector(self, state: EnvState) -> jax.Array:
        return state.physics.state

    def force(self, model: CartPoleModel, action: jax.Array) -> jax.Array:
        """``[]`` horizontal force on the cart for one action."""
        if self.discrete_actions:
            return jnp.where(jnp.asarray(action).reshape(()) == 1, model.force_mag, -model.force_mag)
        return model.force_mag * jnp.clip(jnp.asarray(action).reshape(()), -1.0, 1.0)

    def step(self, model: CartPoleModel, state: EnvState, action: jax.Array) -> EnvState:
        x, x_dot, theta, theta_dot = state.physics.state
        force = self.force(model, action)
        total_mass = model.cart_mass + model.pole_mass
        polemass_length = model.pole_mass * model.pole_half_length
        cos, sin = jnp.cos(theta), jnp.sin(theta)
        temp = (force + polemass_length * theta_dot**2 * sin) / total_mass
        theta_acc = (model.gravity * sin - cos * temp) / (
            model.pole_half_length * (4.0 / 3.0 - model.pole_mass * cos**2 / total_mass)
        )
        x_acc = temp - polemass_length * theta_acc * cos / total_mass
        new = jnp.stack(
            [
                x + model.tau * x_dot,
                x_dot + model.tau * x_acc,
                theta + model.tau * theta_dot,
                theta_dot + model.tau * theta_acc,
            ]
        )
        terminated = (jnp.abs(new[0]) > self.x_threshold) | (jnp.abs(new[2]) > self.theta_threshold)
        steps = state.steps + 1
        truncated = (steps >= self.max_steps) & ~terminated
        one = jnp.ones((), new.dtype)
        return EnvState(
            physics=CartPolePhysics(state=new),
            obs=new,
            reward=one,
            terminated=terminated.astype(new.dtype),
            truncated=truncated.astype(new.dtype),
            steps=steps,
            metrics={"x_position": new[0], "pole_angle": new[2]},
        )
