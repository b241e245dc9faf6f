"""Training: the configuration (:mod:`.config`), what each algorithm does (:mod:`.algorithms`; their names are
:mod:`wr2l_jax.algorithm_table`), the fused trainer (:mod:`.trainer`) and what it carries (:mod:`.state`), the
sampling baselines' systems (:mod:`.randomization`) and the host loop with its run directories (:mod:`.run`)."""

from wr2l_jax.train.algorithms import Algorithm, Context, Worlds
from wr2l_jax.train.config import RandomizationConfig, TrainConfig, WR2LConfig, preset
from wr2l_jax.train.trainer import Trainer, TrainerState, make_train

__all__ = [
    "Algorithm",
    "Context",
    "RandomizationConfig",
    "TrainConfig",
    "Trainer",
    "TrainerState",
    "WR2LConfig",
    "Worlds",
    "make_train",
    "preset",
]
