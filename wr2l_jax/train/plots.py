"""PNG plots of a run: learning curves and the adversary's trajectory of φ."""

from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_run(rows: Sequence[dict], names: Sequence[str], phi0: Sequence[float], out_dir: str) -> list[str]:
    """Write ``curves.png`` (returns, W, entropy against env steps) and ``phi.png`` (φ / φ0 per parameter)."""
    if not rows:
        return []
    steps = np.array([r["env_steps"] for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    axes[0].plot(steps, [r["return_nominal"] for r in rows], label="at φ0")
    axes[0].plot(steps, [r["return_worst"] for r in rows], label="at the worst case")
    axes[0].plot(steps, [r["episode_return"] for r in rows], label="training episodes", alpha=0.6)
    axes[0].set(title="return", xlabel="PPO env steps")
    axes[0].legend()
    axes[1].plot(steps, [r["wasserstein_measured"] for r in rows], label="measured on the bucket")
    axes[1].plot(steps, [r["wasserstein_model"] for r in rows], label="½ xᵀH0x (Phase I's model)", ls="--")
    epsilons = {r.get("epsilon") for r in rows} - {None}
    for eps in epsilons:
        axes[1].axhline(eps, color="grey", lw=0.8, ls=":", label=f"ε = {eps:g}")
    axes[1].set(title="W(φ) at the worst case", xlabel="PPO env steps")
    axes[1].legend(fontsize=7)
    axes[2].plot(steps, [r["entropy"] for r in rows])
    axes[2].set(title="policy entropy", xlabel="PPO env steps")
    fig.tight_layout()
    curves = os.path.join(out_dir, "curves.png")
    fig.savefig(curves, dpi=110)
    plt.close(fig)

    phi = np.array([r["phi"] for r in rows])
    phi0 = np.asarray(phi0, dtype=float)
    scale = np.where(phi0 != 0, phi0, 1.0)  # a zero reference is drawn as φ itself
    fig, ax = plt.subplots(figsize=(7, 4))
    outer = [r["outer"] for r in rows]
    for i, name in enumerate(names):
        ax.plot(outer, phi[:, i] / scale[i], label=name)
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax.set(title="worst-case φ relative to φ0", xlabel="outer iteration", ylabel="φ / φ0")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    phi_path = os.path.join(out_dir, "phi.png")
    fig.savefig(phi_path, dpi=110)
    plt.close(fig)
    return [curves, phi_path]
