"""Physical parameters of MJX models: writing φ into an ``mjx.Model`` the way MuJoCo's compiler would.

MuJoCo derives a body's mass, centre of mass and inertia from its geoms (``inertiafromgeom``) and, in
``mj_setConst``, constants that the simulator reads later (``body_subtreemass``, ``body_invweight0``,
``dof_invweight0``; the last two set the softness of contacts and joint limits). MJX has no ``mj_setConst``, so
changing ``body_mass`` alone would leave contacts behaving as for the old masses (mujoco issue #1607). This module
recomputes all of them in JAX so that :func:`apply` is pure, differentiable and vmappable over φ, and the dynamics
match CPU MuJoCo compiled with the same parameters.

Quantities (see :func:`build_spec`):
  ``<b>.density`` (kg/m³) sets the density of body ``b``'s geoms (of one geom where a body has several, named
  after the geom); ``<b>.mass`` (kg) scales every geom of body ``b`` to that total mass; ``<j>.damping`` and
  ``<j>.armature`` set a joint's; ``ground.friction`` sets the sliding friction of the foot–ground contact and
  scales every geom's sliding friction by the same factor (MuJoCo takes the larger of two geoms' frictions, so
  scaling only the floor would not bind at a foot of higher friction); ``pole.length`` (m) stretches a capsule
  along its axis away from the end nearer the body origin (the hinge), its mass and inertia following at
  constant density.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wr2l_jax.envs._mjx import mjx
from wr2l_jax.envs.params import ParamEntry, ParamSpec


@dataclasses.dataclass(frozen=True)
class GeomMass:
    """Static mass description of one capsule geom of the base model (body frame).

    ``radius`` and ``half_length`` define the capsule, ``pos`` ``[3]`` and ``quat`` ``[4]`` its frame in the body,
    ``density`` its base density.
    """

    geom_id: int
    body_id: int
    radius: float
    half_length: float
    pos: np.ndarray
    quat: np.ndarray
    density: float


def capsule_volume(radius, half_length):
    """Volume of a capsule with ``radius`` and cylinder ``half_length`` (m³)."""
    return jnp.pi * radius**2 * (4.0 / 3.0 * radius + 2.0 * half_length)


def capsule_unit_inertia(radius, half_length):
    """``[3]`` principal inertia per unit density of a capsule about its centre, axis along local z (MuJoCo's)."""
    height = 2.0 * half_length
    sphere = 4.0 / 3.0 * jnp.pi * radius**3
    cylinder = jnp.pi * radius**2 * height
    across = cylinder * (3 * radius**2 + height**2) / 12 + sphere * (
        2 * radius**2 / 5 + height**2 / 4 + 3 * height * radius / 8
    )
    along = cylinder * radius**2 / 2 + sphere * 2 * radius**2 / 5
    return jnp.stack([across, across, along])


def _quat_to_mat(q) -> np.ndarray:
    """``[3, 3]`` rotation of a static unit quaternion (w, x, y, z), computed on the host."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=np.float64))
    return mat.reshape(3, 3)


def _mat_to_quat(r):
    """Unit quaternion (w, x, y, z) of a proper rotation matrix (Shepperd's method, branch-free via argmax)."""
    tr = jnp.trace(r)
    cands = jnp.array(
        [
            [1 + tr, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]],
            [r[2, 1] - r[1, 2], 1 + 2 * r[0, 0] - tr, r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]],
            [r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 + 2 * r[1, 1] - tr, r[1, 2] + r[2, 1]],
            [r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 + 2 * r[2, 2] - tr],
        ]
    )
    q = cands[jnp.argmax(jnp.array([1 + tr, 1 + 2 * r[0, 0] - tr, 1 + 2 * r[1, 1] - tr, 1 + 2 * r[2, 2] - tr]))]
    return q / jnp.linalg.norm(q)


def geom_masses(mj_model: mujoco.MjModel) -> list[GeomMass]:
    """Mass descriptions of every geom that carries mass, checked against the compiled body masses.

    The base density of each body is its compiled mass over its geoms' volume, which also covers
    ``settotalmass`` (HalfCheetah), where the compiler rescales every density. Only capsules are supported: the
    tasks of this package use nothing else.
    """
    out = []
    for b in range(1, mj_model.nbody):
        ids = [g for g in range(mj_model.ngeom) if mj_model.geom_bodyid[g] == b]
        for g in ids:
            if mj_model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                raise ValueError(f"geom {g} of body {b} is not a capsule; only capsule mass properties are modelled")
        volume = sum(float(capsule_volume(*mj_model.geom_size[g, :2])) for g in ids)
        density = float(mj_model.body_mass[b]) / volume
        out += [
            GeomMass(
                g,
                b,
                *map(float, mj_model.geom_size[g, :2]),
                mj_model.geom_pos[g].copy(),
                mj_model.geom_quat[g].copy(),
                density,
            )
            for g in ids
        ]
    return out


@dataclasses.dataclass(frozen=True)
class TaskParams:
    """Which elements of a model a task exposes, by MuJoCo name."""

    bodies: Sequence[str]
    joints: Sequence[str]
    ground_geom: str | None = None
    foot_geoms: Sequence[str] = ()
    pole_geom: str | None = None
    # Density entries named after a geom instead of its body (a body with several geoms, e.g. HalfCheetah's head).
    geom_densities: Sequence[str] = ()
    sets: Mapping[str, Sequence[str]] = dataclasses.field(default_factory=dict)


_DENSITY_RANGE = (0.01, 100.0)  # relative to the base value: strictly positive, wide enough for any sweep
_JOINT_RANGE_SCALE = 100.0
# MJX in float32 turned hopper NaN within 200 random steps at a ground friction of 1e-3 and below (finite at 2e-3;
# C MuJoCo stayed finite down to 1e-6): a friction the adversary may reach must be one MJX can simulate.
_MIN_FRICTION = 0.01


def _name(m, obj, i):
    return mujoco.mj_id2name(m, obj, i)


def build_spec(task: str, mj_model: mujoco.MjModel, tp: TaskParams) -> ParamSpec:
    """The task's :class:`ParamSpec`; references are read from ``mj_model``, the compiled base model."""
    geoms = {g.geom_id: g for g in geom_masses(mj_model)}
    entries = []
    density_geoms: dict[str, tuple[int, ...]] = {}
    for body in tp.bodies:
        b = _body_id(mj_model, body)
        ids = tuple(
            g
            for g in geoms
            if geoms[g].body_id == b and _name(mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) not in tp.geom_densities
        )
        density_geoms[body] = ids
    for gname in tp.geom_densities:
        density_geoms[gname] = (mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, gname),)
    for name, ids in density_geoms.items():
        rho = geoms[ids[0]].density
        lo, hi = _DENSITY_RANGE
        entries.append(ParamEntry(f"{name}.density", "density", name, "kg/m^3", rho, lo * rho, hi * rho))
    for body in tp.bodies:
        mass = float(mj_model.body_mass[_body_id(mj_model, body)])
        lo, hi = _DENSITY_RANGE
        entries.append(ParamEntry(f"{body}.mass", "mass", body, "kg", mass, lo * mass, hi * mass))
    for joint in tp.joints:
        j = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        if j < 0:
            raise ValueError(f"no joint {joint!r} in {task}")
        dof = mj_model.jnt_dofadr[j]
        slide = mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE
        for quantity, unit, value in (
            ("damping", "N*s/m" if slide else "N*m*s/rad", float(mj_model.dof_damping[dof])),
            ("armature", "kg" if slide else "kg*m^2", float(mj_model.dof_armature[dof])),
        ):
            entries.append(
                ParamEntry(
                    f"{joint}.{quantity}", quantity, joint, unit, value, 0.0, max(_JOINT_RANGE_SCALE * value, 1.0)
                )
            )
    if tp.ground_geom is not None:
        mu = max(float(mj_model.geom_friction[_geom_id(mj_model, g), 0]) for g in (tp.ground_geom, *tp.foot_geoms))
        entries.append(ParamEntry("ground.friction", "friction", "ground", "1", mu, _MIN_FRICTION, 10.0))
    if tp.pole_geom is not None:
        g = geoms[_geom_id(mj_model, tp.pole_geom)]
        length = 2 * g.half_length
        body = _name(mj_model, mujoco.mjtObj.mjOBJ_BODY, g.body_id)
        entries.append(ParamEntry("pole.length", "length", body, "m", length, 0.05, 10.0))
    apply_fn = _make_apply(mj_model, tp, geoms, density_geoms)
    return ParamSpec(
        task=task, entries=tuple(entries), sets={k: tuple(v) for k, v in tp.sets.items()}, apply_fn=apply_fn
    )


def _body_id(m, name):
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if b < 0:
        raise ValueError(f"no body {name!r} in the model")
    return b


def _geom_id(m, name):
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
    if g < 0:
        raise ValueError(f"no geom {name!r} in the model")
    return g


def _make_apply(mj_model, tp: TaskParams, geoms: dict[int, GeomMass], density_geoms):
    """The task's ``apply_fn(model, values) -> model``; all indices static, values traced scalars."""
    foot_friction = (
        max(float(mj_model.geom_friction[_geom_id(mj_model, g), 0]) for g in (tp.ground_geom, *tp.foot_geoms))
        if tp.ground_geom
        else None
    )
    pole_id = _geom_id(mj_model, tp.pole_geom) if tp.pole_geom else None

    def apply_fn(model: mjx.Model, values: Mapping[str, jax.Array]) -> mjx.Model:
        # Per-geom density scale and half length; bodies touched by φ get their mass properties rebuilt.
        scale = {g: 1.0 for g in geoms}
        half = {g: geoms[g].half_length for g in geoms}
        touched: set[int] = set()
        for name, ids in density_geoms.items():
            if f"{name}.density" in values:
                for g in ids:
                    scale[g] = values[f"{name}.density"] / geoms[g].density
                    touched.add(geoms[g].body_id)
        for body in tp.bodies:
            if f"{body}.mass" in values:
                b = _body_id(mj_model, body)
                ratio = values[f"{body}.mass"] / float(mj_model.body_mass[b])
                for g in geoms:
                    if geoms[g].body_id == b:
                        scale[g] = ratio
                touched.add(b)
        if "pole.length" in values:
            half[pole_id] = 0.5 * values["pole.length"]
            touched.add(geoms[pole_id].body_id)
        model = _write_bodies(model, geoms, scale, half, sorted(touched), pole_id)
        model = _write_joints(model, mj_model, tp, values)
        if "ground.friction" in values:
            factor = values["ground.friction"] / foot_friction
            model = model.replace(geom_friction=model.geom_friction.at[:, 0].multiply(factor))
        return recompute_constants(model)

    return apply_fn


def _write_joints(model, mj_model, tp, values):
    damping, armature = model.dof_damping, model.dof_armature
    for joint in tp.joints:
        dof = int(mj_model.jnt_dofadr[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint)])
        if f"{joint}.damping" in values:
            damping = damping.at[dof].set(values[f"{joint}.damping"])
        if f"{joint}.armature" in values:
            armature = armature.at[dof].set(values[f"{joint}.armature"])
    return model.replace(dof_damping=damping, dof_armature=armature)


def _write_bodies(model, geoms, scale, half, bodies, pole_id):
    """Rebuild mass, centre of mass and inertia of ``bodies`` from their geoms (``inertiafromgeom``)."""
    mass, ipos, iquat, inertia = model.body_mass, model.body_ipos, model.body_iquat, model.body_inertia
    geom_size, geom_pos, geom_rbound = model.geom_size, model.geom_pos, model.geom_rbound
    for b in bodies:
        ids = [g for g in geoms if geoms[g].body_id == b]
        parts = []
        for g in ids:
            gm = geoms[g]
            rot = _quat_to_mat(gm.quat)
            pos = jnp.asarray(gm.pos)
            if g == pole_id:
                # Stretch away from the end nearer the body origin, where the hinge sits, keeping the direction.
                axis = rot[:, 2]
                ends = (gm.pos - axis * gm.half_length, gm.pos + axis * gm.half_length)
                toward = -1.0 if np.linalg.norm(ends[0]) <= np.linalg.norm(ends[1]) else 1.0
                anchor = ends[0] if toward < 0 else ends[1]
                pos = jnp.asarray(anchor) - toward * jnp.asarray(axis) * half[g]
                geom_size = geom_size.at[g, 1].set(half[g])
                geom_pos = geom_pos.at[g].set(pos)
                geom_rbound = geom_rbound.at[g].set(gm.radius + half[g])
            rho = gm.density * scale[g]
            parts.append(
                (
                    rho * capsule_volume(gm.radius, half[g]),
                    pos,
                    jnp.asarray(rot),
                    rho * capsule_unit_inertia(gm.radius, half[g]),
                )
            )
        total = sum(p[0] for p in parts)
        com = sum(p[0] * p[1] for p in parts) / total
        if len(parts) == 1:
            # One geom: its own frame is a principal frame, no eigen-decomposition (keeps derivatives smooth).
            _, pos, _, diag = parts[0]
            body_quat, body_diag = jnp.asarray(geoms[ids[0]].quat), diag
        else:
            tensor = sum(
                rot @ jnp.diag(diag) @ rot.T
                + m * (jnp.dot(p - com, p - com) * jnp.eye(3) - jnp.outer(p - com, p - com))
                for m, p, rot, diag in parts
            )
            body_diag, vecs = jnp.linalg.eigh(tensor)
            vecs = vecs * jnp.sign(jnp.linalg.det(vecs))
            body_quat = _mat_to_quat(vecs)
        mass = mass.at[b].set(total)
        ipos = ipos.at[b].set(com)
        iquat = iquat.at[b].set(body_quat)
        inertia = inertia.at[b].set(body_diag)
    return model.replace(
        body_mass=mass,
        body_ipos=ipos,
        body_iquat=iquat,
        body_inertia=inertia,
        geom_size=geom_size,
        geom_pos=geom_pos,
        geom_rbound=geom_rbound,
    )


def recompute_constants(model: mjx.Model) -> mjx.Model:
    """What ``mj_setConst`` recomputes and MJX reads: ``body_subtreemass``, ``body_invweight0``, ``dof_invweight0``.

    Evaluated at ``qpos0`` as MuJoCo does: ``dof_invweight0`` is the diagonal of ``M⁻¹`` (averaged over the
    translational and rotational blocks of free joints and over ball joints); ``body_invweight0`` is the mean
    diagonal of ``J M⁻¹ Jᵀ`` for the translational and rotational Jacobians at each body's centre of mass.
    """
    nbody = model.nbody
    parent = np.asarray(model.body_parentid)
    in_subtree = np.eye(nbody)
    for b in range(nbody - 1, 0, -1):
        in_subtree[parent[b]] += in_subtree[b]
    subtreemass = jnp.asarray(in_subtree) @ model.body_mass

    data = mjx.make_data(model)
    data = mjx.kinematics(model, data)
    data = mjx.com_pos(model, data)
    data = mjx.crb(model, data)
    minv = jnp.linalg.inv(mjx.full_m(model, data))

    dof_invweight0 = jnp.asarray(_dof_averaging(model)) @ jnp.diag(minv)

    def body_weights(b):
        jacp, jacr = mjx.jac(model, data, data.xipos[b], b)
        return jnp.stack([jnp.trace(jacp.T @ minv @ jacp), jnp.trace(jacr.T @ minv @ jacr)]) / 3.0

    weights = jax.vmap(body_weights)(jnp.arange(nbody))
    static = np.asarray(model.body_weldid) == 0
    body_invweight0 = jnp.where(static[:, None], 0.0, weights)
    return model.replace(body_subtreemass=subtreemass, body_invweight0=body_invweight0, dof_invweight0=dof_invweight0)


def _dof_averaging(model) -> np.ndarray:
    """``[nv, nv]`` matrix averaging ``diag(M⁻¹)`` within free-joint and ball-joint blocks, as MuJoCo does."""
    nv = model.nv
    avg = np.eye(nv)
    for j in range(model.njnt):
        adr = int(model.jnt_dofadr[j])
        jtype = int(model.jnt_type[j])
        blocks = {int(mujoco.mjtJoint.mjJNT_FREE): [(0, 3), (3, 6)], int(mujoco.mjtJoint.mjJNT_BALL): [(0, 3)]}
        for lo, hi in blocks.get(jtype, []):
            idx = np.arange(adr + lo, adr + hi)
            avg[np.ix_(idx, idx)] = 1.0 / len(idx)
    return avg
