"""MuJoCo's RK4 step with its four stage evaluations in one rolled loop: the same numbers as ``mjx.step``, with
one copy of ``mjx.forward`` in a compiled program instead of four.

``mjx.step`` on an RK4 model runs ``forward`` once at the state and once per remaining stage, unrolled, so every
call site of a step in a program holds four copies of ``forward`` (the constraint solver, collision, the mass
matrix's factorisation) for XLA to compile. Hopper, walker2d and the inverted pendulum are RK4 models. Here the
four stages are one ``lax.scan``: stage ``i`` evaluates ``forward`` at ``x0 + aᵢ·dt·kᵢ₋₁`` (a₀ = 0: the state
itself), and the step ends as MuJoCo's does (velocities by the weighted accelerations, positions by the weighted
velocities, the last stage's accelerations kept as the solver's warm start).

Only models whose positions integrate linearly (hinge and slide joints, ``nq == nv``) and that have no activation
state (``na == 0``) take this path (:func:`supports_rolled_rk4`); others keep ``mjx.step``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from wr2l_jax.envs._mjx import mjx

# The classic RK4 tableau as MuJoCo states it: stage i starts at x0 + A[i]·dt·k[i-1], at time t0 + C[i]·dt,
# and k[i] enters the step with weight B[i]. A[0] = C[0] = 0: the first stage is the state itself.
_A = (0.0, 0.5, 0.5, 1.0)
_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
_C = (0.0, 0.5, 0.5, 1.0)
_LINEAR_JOINTS = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)


def supports_rolled_rk4(m: mujoco.MjModel) -> bool:
    """Whether :func:`rolled_rk4_step` applies to ``m``: an RK4 model with hinge and slide joints only (positions
    integrate as ``q + dt·v``) and no actuator activation state."""
    return (
        m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        and m.nq == m.nv
        and m.na == 0
        and all(int(t) in _LINEAR_JOINTS for t in m.jnt_type)
    )


def rolled_rk4_step(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """One RK4 step of ``data`` ``[...]`` under ``model``, as ``mjx.step`` takes it, its four ``forward``
    evaluations a ``lax.scan``. Only for models :func:`supports_rolled_rk4` accepts."""
    dt = model.opt.timestep
    dtype = data.qvel.dtype
    tableau = tuple(jnp.asarray(column, dtype) for column in (_A, _B, _C))

    def stage(carry, ac):
        k_vel, k_acc, d = carry
        a, c = ac
        d = d.replace(
            qpos=data.qpos + dt * (a * k_vel),
            qvel=data.qvel + (a * k_acc) * dt,
            time=data.time + c * dt,
        )
        d = mjx.forward(model, d)
        return (d.qvel, d.qacc, d), (d.qvel, d.qacc)

    # The stages' velocities and accelerations leave the loop as its outputs and are weighted after it, rather
    # than summed in its carry from zeros: under vmap a zero carry starts unbatched, so JAX batched the loop's
    # body (all of forward) twice to find the carry's batching; the sums are the same, term for term.
    a, b, c = tableau
    (_, _, last), (k_vels, k_accs) = jax.lax.scan(stage, (data.qvel, data.qacc, data), (a, c))
    vel_sum, acc_sum = _weighted(b, k_vels), _weighted(b, k_accs)
    return last.replace(
        qpos=data.qpos + dt * vel_sum,
        qvel=data.qvel + acc_sum * dt,
        act=data.act,
        time=data.time + dt,
        qacc_warmstart=last.qacc,
    )


def _weighted(weights: jax.Array, ks: jax.Array) -> jax.Array:
    """``Σᵢ weights[i]·ks[i]`` over the ``[4]`` stages of ``ks`` ``[4, ...]``, added in stage order as MuJoCo does."""
    total = weights[0] * ks[0]
    for i in range(1, ks.shape[0]):
        total = total + weights[i] * ks[i]
    return total
