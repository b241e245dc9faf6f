"""A quick check that the installed stack works: every task builds, resets and steps, and MJX agrees with CPU MuJoCo.

    python -m wr2l_jax.stack_check            # seconds per task; exit status 1 with a message naming what broke

It exists because a dependency break (mujoco and mujoco-mjx released in lockstep, installed out of step) makes
every MJX task fail in ``mjx.put_model``; CI runs this before the test suite so such a break fails in a minute with
a clear message, and ``make check-latest`` runs it against the newest versions ``pyproject.toml`` admits.

It prints the installed versions, then builds every task at φ0 (``mjx.put_model``: where an out-of-step pair
breaks; seconds), then resets and steps the tasks named by ``--step`` (default: all) under ``jit`` with a zero
action, and for the MJX tasks takes the same step with CPU MuJoCo from the same state: the two ``qpos, qvel`` must
agree to ``TOLERANCE``. Compiling an MJX step is most of the time (about a minute per MJX task on one CPU core),
so CI steps one MJX task and leaves the rest to the suite.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from importlib import metadata

from wr2l_jax.tasks import TASK_NAMES

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-core", "mujoco-mjx", "brax", "flax", "optax", "gymnasium")
TOLERANCE = 1e-3  # max |MJX − CPU MuJoCo| of qpos, qvel after one env step from φ0's reset state (float32)


def installed_versions() -> dict[str, str]:
    """``{package: version}`` of :data:`PACKAGES` (``"missing"`` where one is not installed)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


def _cpu_step_gap(task, start, after) -> float:
    """max |qpos, qvel| difference between the MJX task's env step ``start -> after`` and CPU MuJoCo's step from
    ``start``."""
    import mujoco
    import numpy as np

    m = task.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(start.physics.qpos)
    d.qvel[:] = np.asarray(start.physics.qvel)
    mujoco.mj_forward(m, d)
    d.ctrl[:] = 0.0
    mujoco.mj_step(m, d, nstep=task.spec.frame_skip)
    return float(np.max(np.abs(np.concatenate([d.qpos, d.qvel]) - np.asarray(task.state_vector(after)))))


def build_task(name: str):
    """The task ``name`` at φ0 with its MJX model on the device (raises where the stack is broken)."""
    import jax

    from wr2l_jax.envs import make

    task = make(name)
    jax.block_until_ready(task.base_model)
    return task


def step_task(task) -> str:
    """Reset and step ``task`` at φ0; a one-line report. Raises on a non-finite step or a gap to CPU MuJoCo."""
    import jax
    import jax.numpy as jnp

    name = task.name

    @jax.jit  # one program per task: compiling it is most of the check's time
    def reset_and_step(model, key):
        start = task.reset(model, key)
        return start, task.step(model, start, jnp.zeros(task.action_size))

    start, after = reset_and_step(task.base_model, jax.random.PRNGKey(0))
    if not bool(jnp.all(jnp.isfinite(after.obs))):
        raise RuntimeError(f"{name}: the first step's observation is not finite: {after.obs}")
    line = f"obs {tuple(after.obs.shape)}, reward {float(after.reward):.4f}"
    if hasattr(task, "mj_model"):
        gap = _cpu_step_gap(task, start, after)
        if not gap <= TOLERANCE:
            raise RuntimeError(f"{name}: MJX and CPU MuJoCo differ by {gap:.3g} after one step (allowed {TOLERANCE})")
        line += f", MJX vs CPU MuJoCo {gap:.1e}"
    return line


def _attempt(label: str, check, failed: list[str]):
    """``check()``'s result, its line printed with the seconds it took; None (and ``label`` in ``failed``) if it
    raised: every failure is reported, then the check fails as a whole."""
    start = time.perf_counter()
    try:
        result = check()
    except Exception as err:
        failed.append(label.split()[-1])
        print(f"FAIL {label}: {type(err).__name__}: {err}", flush=True)
        traceback.print_exc(limit=-3)
        return None
    detail = f": {result}" if isinstance(result, str) else ""
    print(f"ok   {label}{detail} ({time.perf_counter() - start:.1f} s)", flush=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m wr2l_jax.stack_check", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--step",
        nargs="*",
        choices=TASK_NAMES,
        default=list(TASK_NAMES),
        metavar="TASK",
        help=f"the tasks to reset and step after building all (default: all of {', '.join(TASK_NAMES)})",
    )
    args = parser.parse_args(argv)
    print("stack: " + ", ".join(f"{k} {v}" for k, v in installed_versions().items()), flush=True)
    failed, built = [], {}
    for name in TASK_NAMES:
        report = _attempt(f"build {name}", lambda n=name: build_task(n), failed)
        if report is not None:
            built[name] = report
    for name in args.step:
        if name in built:
            _attempt(f"step  {name}", lambda n=name: step_task(built[n]), failed)
    if failed:
        print(
            f"stack check failed for {', '.join(dict.fromkeys(failed))}: the installed versions above do not work "
            "together (install from the lock: `make install`; see README, Install)",
            file=sys.stderr,
        )
        return 1
    print("stack check passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
