"""Gymnasium's v5 MuJoCo tasks on MJX: ``hopper``, ``walker2d``, ``halfcheetah``, ``inverted_pendulum``.

Each task loads the XML shipped in the gymnasium package and reproduces the v5 environment: frame skip,
observation, reward terms, healthy/termination rules, reset noise and the 1,000-step limit (Gymnasium's
``TimeLimit``). The model is an argument of every function, so φ perturbations are data.

Solver profiles (:data:`PROFILES`) choose the constraint solver's iteration counts; ``gym`` keeps the XML's own
settings. The measured speed and fidelity of each are in ``docs/benchmarks.md``. The RK4 models (hopper, walker2d,
the pendulum) step through :func:`wr2l_jax.envs.rk4.rolled_rk4_step`: MJX's numbers, a quarter of its code.
"""

from __future__ import annotations

import dataclasses
import os

import gymnasium
import jax
import jax.numpy as jnp
import mujoco

from wr2l_jax.envs._mjx import mjx
from wr2l_jax.envs.base import EnvState, Task
from wr2l_jax.envs.mjx_params import TaskParams, build_spec
from wr2l_jax.envs.rk4 import rolled_rk4_step, supports_rolled_rk4
from wr2l_jax.traced import traced_once

ASSETS = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets")


@dataclasses.dataclass(frozen=True)
class SolverProfile:
    """Constraint-solver iteration caps; ``None`` keeps the XML's value."""

    name: str
    iterations: int | None = None
    ls_iterations: int | None = None
    description: str = ""


PROFILES = {
    "gym": SolverProfile("gym", description="the XML's own settings (Newton, 100 iterations, 50 line-search)"),
    "fast": SolverProfile("fast", iterations=4, ls_iterations=8, description="Newton, 4 iterations, 8 line-search"),
    # Measured unfit for training (docs/benchmarks.md): HalfCheetah diverged to NaN, hopper episode lengths
    # disagreed with gym's in 44% of worlds. Kept as a speed reference for benchmarks.
    "fastest": SolverProfile(
        "fastest",
        iterations=1,
        ls_iterations=4,
        description="Newton, 1 iteration, 4 line-search (speed reference only: diverges)",
    ),
}
DEFAULT_PROFILE = "fast"
# The physics step is traced once per task (:mod:`wr2l_jax.traced`) under this name, so each copy of it in a program
# is visible by name in StableHLO, where the compile report counts them (XLA inlines every call site).
MJX_STEP_NAME = "mjx_physics_step"


def set_profile(m: mujoco.MjModel, profile: str) -> mujoco.MjModel:
    """``m`` with the solver caps of ``profile`` written in (in place)."""
    if profile not in PROFILES:
        raise ValueError(f"unknown solver profile {profile!r}; allowed: {', '.join(PROFILES)}")
    p = PROFILES[profile]
    if p.iterations is not None:
        m.opt.iterations = p.iterations
    if p.ls_iterations is not None:
        m.opt.ls_iterations = p.ls_iterations
    return m


def load_mj_model(xml: str, profile: str) -> mujoco.MjModel:
    """The CPU model of a task's XML with a solver profile applied.

    An XML's ``settotalmass`` (halfcheetah's) is applied as MuJoCo 4's deprecation message asks, which it prints and
    appends to a ``MUJOCO_LOG.TXT`` in the working directory at every compile that meets the attribute: compiled
    without it, then ``mj_setTotalmass`` and ``mj_setConst``. The model is the same to the bit
    (``tests/test_mjx_tasks.py``)."""
    spec = mujoco.MjSpec.from_file(os.path.join(ASSETS, xml))
    total = spec.compiler.settotalmass
    spec.compiler.settotalmass = -1.0  # MuJoCo's "unset"
    model = spec.compile()
    if total > 0:
        mujoco.mj_setTotalmass(model, total)
        mujoco.mj_setConst(model, mujoco.MjData(model))
    return set_profile(model, profile)


@dataclasses.dataclass(frozen=True)
class GymSpec:
    """The v5 constants of one task (Gymnasium's defaults)."""

    xml: str
    frame_skip: int
    reset_noise: float
    params: TaskParams
    qvel_noise_normal: bool = False  # HalfCheetah draws qvel noise from a normal, the others from a uniform


def simulator_failed(data: mjx.Data) -> jax.Array:
    """``[]`` bool: MuJoCo's own test of an unstable simulation (``mj_checkPos``, ``mj_checkVel``, ``mj_checkAcc``):
    a ``qpos``, ``qvel`` or ``qacc`` that is NaN or beyond ±``mjMAXVAL``.

    C MuJoCo warns and resets its data there; MJX checks nothing. Two cases are recorded
    (``tests/test_simulator_failure.py``): MJX (float32) returned NaN from a falling hopper at a ground friction of
    0.010 and a torso density of 2,414, where C MuJoCo (float64) steps finitely, and the reward made the policy NaN;
    halfcheetah at a quarter of its ground friction went unstable in both simulators alike, finite in MJX until its
    velocities passed 10⁷, and one test episode's return reached 10⁹. The step is then undone and ends the episode,
    so one failed step cannot poison a batch or a mean; runs count them (``simulator_failures``).
    """
    sane = lambda x: jnp.all(jnp.abs(x) <= mujoco.mjMAXVAL)  # NaN compares false
    return ~(sane(data.qpos) & sane(data.qvel) & sane(data.qacc))


class MjxTask(Task):
    """A Gymnasium v5 MuJoCo task on MJX. Subclasses define observation, reward and termination."""

    spec: GymSpec
    max_steps = 1000

    def __init__(self, profile: str = DEFAULT_PROFILE):
        self.profile = profile
        self.mj_model = load_mj_model(self.spec.xml, profile)
        self.param_spec = build_spec(self.name, self.mj_model, self.spec.params)
        self.action_size = self.mj_model.nu
        self.action_low = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 0])
        self.action_high = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 1])
        self.dt = self.mj_model.opt.timestep * self.spec.frame_skip
        # RK4 models step with one copy of forward in a program instead of four (same numbers: envs.rk4).
        self.physics_step = rolled_rk4_step if supports_rolled_rk4(self.mj_model) else mjx.step
        # Built eagerly: a lazily built model first read inside jit would cache a tracer.
        self._base_model = mjx.put_model(self.mj_model)

    @property
    def base_model(self) -> mjx.Model:
        return self._base_model

    def reset(self, model: mjx.Model, key: jax.Array) -> EnvState:
        kq, kv = jax.random.split(key)
        noise = self.spec.reset_noise
        dtype = model.qpos0.dtype
        qpos = model.qpos0 + jax.random.uniform(kq, (model.nq,), dtype, -noise, noise)
        if self.spec.qvel_noise_normal:
            qvel = noise * jax.random.normal(kv, (model.nv,), dtype)
        else:
            qvel = jax.random.uniform(kv, (model.nv,), dtype, -noise, noise)
        return self.reset_to(model, qpos, qvel)

    def reset_to(self, model: mjx.Model, qpos: jax.Array, qvel: jax.Array) -> EnvState:
        """Start an episode from a given ``[nq]`` ``qpos`` and ``[nv]`` ``qvel`` (Gymnasium's ``set_state``).

        Unlike ``set_state``, no ``forward`` runs here: the quantities it derives (positions of bodies, contacts,
        accelerations) stay zero until the first step, whose own ``forward`` computes them from ``qpos``, ``qvel``
        and the zero warm start alone. Every observation, reward and termination of these tasks reads ``qpos`` and
        ``qvel`` only, so the episode is the same to the bit (``tests/test_mjx_tasks.py``), and a program that
        resets worlds holds no copy of ``forward`` for it (12.6k of a hopper reset's 13.2k StableHLO ops).
        """
        data = mjx.make_data(model).replace(qpos=qpos, qvel=qvel)
        zero = jnp.zeros((), qpos.dtype)
        return EnvState(
            physics=data,
            obs=self.observe(data),
            reward=zero,
            terminated=zero,
            truncated=zero,
            steps=jnp.zeros((), jnp.int32),
            metrics={**self.zero_metrics(zero), "simulator_failed": zero},
        )

    def step(self, model: mjx.Model, state: EnvState, action: jax.Array) -> EnvState:
        """One step; a step whose simulation fails MuJoCo's stability test in any substep ends the episode as a
        simulator failure (see :func:`simulator_failed`): the state before it, no reward,
        ``metrics["simulator_failed"] = 1``."""
        before = state.physics
        simulated, failed = self.simulate(model, before, action)
        after = jax.tree.map(lambda b, a: jnp.where(failed, b, a), before, simulated)
        reward, terminated, metrics = self.reward_and_termination(before, after, action)
        reward = jnp.where(failed, jnp.zeros_like(reward), reward)
        steps = state.steps + 1
        terminated = (terminated | failed).astype(reward.dtype)
        metrics = {**metrics, "simulator_failed": failed.astype(reward.dtype)}
        truncated = ((steps >= self.max_steps) & (terminated == 0)).astype(reward.dtype)
        return EnvState(
            physics=after,
            obs=self.observe(after),
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            steps=steps,
            metrics=metrics,
        )

    def simulate(self, model: mjx.Model, data: mjx.Data, action: jax.Array) -> tuple[mjx.Data, jax.Array]:
        """``frame_skip`` simulator steps with ``ctrl = action`` (MuJoCo clamps it to ``ctrlrange``), and ``[]``
        bool whether any of them failed :func:`simulator_failed` (MuJoCo checks every one)."""
        data = data.replace(ctrl=action.astype(data.ctrl.dtype))
        step = traced_once(self, MJX_STEP_NAME, self.physics_step)

        def substep(_, carry):
            stepped = step(model, carry[0])
            return stepped, carry[1] | simulator_failed(stepped)

        return jax.lax.fori_loop(0, self.spec.frame_skip, substep, (data, jnp.zeros((), bool)))

    def state_vector(self, state: EnvState) -> jax.Array:
        return jnp.concatenate([state.physics.qpos, state.physics.qvel])

    def observe(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def reward_and_termination(self, before: mjx.Data, after: mjx.Data, action: jax.Array):
        raise NotImplementedError

    def zero_metrics(self, zero: jax.Array) -> dict:
        return {}


class _Locomotion(MjxTask):
    """Forward-running tasks: reward = forward velocity (+ healthy bonus) − control cost; x is not observed."""

    ctrl_cost_weight = 1e-3
    healthy_reward = 1.0
    clip_qvel = True

    def observe(self, data):
        qvel = jnp.clip(data.qvel, -10.0, 10.0) if self.clip_qvel else data.qvel
        return jnp.concatenate([data.qpos[1:], qvel])

    def is_healthy(self, data) -> jax.Array:
        raise NotImplementedError

    def reward_and_termination(self, before, after, action):
        x_velocity = (after.qpos[0] - before.qpos[0]) / self.dt
        ctrl_cost = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        healthy = self.is_healthy(after)
        survive = self.healthy_reward * healthy.astype(x_velocity.dtype)
        reward = x_velocity + survive - ctrl_cost
        metrics = {
            "x_position": after.qpos[0],
            "x_velocity": x_velocity,
            "reward_forward": x_velocity,
            "reward_ctrl": -ctrl_cost,
            "reward_survive": survive,
        }
        return reward, ~healthy, metrics

    def zero_metrics(self, zero):
        return {k: zero for k in ("x_position", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive")}


def _between(x, lo, hi):
    return (lo < x) & (x < hi)


def _paper_sets(bodies, joints, extra_densities=(), one_d=True) -> dict[str, tuple[str, ...]]:
    """The paper's Table 1 for a locomotion task: ``1d`` torso density, ``2d`` + ground friction, ``high`` every
    density, armature and damping plus the ground friction."""
    high = (
        *(f"{b}.density" for b in (*bodies, *extra_densities)),
        *(f"{j}.armature" for j in joints),
        *(f"{j}.damping" for j in joints),
        "ground.friction",
    )
    sets = {"1d": ("torso.density",)} if one_d else {}
    return {**sets, "2d": ("torso.density", "ground.friction"), "high": high}


_HOPPER_BODIES = ("torso", "thigh", "leg", "foot")
_HOPPER_JOINTS = ("thigh_joint", "leg_joint", "foot_joint")


class Hopper(_Locomotion):
    name = "hopper"
    obs_size = 11
    spec = GymSpec(
        xml="hopper.xml",
        frame_skip=4,
        reset_noise=5e-3,
        params=TaskParams(
            bodies=_HOPPER_BODIES,
            joints=_HOPPER_JOINTS,
            ground_geom="floor",
            foot_geoms=("foot_geom",),
            sets=_paper_sets(_HOPPER_BODIES, _HOPPER_JOINTS),
        ),
    )

    def is_healthy(self, data):
        z, angle = data.qpos[1], data.qpos[2]
        state = jnp.concatenate([data.qpos[2:], data.qvel])
        return jnp.all(_between(state, -100.0, 100.0)) & (z > 0.7) & _between(angle, -0.2, 0.2)


_WALKER_BODIES = ("torso", "thigh", "leg", "foot", "thigh_left", "leg_left", "foot_left")
_WALKER_JOINTS = ("thigh_joint", "leg_joint", "foot_joint", "thigh_left_joint", "leg_left_joint", "foot_left_joint")


class Walker2d(_Locomotion):
    name = "walker2d"
    obs_size = 17
    spec = GymSpec(
        xml="walker2d_v5.xml",
        frame_skip=4,
        reset_noise=5e-3,
        params=TaskParams(
            bodies=_WALKER_BODIES,
            joints=_WALKER_JOINTS,
            ground_geom="floor",
            foot_geoms=("foot_geom", "foot_left_geom"),
            sets=_paper_sets(_WALKER_BODIES, _WALKER_JOINTS),
        ),
    )

    def is_healthy(self, data):
        return _between(data.qpos[1], 0.8, 2.0) & _between(data.qpos[2], -1.0, 1.0)


_CHEETAH_BODIES = ("torso", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
_CHEETAH_JOINTS = ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")


class HalfCheetah(_Locomotion):
    """No termination; the torso body carries two geoms, so its head has a density of its own (8 densities)."""

    name = "halfcheetah"
    obs_size = 17
    ctrl_cost_weight = 0.1
    healthy_reward = 0.0
    clip_qvel = False
    spec = GymSpec(
        xml="half_cheetah.xml",
        frame_skip=5,
        reset_noise=0.1,
        qvel_noise_normal=True,
        params=TaskParams(
            bodies=_CHEETAH_BODIES,
            joints=_CHEETAH_JOINTS,
            ground_geom="floor",
            foot_geoms=("bfoot", "ffoot"),
            geom_densities=("head",),
            sets=_paper_sets(_CHEETAH_BODIES, _CHEETAH_JOINTS, extra_densities=("head",), one_d=False),
        ),
    )

    def is_healthy(self, data):
        return jnp.ones((), bool)

    def reward_and_termination(self, before, after, action):
        reward, _, metrics = super().reward_and_termination(before, after, action)
        metrics = {k: v for k, v in metrics.items() if k != "reward_survive"}
        return reward, jnp.zeros((), bool), metrics

    def zero_metrics(self, zero):
        return {k: zero for k in ("x_position", "x_velocity", "reward_forward", "reward_ctrl")}


class InvertedPendulum(MjxTask):
    """Reward 1 per step while ``|pole angle| ≤ 0.2``; the terminating step earns 0 (Gymnasium v5)."""

    name = "inverted_pendulum"
    obs_size = 4
    spec = GymSpec(
        xml="inverted_pendulum.xml",
        frame_skip=2,
        reset_noise=0.01,
        params=TaskParams(
            bodies=("cart", "pole"), joints=("slider", "hinge"), pole_geom="cpole", sets={"1d": ("pole.length",)}
        ),
    )

    def observe(self, data):
        return jnp.concatenate([data.qpos, data.qvel])

    def reward_and_termination(self, before, after, action):
        obs = self.observe(after)
        terminated = ~jnp.all(jnp.isfinite(obs)) | (jnp.abs(obs[1]) > 0.2)
        reward = (~terminated).astype(obs.dtype)
        return reward, terminated, {"reward_survive": reward}

    def zero_metrics(self, zero):
        return {"reward_survive": zero}
