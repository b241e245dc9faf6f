"""A trained policy outside the project: numpy arrays in one ``.npz`` and the class that runs them.

This module imports numpy alone, so a policy runs where neither JAX nor this package's other modules are
installed (copy this file beside the ``.npz``)::

    policy = NumpyPolicy.load("policy.npz")
    action = policy(obs)            # [obs_size] or [N, obs_size] -> the deterministic action
    policy.meta["gym_id"]           # e.g. "InvertedPendulum-v5": the Gymnasium environment it drives

The file holds ``actor.<i>.kernel`` / ``actor.<i>.bias`` (and ``critic.<i>...``) per dense layer in call order,
``log_std`` (Gaussian actors), ``obs_mean`` / ``obs_var`` (when observations are normalised) and ``metadata``: a JSON
string with everything else needed to use them (layer sizes, activation, action bounds, normalisation ε and clip)
and where the policy came from (task, φ0 overrides, solver profile, run).
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

FORMAT = "wr2l_jax.policy"
VERSION = 1

Layers = tuple[tuple[np.ndarray, np.ndarray], ...]  # ((kernel [in, out], bias [out]), ...) in call order


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _swish(x: np.ndarray) -> np.ndarray:
    return x / (1 + np.exp(-x))


# flax.linen's functions of the same names (wr2l_jax.ppo.networks).
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0), "elu": _elu, "swish": _swish}


def mlp(layers: Layers, activation: str, x: np.ndarray) -> np.ndarray:
    """``[..., in] -> [..., out]``: ``activation`` after every dense layer but the last."""
    act = ACTIVATIONS[activation]
    for w, b in layers[:-1]:
        x = act(x @ w + b)
    w, b = layers[-1]
    return x @ w + b


@dataclasses.dataclass(frozen=True)
class NumpyPolicy:
    """The PPO actor-critic of :mod:`wr2l_jax.ppo.networks` in float32 numpy.

    Attributes:
      actor, critic: dense layers; the actor outputs the Gaussian mean ``[A]`` or the logits ``[num_actions]``.
      activation: one of :data:`ACTIVATIONS`, between layers.
      discrete: categorical actor (actions are int indices) instead of a Gaussian one.
      log_std: ``[A]`` state-independent log-std of the Gaussian actor (``None`` when discrete).
      obs_mean, obs_var: ``[obs_size]`` running statistics; ``None`` when observations enter unnormalised.
      obs_eps, obs_clip: ``(obs - mean) / sqrt(var + obs_eps)`` is clipped to ``±obs_clip``.
      action_low, action_high: ``[A]`` the box a Gaussian action is clipped to.
      meta: where the policy came from and what it drives (task, gym_id, phi0, profile, run, ...).
    """

    actor: Layers
    critic: Layers
    activation: str
    discrete: bool
    log_std: np.ndarray | None
    obs_mean: np.ndarray | None
    obs_var: np.ndarray | None
    obs_eps: float
    obs_clip: float
    action_low: np.ndarray
    action_high: np.ndarray
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation = {self.activation!r}; allowed: {', '.join(ACTIVATIONS)}")

    def _input(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if self.obs_mean is None:
            return obs
        return np.clip(
            (obs - self.obs_mean) / np.sqrt(self.obs_var + np.float32(self.obs_eps)), -self.obs_clip, self.obs_clip
        )

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """``[..., obs_size]`` -> environment actions: the policy's mode (``rng`` None) or a Gaussian sample.

        Gaussian: ``[..., A]`` float32, clipped to the action box; categorical: ``[...]`` int32 indices (mode only).
        """
        out = mlp(self.actor, self.activation, self._input(obs))
        if self.discrete:
            if rng is not None:
                raise ValueError("a categorical NumpyPolicy acts by its mode only; allowed: rng=None")
            return np.argmax(out, axis=-1).astype(np.int32)
        if rng is not None:
            out = out + np.exp(self.log_std) * rng.standard_normal(out.shape, dtype=np.float32)
        return np.clip(out, self.action_low, self.action_high)

    __call__ = act

    def value(self, obs: np.ndarray) -> np.ndarray:
        """``[...]`` critic values of ``[..., obs_size]`` observations."""
        return mlp(self.critic, self.activation, self._input(obs))[..., 0]

    def metadata(self) -> dict[str, Any]:
        """The file's JSON entry: format, ``policy`` (how to use the arrays), then :attr:`meta`."""
        sizes = lambda layers: [int(layers[0][0].shape[0]), *(int(b.shape[0]) for _, b in layers)]
        policy = {
            "actor_layers": sizes(self.actor),
            "critic_layers": sizes(self.critic),
            "activation": self.activation,
            "discrete": self.discrete,
            "normalize_obs": self.obs_mean is not None,
            "obs_eps": self.obs_eps,
            "obs_clip": self.obs_clip,
            "action_low": self.action_low.tolist(),
            "action_high": self.action_high.tolist(),
            "deterministic_action": "the actor's mode (the Gaussian mean, or the argmax of the logits); a Gaussian "
            "action is then clipped to [action_low, action_high]",
        }
        return {"format": FORMAT, "version": VERSION, "policy": policy, **self.meta}

    def save(self, path: str) -> None:
        """Write the ``.npz`` described in the module docstring."""
        arrays = {
            f"{net}.{i}.{part}": value
            for net, layers in (("actor", self.actor), ("critic", self.critic))
            for i, layer in enumerate(layers)
            for part, value in zip(("kernel", "bias"), layer, strict=True)
        }
        optional = {"log_std": self.log_std, "obs_mean": self.obs_mean, "obs_var": self.obs_var}
        arrays.update({k: v for k, v in optional.items() if v is not None})
        with open(path, "wb") as f:  # a file object: np.savez would append ".npz" to any other name
            np.savez(f, metadata=np.array(json.dumps(self.metadata())), **arrays)

    @classmethod
    def load(cls, path: str) -> NumpyPolicy:
        """The policy saved by :meth:`save` (no pickle: the file holds plain arrays and a JSON string)."""
        try:
            with np.load(path, allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except (OSError, ValueError, zipfile.BadZipFile) as err:
            raise ValueError(
                f"cannot read a policy from {path}: {err}; allowed: a file written by `wr2l export`"
            ) from None
        meta = json.loads(str(arrays.pop("metadata", "{}")))
        if meta.pop("format", None) != FORMAT or meta.pop("version", None) != VERSION:
            raise ValueError(
                f"{path} is not a {FORMAT} file of version {VERSION}; allowed: a file written by `wr2l export`"
            )
        p = meta.pop("policy")
        return cls(
            actor=_layers(arrays, "actor"),
            critic=_layers(arrays, "critic"),
            activation=p["activation"],
            discrete=p["discrete"],
            log_std=arrays.get("log_std"),
            obs_mean=arrays.get("obs_mean"),
            obs_var=arrays.get("obs_var"),
            obs_eps=p["obs_eps"],
            obs_clip=p["obs_clip"],
            action_low=np.asarray(p["action_low"], np.float32),
            action_high=np.asarray(p["action_high"], np.float32),
            meta=meta,
        )


def _layers(arrays: Mapping[str, np.ndarray], net: str) -> Layers:
    count = sum(1 for k in arrays if k.startswith(f"{net}.") and k.endswith(".kernel"))
    return tuple((arrays[f"{net}.{i}.kernel"], arrays[f"{net}.{i}.bias"]) for i in range(count))
