"""H0 two ways on every task's parameter sets: the exact Gauss–Newton matrix against the paper's zero-order estimate.

    python experiments/h0_compare.py --out docs/results                      # every task, 1d / 2d / high
    python experiments/h0_compare.py --tasks cartpole inverted_pendulum --samples 1024 --bucket 16 16

For each (task, set), on the bucket of the ``paper`` preset (or ``--bucket ENVS STEPS``) at φ0 with raw state
scale: H0 by ``gauss_newton`` (forward-mode Jacobian of the successors) and by ``zero_order`` (Prop. 2, ``--samples``
perturbations at σ = ``--sigma``, made positive definite as the trainer does), each timed (compile and run
separately). Reported: both spectra, the relative Frobenius difference, how many eigenvalues the floor raised, and
what the estimated ball means under the exact H0: on the boundary ``½ xᵀH_zo x = ε`` the exact W ranges over
``ε · [λ_min, λ_max]`` of ``H_zo^{-½} H_gn H_zo^{-½}`` (1 is the intended ball). ``eps_25`` is the ε whose ball
reaches ±25 % of the set's first parameter alone (``½ · H_gn[0, 0] · 0.25²``), a reach-based calibration (the
presets do not use it yet).
Writes ``h0_compare.json`` and ``h0_compare.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from wr2l_jax import compile_cache
from wr2l_jax.envs import TASK_NAMES, make
from wr2l_jax.estimators import make_positive_definite
from wr2l_jax.train.config import preset
from wr2l_jax.train.trainer import make_train


def _timed(fn, *args):
    """``(value, compile_s, run_s)`` of ``jax.jit(fn)(*args)``."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    value = jax.block_until_ready(compiled(*args))
    return value, compile_s, time.perf_counter() - t0


def compare(task_name: str, set_name: str, samples: int, sigma: float, bucket: tuple[int, int] | None) -> dict:
    config = preset(task_name, "paper", params=set_name)
    wr2l = dataclasses.replace(config.wr2l, hessian_samples=samples, hessian_sigma=sigma, state_scale="raw")
    if bucket is not None:
        wr2l = dataclasses.replace(wr2l, bucket_envs=bucket[0], bucket_steps=bucket[1])
    trainer = make_train(dataclasses.replace(config, wr2l=wr2l))
    k_bucket, k_hessian = jax.random.split(jax.random.PRNGKey(0))
    data = jax.jit(trainer.collect_bucket)(k_bucket)
    exact, gn_compile, gn_run = _timed(lambda b: trainer.hessian(b, k_hessian), data)
    zo_trainer = make_train(dataclasses.replace(config, wr2l=dataclasses.replace(wr2l, hessian="zero_order")))
    estimate, zo_compile, zo_run = _timed(lambda b: zo_trainer.hessian(b, k_hessian), data)
    exact, estimate = np.asarray(exact, np.float64), np.asarray(estimate, np.float64)
    pd = make_positive_definite(jnp.asarray(estimate, jnp.float32))
    h_zo = np.asarray(pd.matrix, np.float64)
    vals, vecs = np.linalg.eigh(h_zo)
    root_inv = (vecs / np.sqrt(vals)) @ vecs.T
    ratio = np.linalg.eigvalsh(root_inv @ exact @ root_inv)
    names = trainer.parameterization.names
    return {
        "task": task_name,
        "set": set_name,
        "d": len(names),
        "params": list(names),
        "bucket": [wr2l.bucket_envs, wr2l.bucket_steps],
        "samples": samples,
        "sigma": sigma,
        "eig_gauss_newton": np.linalg.eigvalsh(exact).tolist(),
        "eig_zero_order": np.linalg.eigvalsh(estimate).tolist(),
        "relative_difference": float(np.linalg.norm(estimate - exact) / np.linalg.norm(exact)),
        "zero_order_floored": int(pd.num_floored),
        "true_w_on_zero_order_boundary": [float(ratio.min()), float(ratio.max())],
        "gauss_newton_s": {"compile": gn_compile, "run": gn_run},
        "zero_order_s": {"compile": zo_compile, "run": zo_run},
        "eps_25": float(0.5 * exact[0, 0] * 0.25**2),
    }


def markdown(rows: list[dict], device: str) -> str:
    lines = [
        "# H0: exact Gauss–Newton vs the zero-order estimate (Prop. 2)\n",
        f"Device: {device}. Raw state scale; bucket and samples per row; σ = {rows[0]['sigma']:g}. "
        "`true W on the estimate's boundary` is the range of the exact W (in units of ε) where the estimated "
        "ball says W = ε (1 is the intended ball). `eps_25`: the ε whose ball reaches ±25 % of the first "
        "parameter alone.\n",
        "| task | set | d | bucket | samples | λ range (GN) | λ range (ZO) | rel. diff. | ZO floored | true W on "
        "the ZO boundary (×ε) | GN compile / run s | ZO compile / run s | eps_25 |",
        "|---|---|---:|---|---:|---|---|---:|---:|---|---|---|---:|",
    ]
    for r in rows:
        gn, zo = r["eig_gauss_newton"], r["eig_zero_order"]
        lo, hi = r["true_w_on_zero_order_boundary"]
        lines.append(
            f"| {r['task']} | {r['set']} | {r['d']} | {r['bucket'][0]}×{r['bucket'][1]} | {r['samples']} | "
            f"{gn[0]:.3g} – {gn[-1]:.3g} | {zo[0]:.3g} – {zo[-1]:.3g} | {r['relative_difference']:.3f} | "
            f"{r['zero_order_floored']} | {lo:.3g} – {hi:.3g} | {r['gauss_newton_s']['compile']:.1f} / "
            f"{r['gauss_newton_s']['run']:.3f} | {r['zero_order_s']['compile']:.1f} / {r['zero_order_s']['run']:.3f}"
            f" | {r['eps_25']:.4g} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=[t for t in TASK_NAMES if t != "cartpole_discrete"])
    parser.add_argument("--sets", nargs="+", default=["1d", "2d", "high"])
    parser.add_argument("--samples", type=int, default=4096)
    parser.add_argument("--sigma", type=float, default=0.05)
    parser.add_argument("--bucket", type=int, nargs=2, default=None, metavar=("ENVS", "STEPS"))
    parser.add_argument("--out", default=os.environ.get("OUT", "."))
    args = parser.parse_args()
    compile_cache.enable()
    os.makedirs(args.out, exist_ok=True)
    device = jax.devices()[0].device_kind
    rows, seen = [], set()
    for task_name in args.tasks:
        sets = make(task_name).param_spec.sets
        for set_name in args.sets:
            names = sets.get(set_name)
            if names is None or (task_name, names) in seen:  # a task without the set, or one equal to another
                continue
            seen.add((task_name, names))
            rows.append(compare(task_name, set_name, args.samples, args.sigma, args.bucket))
            r = rows[-1]
            print(
                f"{task_name:18s} {set_name:5s} d={r['d']:2d}  rel. diff {r['relative_difference']:.3f}  "
                f"true W on ZO boundary {r['true_w_on_zero_order_boundary'][0]:.3g}–"
                f"{r['true_w_on_zero_order_boundary'][1]:.3g} ε  eps_25 {r['eps_25']:.4g}",
                flush=True,
            )
            with open(os.path.join(args.out, "h0_compare.json"), "w") as f:
                json.dump({"device": device, "jax": jax.__version__, "rows": rows}, f, indent=2)
            with open(os.path.join(args.out, "h0_compare.md"), "w") as f:
                f.write(markdown(rows, device))


if __name__ == "__main__":
    main()
