"""Independent CPU MuJoCo references for the MJX tasks.

``compiled_model`` builds the model MuJoCo's own compiler makes for given parameter values by editing the XML
spec (densities, fromto, damping, armature, friction) and compiling: mass, inertia and every derived constant are
then MuJoCo's, not ours. ``rollout`` steps it on the CPU the way Gymnasium's ``MujocoEnv`` does.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from wr2l_jax.envs.mjx_tasks import ASSETS, set_profile


def compiled_model(task, values: dict[str, float]) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(os.path.join(ASSETS, task.spec.xml))
    base = task.mj_model
    # Densities are set explicitly so that settotalmass (HalfCheetah) cannot rescale the perturbed masses.
    spec.compiler.settotalmass = -1
    density = {}
    for b in range(1, base.nbody):
        bname = mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_BODY, b)
        for g in range(base.ngeom):
            if base.geom_bodyid[g] == b:
                density[mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_GEOM, g)] = (bname, None)
    ref = {e.name: e.reference for e in task.param_spec.entries}
    geom_density = {}
    for gname, (bname, _) in density.items():
        key = f"{gname}.density" if f"{gname}.density" in ref and gname != bname else f"{bname}.density"
        rho = values.get(key, ref[key])
        if f"{bname}.mass" in values:
            rho = ref[key] * values[f"{bname}.mass"] / ref[f"{bname}.mass"]
        geom_density[gname] = rho
    friction_factor = values.get("ground.friction", 1.0) / ref.get("ground.friction", 1.0)
    for geom in spec.geoms:
        if geom.name in geom_density:
            geom.density = geom_density[geom.name]
        geom.friction[0] = geom.friction[0] * friction_factor
        if "pole.length" in values and geom.name == task.spec.params.pole_geom:
            start, end = np.array(geom.fromto[:3]), np.array(geom.fromto[3:])
            end = start + (end - start) * values["pole.length"] / ref["pole.length"]
            geom.fromto = np.concatenate([start, end])
    for joint in spec.joints:
        if f"{joint.name}.damping" in values:
            joint.damping = [values[f"{joint.name}.damping"], *joint.damping[1:]]
        if f"{joint.name}.armature" in values:
            joint.armature = values[f"{joint.name}.armature"]
    return set_profile(spec.compile(), task.profile)


def rollout(model: mujoco.MjModel, qpos, qvel, actions, frame_skip: int) -> np.ndarray:
    """``[T, nq + nv]`` states after each action, stepped as Gymnasium's ``do_simulation``."""
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    out = []
    for a in actions:
        data.ctrl[:] = a
        mujoco.mj_step(model, data, nstep=frame_skip)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(out)
